"""A fleet in one process (`ros.fleet`): N devices of every loop role on one EventsExecutor."""
import time

import numpy as np
import pytest
import rclpy
import yaml

from mems_control.ros import fleet
from mems_control.ros.collector import RunCollector
from mems_control.ros.runtime import close_ros, make_executor
from mems_control.tools.session import LoopSession, _connected, prepare_params

pytestmark = pytest.mark.ros
DURATION = 2.0
BASE_SEED = 5
# the file's ρ; device 3 has a larger one (feasible wherever the file's is)
FILE_RHO = prepare_params('vdp_duffing')['controller']['ros__parameters']['rho']
RHO3 = FILE_RHO + 2.0
# the fleet's file: one plain node section each (as config/ has them) for every device, and
# a section of device 3 alone, after them; seeds from --seed (BASE_SEED + k - 1)
DEVICE_SECTIONS = {'/dev3/controller': {'rho': RHO3}}
# each device's solo run: the same parameters as `mems run --set` overrides
SOLO = {'/dev1': [f'plant.seed={BASE_SEED}'],
        '/dev2': [f'plant.seed={BASE_SEED + 1}'],
        '/dev3': [f'plant.seed={BASE_SEED + 2}', f'controller.rho={RHO3!r}']}
# the watchdog off in both runs: its dead-estimator rule is a wall-time lease, which on a
# loaded machine may answer a lockstep sample with the safe command
NO_WATCHDOG = ['controller.watchdog_periods=0']
WALL = 120.0      # a generous bound on each wait (the runs take ~2 s)


@pytest.fixture(scope='module')
def fleet_run(tmp_path_factory):
    """Run three devices' plants, estimators, controllers in one process: their nodes, data."""
    tmp = tmp_path_factory.mktemp('fleet')
    params = prepare_params('vdp_duffing', DURATION, overrides=NO_WATCHDOG)
    for key, values in DEVICE_SECTIONS.items():
        params[key] = {'ros__parameters': values}
    path = tmp / 'params.yaml'
    path.write_text(yaml.safe_dump(params, sort_keys=False))
    args = fleet.any_namespace_files(['--ros-args', '--params-file', str(path)], str(tmp))
    ctx = rclpy.context.Context()
    rclpy.init(args=args, context=ctx)
    ex = make_executor('events', ctx)
    nodes = []
    try:
        built = fleet.make_nodes(ctx, fleet.LOOP_ROLES, 3, seed=BASE_SEED,
                                 stats_file=str(tmp / 'stats_{device}.json'))
        devices = {}
        for ns, group in built:
            coll = RunCollector(group['plant'].sim.model.state_names, context=ctx,
                                estimate_names=group['estimator'].state_names, namespace=ns)
            devices[ns] = dict(group, collector=coll)
        nodes = [nd for group in devices.values() for nd in group.values()]
        for nd in nodes:
            ex.add_node(nd)
        end = time.monotonic() + WALL

        def spin_until(cond):
            while not cond():
                assert time.monotonic() < end, ('the fleet did not finish', {
                    ns: (d['plant'].finished, {t: len(r) for t, r in d['collector'].data.items()})
                    for ns, d in devices.items()})
                ex.spin_once(timeout_sec=0.01)
        spin_until(lambda: all(_connected(d['plant'], d['estimator'], d['controller'],
                                          d['collector']) for d in devices.values()))
        for d in devices.values():
            d['plant'].start()
        ticks = int(round(DURATION / 0.01))
        spin_until(lambda: all(d['plant'].finished and complete(d['collector'], ticks)
                               for d in devices.values()))
        data = {ns: d['collector'].arrays() for ns, d in devices.items()}
        yield devices, data, tmp
    finally:
        close_ros(ex, nodes, ctx)


def complete(collector, ticks):
    """Return True once `collector` holds every tick of every topic it follows."""
    return all(len(rows) >= ticks for rows in collector.data.values())


def solo_run(overrides, tmp):
    """One device alone (plant, estimator, controller: `mems run`'s session): its arrays."""
    params = prepare_params('vdp_duffing', DURATION, overrides=overrides + NO_WATCHDOG)
    with LoopSession(params, str(tmp / 'solo_params.yaml')) as s:
        assert s.start()
        s.run_until_finished(WALL)
        ticks = s.plant.sim.k
        s.spin_until(lambda: complete(s.collector, ticks), WALL)
        return s.collector.arrays()


@pytest.mark.parametrize('ns', sorted(SOLO))
def test_each_device_equals_its_solo_run_bit_for_bit(fleet_run, ns, tmp_path):
    """Every sample of x, x̂, x_d, u equals the single-device run of the same parameters.

    Exact equality (atol 0): a device that heard another device's measurement, clock or
    command would differ from its solo run.
    """
    _, data, _ = fleet_run
    solo = solo_run(SOLO[ns], tmp_path)
    got = data[ns]
    assert got['t'].size == solo['t'].size == int(round(DURATION / 0.01))
    for key in ('t', 'x', 'x_hat', 'x_d', 'u'):
        assert np.array_equal(got[key], solo[key]), f'{ns} {key}'


def test_devices_are_separate(fleet_run):
    """Own seeds, own parameters, own topics and clock; no input refused, no clock reset."""
    devices, data, tmp = fleet_run
    for k, (ns, d) in enumerate(sorted(devices.items())):
        plant, est, ctrl = d['plant'], d['estimator'], d['controller']
        assert plant.params.values['seed'] == BASE_SEED + k
        assert ctrl.params.values['rho'] == (RHO3 if ns == '/dev3' else FILE_RHO)
        assert plant.pub_clock.topic_name == f'{ns}/clock'
        assert plant.pub_meas.topic_name == f'{ns}/measurement'
        # the estimator and the controller of the device, nothing else, follow its clock
        assert plant.pub_clock.get_subscription_count() == 2
        assert plant.pub_meas.get_subscription_count() == 1
        for nd in (plant, est, ctrl):
            assert nd.get_namespace() == ns
            assert nd.rejections.total == 0, (ns, nd.get_name(), nd.rejections.counts)
        assert est.clock_resets == ctrl.clock_resets == 0
        assert est.missing_commands == 0 and plant.misses == 0
        assert plant.params.values['stats_file'] == str(tmp / f'stats_{ns[1:]}.json')
    # no node of the fleet publishes or follows the absolute /clock (asked through the
    # collector: a fleet node's own remap /clock:=clock would turn the question into /dev1/clock)
    node = devices['/dev1']['collector']
    for info in (node.get_publishers_info_by_topic('/clock')
                 + node.get_subscriptions_info_by_topic('/clock')):
        assert not info.node_namespace.startswith('/dev'), (info.node_name,
                                                            str(info.endpoint_type))
    names = sorted(data)
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            assert not np.array_equal(data[a]['x'], data[b]['x']), (a, b)
            assert not np.array_equal(data[a]['u'], data[b]['u']), (a, b)
