"""The bench's targets on hand-made results (no ROS): 1 kHz median and worst, soak, fraction."""
import pytest

from mems_control.tools.bench.targets import TARGETS, realtime_targets, soak_targets, targets


def run(fraction, p99, rate=1000.0, executor='events'):
    return {'rate_hz': rate, 'executor': executor, 'in_time_fraction': fraction,
            'latency': {'p99_us': p99}}


def test_realtime_targets_take_the_median_run_and_the_worst():
    runs = [run(0.999, 900.0), run(0.991, 1700.0), run(0.996, 1200.0), run(0.998, 1000.0),
            run(0.997, 1100.0), run(0.5, 9000.0, executor='single'), run(0.2, 1.0, rate=500.0)]
    out = realtime_targets(runs)
    assert out['realtime_1khz_in_time_median'] == {
        'value': 0.997, 'target': TARGETS['realtime_in_time_median'], 'met': True}
    assert out['realtime_1khz_in_time_worst'] == {
        'value': 0.991, 'target': TARGETS['realtime_in_time_worst'], 'met': True}
    assert out['realtime_1khz_p99_us']['value'] == 1100.0          # the median run's
    assert out['realtime_1khz_p99_us']['met']
    worse = realtime_targets([run(0.999, 900.0), run(0.98, 900.0), run(0.999, 900.0)])
    assert not worse['realtime_1khz_in_time_worst']['met']
    assert worse['realtime_1khz_in_time_median']['met']
    assert realtime_targets([run(1.0, 1.0, rate=250.0)]) == {}


def test_soak_targets_count_entries_before_the_kill_and_its_wall_time():
    out = soak_targets({'safe_entries_alive': 0,
                        'estimator_kill': {'kill_to_safe_command_ms': 7.5}})
    assert out['soak_safe_entries'] == {'value': 0, 'target': 0, 'met': True}
    assert out['watchdog_dead_to_safe_ms'] == {'value': 7.5, 'target': 10.0, 'met': True}
    bad = soak_targets({'safe_entries_alive': 2,
                        'estimator_kill': {'kill_to_safe_command_ms': None}})
    assert not bad['soak_safe_entries']['met'] and not bad['watchdog_dead_to_safe_ms']['met']
    assert soak_targets(None) == {}


def test_lockstep_floor_fraction_is_topics_over_the_floor_plus_offline_bound():
    res = {'riccati': {'ratio_median': 20.0, 'max_rel_residual': 1e-12, 'n_psd_verified': 3,
                       'n_ok': 3},
           'lockstep': {'core_fast': {'steps_per_s': 6000.0},
                        'ros_full': {'steps_per_s': 2400.0},
                        'floor': {'steps_per_s': 6000.0}}}
    out = targets(res)
    assert out['lockstep_topics_upper_bound']['value'] == pytest.approx(3000.0)
    assert out['lockstep_topics_floor_fraction']['value'] == pytest.approx(0.8)
    assert out['lockstep_topics_floor_fraction']['met']
