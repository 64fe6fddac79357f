"""The fleet as processes: `mems_fleet` refusals, and one process per role in the fleet launch."""
import os
import subprocess
import sys

import numpy as np
import pytest
import yaml

from mems_control.tools.bag_io import read_messages, read_run

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
DURATION, DT = 2.0, 0.01
TICKS = int(round(DURATION / DT))
WALL = 900.0        # wall bound of one launch (~20-60 s; far more on a loaded 2-core machine)
LOOP_TOPICS = ('measurement', 'true_state', 'clock', 'voltage_command', 'state_estimate',
               'setpoint')


def env_with_repo():
    env = dict(os.environ)
    env['PYTHONPATH'] = REPO + os.pathsep + env.get('PYTHONPATH', '')
    return env


@pytest.mark.parametrize('args, says', [
    (['--role', 'plant', '--devices', '0'], '--devices: expected a positive integer'),
    (['--role', 'plant', '--devices', 'abc'], '--devices: expected a positive integer'),
    (['--role', 'tuner', '--devices', '2'], '--role'),
    (['--role', 'plant', '--devices', '2', '--stats-file', 'stats.json'], '{device}'),
    (['--role', 'plant', '--devices', '2', '--ros-args', '-r', '__ns:=/x'], '--prefix'),
])
def test_bad_use_is_one_line_and_exit_2(args, says, tmp_path):
    proc = subprocess.run([sys.executable, '-m', 'mems_control.ros.fleet', *args],
                          env=env_with_repo(), cwd=tmp_path, capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith('error: ') and says in lines[0], lines
    assert not list(tmp_path.iterdir())          # nothing written


try:
    import launch
    import launch_ros  # noqa: F401
except ImportError as exc:     # the refusal tests above still run
    launch = None
    LAUNCH_MISSING = f'the ROS 2 launch libraries cannot be imported ({exc})'


@pytest.fixture(scope='module')
def launched(tmp_path_factory, ros_domain, run_launch):
    """Launch the fleet of 2 devices, one process per role, and the solo device; record both."""
    if launch is None:
        pytest.skip(LAUNCH_MISSING)
    tmp = tmp_path_factory.mktemp('fleet_launch')
    with open(os.path.join(REPO, 'config', 'vdp_duffing.yaml'), encoding='utf-8') as fh:
        params = yaml.safe_load(fh)
    params['plant']['ros__parameters'].update(mode='lockstep', lockstep_timeout=10.0)
    # a publisher keeps 1000 samples for a reliable subscriber that lags (the recorders, one
    # process for both devices, on a loaded machine): with the default 10 one was lost
    params['/**']['ros__parameters']['qos_depth'] = 1000
    # the watchdog off: its dead-estimator rule is a wall-time lease, which on a loaded
    # machine answers a lockstep sample with the safe command (not a lockstep computation)
    params['controller']['ros__parameters']['watchdog_periods'] = 0
    path = tmp / 'params.yaml'
    path.write_text(yaml.safe_dump(params, sort_keys=False))
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv('ROS_LOG_DIR', str(tmp / 'ros_log'))
        mp.setenv('PYTHONPATH', REPO + os.pathsep + os.environ.get('PYTHONPATH', ''))
        # the recorders get 10 s (not 2) to take what is queued after the plants end: one
        # process records both devices, and on a loaded machine it lags
        common = {'params_file': str(path), 'duration': str(DURATION), 'record': 'true',
                  'shutdown_grace': '10.0'}
        fleet = run_launch('fleet.launch.py', {**common, 'devices': '2', 'process_per': 'role',
                                               'bag': str(tmp / 'fleet')}, WALL, key='name')
        solo = run_launch('device.launch.py', {**common, 'namespace': 'solo',
                                               'bag': str(tmp / 'solo')}, WALL, key='name')
    return fleet, solo, tmp


def test_one_process_per_role_runs_each_device_as_its_solo_run(launched):
    """/dev1 (the file's seed) equals the solo device bit for bit; /dev2 (seed + 1) differs.

    Four processes (plants, estimators, controllers, recorders), every one exits 0; each
    device's bag holds every sample of its own topics and nothing of the other device's.
    """
    (codes, over), (solo_codes, solo_over), tmp = launched
    assert not over and not solo_over, f'a launch hit its wall limit of {WALL} s'
    assert sorted(codes.values()) == [0] * 4 and len(codes) == 4, codes
    assert sorted(solo_codes.values()) == [0] * 4, solo_codes
    runs = {}
    for ns, bag in (('/dev1', tmp / 'fleet' / 'dev1'), ('/dev2', tmp / 'fleet' / 'dev2'),
                    ('/solo', tmp / 'solo')):
        _, counts = read_messages(bag, [])
        assert {t: counts.get(f'{ns}/{t}', 0) for t in LOOP_TOPICS} == dict.fromkeys(
            LOOP_TOPICS, TICKS), (ns, counts)
        assert set(counts) <= {f'{ns}/{t}' for t in LOOP_TOPICS} | {'/diagnostics'}, counts
        runs[ns] = read_run(bag)
        last = runs[ns].last_values()
        assert last['plant']['command_misses'] == '0', last['plant']
        for node in ('plant', 'estimator', 'controller'):
            assert last[node]['rejected_inputs'] == '0', (ns, node, last[node])
    for key in ('t', 'x', 'x_hat', 'x_d', 'u', 'y'):
        a, b = getattr(runs['/dev1'], key), getattr(runs['/solo'], key)
        assert np.array_equal(a, b, equal_nan=True), key         # exact: atol 0
        assert not np.isnan(a).any(), key
    for key in ('x', 'x_hat', 'u', 'y'):
        assert not np.array_equal(getattr(runs['/dev2'], key), getattr(runs['/dev1'], key)), key
