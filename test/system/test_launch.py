"""The launch files, run by the real `launch` / `launch_ros` libraries (`LaunchService`).

One device in lockstep (recorded) runs to its end, and a fleet of two devices with different
seeds runs side by side in the same private domain. The nodes run as `python -m ...` of this
interpreter (`runner:=python`: the source tree, no ament install needed). Exit codes come from
an `OnProcessExit` handler (`LaunchService.run()` returns 0 even when a process fails); every
launch has a generous wall bound (a `Shutdown` timer, reported as a failure if it fires).
"""
import os

import pytest
import yaml

try:
    import launch  # noqa: F401
    import launch_ros  # noqa: F401
except ImportError as exc:     # a plain venv (or the unrelated `launch` 0.1 of the index)
    pytest.skip(f'the ROS 2 launch libraries cannot be imported ({exc}): install the launch '
                'and launch_ros wheels as .ci/run does', allow_module_level=True)

from mems_control.tools.bag_io import bag_metrics, read_messages, read_run

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
DURATION, DT = 2.0, 0.01
TICKS = int(round(DURATION / DT))
with open(os.path.join(REPO, 'config', 'vdp_duffing.yaml'), encoding='utf-8') as _fh:
    SCENARIO_RHO = yaml.safe_load(_fh)['controller']['ros__parameters']['rho']
WALL = 900.0        # wall bound of one launch (~10-30 s; a node took 160 s to start on a
#                     2-core machine at load 16)
LOOP_TOPICS = ('measurement', 'true_state', 'clock', 'voltage_command', 'state_estimate',
               'setpoint')
NODES = ('plant', 'estimator', 'controller', 'recorder')


@pytest.fixture(scope='module')
def launch_env(tmp_path_factory, ros_domain):
    """Put the logs in a temporary folder and the repository first on PYTHONPATH."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv('ROS_LOG_DIR', str(tmp_path_factory.mktemp('ros_log')))
        mp.setenv('PYTHONPATH', REPO + os.pathsep + os.environ.get('PYTHONPATH', ''))
        yield


@pytest.fixture(scope='module')
def params_file(tmp_path_factory):
    """vdp_duffing.yaml, a lockstep wait of 10 s (a generous bound), diagnostics every 0.1 s."""
    with open(os.path.join(REPO, 'config', 'vdp_duffing.yaml'), encoding='utf-8') as fh:
        params = yaml.safe_load(fh)
    params['plant']['ros__parameters'].update(mode='lockstep', lockstep_timeout=10.0)
    params['/**']['ros__parameters']['diagnostics_period'] = 0.1
    path = tmp_path_factory.mktemp('params') / 'params.yaml'
    path.write_text(yaml.safe_dump(params, sort_keys=False))
    return str(path)


@pytest.fixture(scope='module')
def solo(launch_env, params_file, tmp_path_factory, run_launch):
    bag = tmp_path_factory.mktemp('solo') / 'bag'
    codes, over = run_launch('device.launch.py', {
        'namespace': 'solo', 'params_file': params_file, 'duration': str(DURATION),
        'record': 'true', 'bag': str(bag)}, WALL)
    return codes, over, bag


@pytest.fixture(scope='module')
def fleet(launch_env, params_file, tmp_path_factory, run_launch):
    root = tmp_path_factory.mktemp('fleet')
    codes, over = run_launch('fleet.launch.py', {
        'devices': '2', 'params_file': params_file, 'duration': str(DURATION),
        'record': 'true', 'bag': str(root)}, WALL)
    return codes, over, root


def last_status(*bags):
    """{node: (message, values)} of the last /diagnostics status of each node in `bags`."""
    out = {}
    for bag in bags:
        msgs, _ = read_messages(bag, ['/diagnostics'])
        for _, array in msgs.get('/diagnostics', []):
            for st in array.status:
                out[st.name.partition(': ')[0]] = (st.message,
                                                   {kv.key: kv.value for kv in st.values})
    return out


def true_states(bag, ns):
    """{stamp ns: true state} of the device `ns` recorded in `bag`."""
    msgs, _ = read_messages(bag, [f'{ns}/true_state'])
    return {m.stamp_ns: tuple(m.position) for _, m in msgs.get(f'{ns}/true_state', [])}


def check_device(status, ns):
    """Check that device `ns` ran its TICKS samples alone (no miss, rejection, clock reset)."""
    msg, plant = status[f'{ns}/plant']
    assert msg == 'duration' and plant['samples'] == str(TICKS), (msg, plant)
    assert plant['answered'] == str(TICKS) and plant['command_misses'] == '0', plant
    for node in ('plant', 'estimator', 'controller'):
        values = status[f'{ns}/{node}'][1]
        assert values['rejected_inputs'] == '0', (node, values)
        assert values.get('clock_resets', '0') == '0', (node, values)
    # the file's parameters reach the namespaced nodes (the defaults: θ 0, ρ would differ)
    assert status[f'{ns}/estimator'][1]['theta'] == '0.01'
    assert status[f'{ns}/controller'][1]['rho'] == str(float(SCENARIO_RHO))
    assert status[f'{ns}/controller'][1]['safe_entries'] == '0'


def test_one_device_runs_to_its_end_with_exit_codes_0(solo):
    codes, over, bag = solo
    assert not over, f'the launch hit its wall limit of {WALL} s: {codes}'
    assert codes == {f'/solo/{n}': 0 for n in NODES}
    check_device(last_status(bag), '/solo')
    topics = set(read_messages(bag, [])[1])
    # its own time base: the plant's clock is /solo/clock, nothing on /clock
    assert '/solo/clock' in topics and '/clock' not in topics, topics
    assert topics <= {f'/solo/{t}' for t in LOOP_TOPICS} | {'/diagnostics'}, topics


def test_the_recorded_bags_hold_every_sample(solo, fleet):
    # record:=true sets the plant's wait_for_recorder: sample 0 waits for the recorder
    bags = [(solo[2], '/solo')] + [(fleet[2] / f'dev{i}', f'/dev{i}') for i in (1, 2)]
    for bag, ns in bags:
        _, counts = read_messages(bag, [])
        assert {t: counts.get(f'{ns}/{t}', 0) for t in LOOP_TOPICS} == dict.fromkeys(
            LOOP_TOPICS, TICKS), (ns, counts)
        assert bag_metrics(read_run(bag))['ticks'] == TICKS


def test_a_fleet_of_two_devices_runs_separately(fleet, solo):
    codes, over, root = fleet
    assert not over, f'the launch hit its wall limit of {WALL} s: {codes}'
    assert codes == {f'/dev{i}/{n}': 0 for i in (1, 2) for n in NODES}
    bags = [root / 'dev1', root / 'dev2']
    status = last_status(*bags)
    for ns in ('/dev1', '/dev2'):
        check_device(status, ns)
    for i, bag in enumerate(bags, 1):     # each bag: its own device's topics (and /diagnostics)
        topics = set(read_messages(bag, [])[1])
        assert topics <= {f'/dev{i}/{t}' for t in LOOP_TOPICS} | {'/diagnostics'}, topics
    # dev1 has the file's seed (1) as the solo device: the same run, to the last command;
    # dev2 has seed 2: another noise sequence
    solo_u = last_status(solo[2])['/solo/plant'][1]['u']
    assert status['/dev1/plant'][1]['u'] == solo_u
    assert status['/dev2/plant'][1]['u'] != solo_u
    x_solo, x1, x2 = (true_states(solo[2], '/solo'), true_states(bags[0], '/dev1'),
                      true_states(bags[1], '/dev2'))
    common = set(x_solo) & set(x1) & set(x2) - {0}      # sample 0: the same initial state
    assert common, 'no sample recorded by all three bags'
    assert all(x1[s] == x_solo[s] for s in common)
    assert all(x2[s] != x1[s] for s in common)
    # the metrics from the bags: dev1 equals the solo run exactly, dev2 differs
    m_solo, m1, m2 = (bag_metrics(read_run(b)) for b in (solo[2], *bags))
    for key in ('rms_tracking_error', 'rms_estimation_error', 'max_abs_voltage', 'ticks',
                'rejected_inputs', 'infeasible_ticks'):
        assert m1[key] == m_solo[key], key
    assert m2['rms_estimation_error'] != m1['rms_estimation_error']
