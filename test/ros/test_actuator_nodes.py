"""The microactuator through the nodes: flatness observer + adaptive neurofuzzy controller.

The lockstep ROS run must equal the ROS-free loop of `mems_control.config.actuator_cases`
(its DEFAULTS are config/microactuator.yaml resolved through the schema); plate contact ends
the run with `contact: true`, never a crash; the controller receives no ζ or r_e.
"""
import numpy as np
import pytest

from mems_control.config import actuator_cases
from mems_control.config.factories import loop_values
from mems_control.config.files import node_section
from mems_control.tools.session import LoopSession, prepare_params, run_closed_loop
from mems_control.config.controller import adaptive_fuzzy_params

#: the plant waits this long for a lockstep command: on a loaded machine a stall of a node is
#: then no miss (a miss holds the last command, and the run is no longer the loop's)
PATIENT = 'plant.lockstep_timeout=120'


def test_controller_declares_no_plant_physics():
    names = {p.name for p in adaptive_fuzzy_params('microactuator')}
    assert 'zeta' not in names and 'r_e' not in names and 'zeta_hat' not in names


def test_yaml_mirrors_the_default_configuration():
    """What the nodes declare from microactuator.yaml is the grid's configuration."""
    v = loop_values(prepare_params('microactuator'))
    p, e, c = (v[n] for n in ('plant', 'estimator', 'controller'))
    d = actuator_cases.DEFAULTS
    assert p['dt'] == d['sim']['dt'] and p['substeps'] == d['sim']['substeps']
    assert p['sigma_v'] == d['sim']['sigma_v'] and p['seed'] == d['sim']['seed']
    for section in (e, c):
        assert section['staircase.levels'] == d['staircase']['levels']
        assert section['staircase.step_time'] == d['staircase']['step_time']
        assert section['K_poles'] == d['gains']['K_poles']
        assert section['Ko_poles'] == d['gains']['Ko_poles']
    for key in ('r', 'rho', 'gamma_f', 'gamma_g', 'theta_g0', 'g_min', 'u_max'):
        assert c[key] == d['controller'][key], key
    assert p['dt'] == 1e-3 and p['substeps'] == 2       # the runs' sampling, as before


def test_ros_lockstep_run_equals_the_ros_free_loop(tmp_path):
    duration = 4.0
    params = prepare_params('microactuator', duration=duration, overrides=[PATIENT])
    metrics, data = run_closed_loop(params, str(tmp_path), quiet=True, timeout=300,
                                    record=False)
    ref = actuator_cases.run_case(1.0, 1.0, duration=duration)
    out = ref['out']
    assert metrics['ticks'] == len(out['t']) == 4000
    np.testing.assert_allclose(data['x'], out['x'], rtol=0, atol=1e-12)
    np.testing.assert_allclose(data['u'], out['u'], rtol=0, atol=1e-12)
    np.testing.assert_allclose(data['x_hat'], out['x_hat'], rtol=0, atol=1e-12)
    assert not metrics['contact'] and np.all(data['u'] >= 0.0)


def test_ros_lockstep_run_with_dropouts_equals_the_ros_free_loop(tmp_path):
    """Lose samples (dropout 0.2): the run still equals `run_loop` to 1e-12.

    The flatness observer answers a lost sample with its prediction (y = None) and the
    adaptive controller commands it, as `run_loop` does.
    """
    duration = 2.0
    params = prepare_params('microactuator', duration=duration,
                            overrides=['plant.dropout=0.2', PATIENT])
    metrics, data = run_closed_loop(params, str(tmp_path), quiet=True, timeout=300,
                                    record=False)
    out = actuator_cases.run_case(1.0, 1.0, duration=duration,
                                  overrides={'sim': {'dropout': 0.2}})['out']
    assert metrics['ticks'] == len(out['t']) == 2000
    assert metrics['command_misses'] == 0 and metrics['rejected_inputs'] == 0
    np.testing.assert_allclose(data['x'], out['x'], rtol=0, atol=1e-12)
    np.testing.assert_allclose(data['u'], out['u'], rtol=0, atol=1e-12)
    np.testing.assert_allclose(data['x_hat'], out['x_hat'], rtol=0, atol=1e-12)


def test_plate_contact_ends_the_run_cleanly(tmp_path):
    # Start near the fixed plate, moving towards it: contact whatever the command.
    params = prepare_params('microactuator', duration=5.0, overrides=[
        'plant.initial_state=[0.95, 3.0, 0.0]'])
    metrics, data = run_closed_loop(params, str(tmp_path), quiet=True, timeout=120,
                                    record=False)
    assert metrics['contact'] is True and metrics['stop_reason'] == 'contact'
    assert metrics['ticks'] < 5000
    assert np.all(np.isfinite(data['u'])) and np.all(data['u'] >= 0.0)


def test_runtime_reference_change_is_validated(tmp_path):
    from rclpy.parameter import Parameter
    params = prepare_params('microactuator', duration=2.0)
    with LoopSession(params, str(tmp_path / 'p.yaml')) as s:
        s.start()
        s.spin_until(lambda: s.plant.sim.t >= 0.5, 60)
        bad = s.controller.set_parameters([Parameter('u_max', value=-1.0)])
        assert not bad[0].successful and 'u_max' in bad[0].reason
        from rclpy.exceptions import ParameterNotDeclaredException
        with pytest.raises(ParameterNotDeclaredException):     # the plant's physics
            s.controller.set_parameters([Parameter('zeta', value=1.0)])
        ok = s.controller.set_parameters([Parameter('gamma_f', value=500.0)])
        assert ok[0].successful and s.controller.ctrl.gamma_f == 500.0
        s.spin_until(lambda: s.plant.finished, 120)
        s.drain()
        metrics, _ = s.metrics()
    assert metrics['ticks'] == 2000 and not metrics['contact']


def test_scenario_overlays_mirror_the_core_scenarios():
    from mems_control.config.actuator_cases import RE_SMALL_CONFIG, SCENARIOS
    for name, levels in SCENARIOS.items():
        params = prepare_params(f'microactuator_{name}')
        for node in ('estimator', 'controller'):
            assert node_section(params, node)['staircase']['levels'] == levels, name
        steps = params['plant']['ros__parameters']['duration'] / 30.0
        assert steps == len(levels), name
    re01 = prepare_params('microactuator_re01')
    assert re01['plant']['ros__parameters']['r_e'] == 0.1
    assert (re01['controller']['ros__parameters']['theta_g0']
            == RE_SMALL_CONFIG['controller']['theta_g0'])
