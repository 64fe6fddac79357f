"""Two devices in two namespaces of one ROS domain, lockstep, each on its own clock."""
import time

import numpy as np
import pytest
import rclpy
import yaml
from rclpy.executors import SingleThreadedExecutor

from mems_control.config.factories import loop_objects
from mems_control.loop.closed_loop import run_loop
from mems_control.ros.collector import RunCollector
from mems_control.ros.controller_node import ControllerNode
from mems_control.ros.estimator_node import EstimatorNode
from mems_control.ros.plant_node import PlantNode
from mems_control.tools.session import prepare_params

pytestmark = pytest.mark.ros
DEVICES = {'/dev1': ['plant.seed=3', 'plant.sigma_w=0.002', 'controller.rho=7.0'],
           '/dev2': ['plant.seed=11', 'plant.sigma_v=0.002', 'controller.rho=5.0']}
DURATION = 2.0
NODES = ('plant', 'estimator', 'controller')


def device_params(overrides):
    return prepare_params('vdp_duffing', DURATION, overrides=overrides)


def test_two_devices_run_as_their_solo_runs(tmp_path):
    """Each device's loop equals its own offline (solo) loop to 1e-12; no clock reset.

    One parameter file with `/dev1/plant:`-style sections; the devices differ in seeds,
    noise and ρ, so a device reading the other's clock or commands would not match.
    """
    sections = {}
    for ns, overrides in DEVICES.items():
        for node, section in device_params(overrides).items():
            if node in NODES:
                sections[f'{ns}/{node}'] = section
            elif node == '/**':   # the shared section (model, estimated): this device's nodes
                sections[f'{ns}/*'] = section
    path = tmp_path / 'params.yaml'
    path.write_text(yaml.safe_dump(sections, sort_keys=False))
    ctx = rclpy.context.Context()
    rclpy.init(args=['--ros-args', '--params-file', str(path)], context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    devices = {}
    try:
        for ns in DEVICES:
            plant = PlantNode(context=ctx, namespace=ns)
            est = EstimatorNode(context=ctx, namespace=ns)
            nodes = [plant, est, ControllerNode(context=ctx, namespace=ns),
                     RunCollector(plant.sim.model.state_names, context=ctx, namespace=ns,
                                  estimate_names=est.state_names)]
            for nd in nodes:
                ex.add_node(nd)
            devices[ns] = nodes
        end = time.monotonic() + 60.0

        def spin_until(cond):
            while not cond():
                assert time.monotonic() < end, 'the two devices did not finish'
                ex.spin_once(timeout_sec=0.01)
        spin_until(lambda: all(p.pub_meas.get_subscription_count() == 1        # est
                               and p.pub_clock.get_subscription_count() == 2   # est, ctrl
                               and p.pub_true.get_subscription_count() == 1
                               and c.pub_cmd.get_subscription_count() == 3
                               and c.pub_sp.get_subscription_count() == 1       # coll
                               and e.pub_est.get_subscription_count() == 2
                               for p, e, c, _ in devices.values()))
        for nodes in devices.values():
            nodes[0].start()
        steps = {ns: loop_objects(device_params(DEVICES[ns]))[3] for ns in DEVICES}
        # the last sample's messages reach the collector after the plant has finished
        spin_until(lambda: all(nodes[0].finished and nodes[3].arrays()['t'].size >= steps[ns]
                               for ns, nodes in devices.items()))
        for ns, (plant, est, ctrl, coll) in devices.items():
            sim, e, c, steps = loop_objects(device_params(DEVICES[ns]))
            solo = run_loop(sim, e, c, steps)
            got = coll.arrays()
            assert got['t'].size == steps
            for key in ('x', 'x_hat', 'x_d', 'u'):
                np.testing.assert_allclose(got[key], solo[key], rtol=0, atol=1e-12,
                                           err_msg=f'{ns} {key}')
            for nd in (plant, est, ctrl):
                assert nd.rejections.total == 0, (ns, nd.get_name(), nd.rejections.counts)
            assert est.clock_resets == ctrl.clock_resets == 0
            assert plant.misses == 0
    finally:
        for nodes in devices.values():
            for nd in nodes:
                ex.remove_node(nd)
                nd.destroy_node()
        ex.shutdown()
        rclpy.shutdown(context=ctx)
