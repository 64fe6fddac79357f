"""`mems bench` on a tiny configuration, the plant's timing summary and latency diagnostics.

No timing is asserted for the bench: only that it runs and reports. The plant's summary is
its `stats_file`.
"""
import json
import os
import subprocess
import sys

import pytest

from mems_control.tools.session import LoopSession, prepare_params

SECTIONS = ('machine', 'riccati', 'riccati_1khz', 'controller_tick', 'kf_step', 'lockstep',
            'realtime', 'targets')


def test_mems_bench_quick_writes_the_table_and_valid_json(tmp_path, node_env):
    out = tmp_path / 'bench.json'
    proc = subprocess.run(
        [sys.executable, '-m', 'mems_control.tools.cli.main', 'bench', '--quick',
         '--json', str(out), '--domain', os.environ['ROS_DOMAIN_ID']],
        env=node_env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert 'Traceback' not in proc.stderr, proc.stderr[-3000:]
    assert '[INFO]' not in proc.stdout + proc.stderr, 'the nodes print to the bench log file'
    for needle in ('per-tick Riccati', 'controller tick', 'H-inf KF step', 'lockstep',
                   'realtime, three processes', 'targets:'):
        assert needle in proc.stdout, (needle, proc.stdout)
    res = json.loads(out.read_text())
    for key in SECTIONS:
        assert key in res, key
    ric = res['riccati']
    for key in ('pertick_median_us', 'pertick_p99_us', 'scipy_median_us', 'scipy_p99_us',
                'ratio_median', 'max_rel_residual', 'max_rel_disagreement', 'n_psd_verified'):
        assert key in ric, key
    assert ric['n_ok'] == ric['n_psd_verified'] == ric['n_problems'] > 0
    assert ric['max_rel_residual'] <= 1e-9            # accuracy, not speed
    assert res['kf_step']['max_abs_difference_fast_vs_generic'] == 0.0
    assert res['controller_tick']['pertick']['median_us'] > 0
    ls = res['lockstep']
    for key in ('core_fast', 'core_generic', 'ros_full', 'ros_trivial', 'ros_full_spin_once',
                'floor', 'floor_loop_only'):
        assert ls[key]['steps_per_s'] > 0 and ls[key]['steps'] > 0, key
    assert ls['floor']['steps'] == ls['floor_loop_only']['steps'] == 2000
    assert 'messaging floor' in proc.stdout
    (rt,) = res['realtime']
    assert rt['ticks'] > 0 and rt['achieved_rate_hz'] > 0
    assert rt['latency']['count'] > 0 and rt['latency']['p99_us'] is not None
    assert 0.0 <= rt['in_time_fraction'] <= 1.0
    assert set(rt['nodes']) == {'plant', 'estimator', 'controller'}
    for node in rt['nodes'].values():
        assert node['rss_max_kb'] > 0 and node['cpu_fraction'] is not None
    for name in ('riccati_speedup', 'riccati_residual', 'riccati_psd',
                 'lockstep_offline_steps_per_s', 'lockstep_topics_steps_per_s',
                 'lockstep_topics_upper_bound'):
        assert set(res['targets'][name]) == {'value', 'target', 'met'}, name
    bound = res['targets']['lockstep_topics_upper_bound']['value']
    assert bound < min(ls['floor']['steps_per_s'], ls['core_fast']['steps_per_s'])


def test_targets_take_the_median_of_the_repeated_1khz_runs():
    from mems_control.tools.bench.targets import median_realtime
    runs = [{'rate_hz': 1000.0, 'executor': 'events', 'in_time_fraction': f, 'id': i}
            for i, f in enumerate((0.991, 0.985, 0.995))]
    runs.append({'rate_hz': 1000.0, 'executor': 'single', 'in_time_fraction': 0.01, 'id': 9})
    runs.append({'rate_hz': 250.0, 'executor': 'events', 'in_time_fraction': 1.0, 'id': 8})
    assert median_realtime(runs, 1000.0, 'events')['id'] == 0
    assert median_realtime(runs[:2], 1000.0, 'events')['id'] == 1       # the lower middle
    assert median_realtime(runs, 500.0, 'events') is None


def test_plant_stats_file_and_latency_diagnostics(tmp_path):
    stats = tmp_path / 'plant_stats.json'
    params = prepare_params('vdp_duffing', duration=0.5,
                            overrides=[f'plant.stats_file={stats}', '*.qos_depth=1'])
    with LoopSession(params, str(tmp_path / 'p.yaml')) as s:
        s.start()
        s.spin_until(lambda: s.plant.finished, 120)
        s.drain()
        _, _, values = s.plant.diagnostic_values()
        assert s.plant.qos.depth == 1 and s.controller.qos.depth == 1
    assert values['answered'] == 50 and values['latency_p99_us'] > 0
    summary = json.loads(stats.read_text())
    assert summary['mode'] == 'lockstep' and summary['samples'] == 50
    assert summary['latency']['count'] == 50 and summary['latency']['p50_us'] > 0
    assert summary['in_time_fraction'] is None            # a realtime figure
    assert summary['qos_depth'] == 1 and summary['cpu_s'] > 0


def test_mems_bench_help(node_env):
    proc = subprocess.run([sys.executable, '-m', 'mems_control.tools.cli.main', 'bench', '--help'],
                          env=node_env, capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert '--soak' in proc.stdout and '--json' in proc.stdout


@pytest.mark.parametrize('program', [['mems_control.tools.cli.main', 'bench'],
                                     ['mems_control.tools.bench']])
@pytest.mark.parametrize('args, says', [(['--pause', '0.05', '0.3'], '--soak'),
                                        (['--soak', '60', '--pause', '0.3', '0.05'], 'shorter'),
                                        (['--soak', '60', '--pause', '0.05', 'inf'], 'shorter')])
def test_mems_bench_refuses_a_pause_it_cannot_make(node_env, program, args, says):
    """`--pause` without `--soak`, or not shorter than its period: exit 2, no run.

    `mems bench` says it in one line; `python -m mems_control.tools.bench` as argparse does
    (the usage, then the line).
    """
    proc = subprocess.run([sys.executable, '-m', *program, *args],
                          env=node_env, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and proc.stdout == '' and 'Traceback' not in proc.stderr
    assert says in proc.stderr.strip().splitlines()[-1]
    if program[-1] == 'bench':
        assert proc.stderr.startswith('mems: error: ')
        assert len(proc.stderr.strip().splitlines()) == 1, proc.stderr
