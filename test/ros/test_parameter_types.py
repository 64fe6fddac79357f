"""The nodes' parameters through rclpy: static types, read-only sampling, ρ at start-up.

In-process nodes on their own Context and executor. Every loop parameter is declared with its
schema type and ``dynamic_typing`` false, so a double refuses an integer with rclpy's standard
type error, through `set_parameters` and through the parameter service as `ros2 param set`
sends it, and never changes its type; a parameter file's integer for a double fails the start
with the name and the fix; the plant's and the estimator's sampling are read-only; a ρ below
ρ_min fails the controller's configure with the reason of the offline path and of a runtime
refusal.
"""
import time

import pytest
import rclpy
from rcl_interfaces.msg import Parameter as ParameterMsg
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter, get_parameter_value
from rclpy.parameter_client import AsyncParameterClient

from mems_control.config.factories import loop_objects, node_specs
from mems_control.config.schema import ConfigError
from mems_control.ros.controller_node import ControllerNode
from mems_control.ros.estimator_node import EstimatorNode
from mems_control.ros.parameters import ROS_TYPES
from mems_control.ros.plant_node import PlantNode
from mems_control.tools.session import prepare_params

pytestmark = pytest.mark.ros
TYPE_ERROR = 'Wrong parameter type'
QUIET = {'diagnostics_period': 3600.0}


class Harness:
    """A Context, an executor and a client node; nodes under test are added to it."""

    def __init__(self, args=None):
        self.ctx = rclpy.context.Context()
        rclpy.init(args=args, context=self.ctx)
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.client = Node('param_client', context=self.ctx)
        self.ex.add_node(self.client)
        self.nodes = [self.client]

    def add(self, cls, **params):
        node = cls(context=self.ctx, parameter_overrides=[
            Parameter(k, value=v) for k, v in dict(QUIET, **params).items()])
        self.ex.add_node(node)
        self.nodes.append(node)
        return node

    def spin_until(self, cond, timeout=30.0):
        """Spin until `cond()`; a generous bound against a hang, not a timing."""
        end = time.monotonic() + timeout
        while not cond():
            assert time.monotonic() < end, 'condition not reached (hang guard)'
            self.ex.spin_once(timeout_sec=0.01)

    def service_set(self, node_name, params):
        """Set `params` in one SetParameters request, as `ros2 param set` sends it."""
        cli = AsyncParameterClient(self.client, node_name)
        self.spin_until(cli.services_are_ready)
        future = cli.set_parameters(params)
        self.spin_until(future.done)
        return future.result().results

    def close(self):
        for node in self.nodes:
            node.destroy_node()
        rclpy.shutdown(context=self.ctx)


@pytest.fixture
def harness():
    h = Harness()
    yield h
    h.close()


def test_a_double_refuses_an_integer_with_rclpys_type_error(harness):
    ctrl = harness.add(ControllerNode, rho_min_period=0.0)
    res = ctrl.set_parameters([Parameter('rho', value=7)])[0]
    assert not res.successful and res.reason.startswith(TYPE_ERROR), res.reason
    over_service = harness.service_set('/controller', [Parameter('rho', value=7)])[0]
    assert not over_service.successful and over_service.reason.startswith(TYPE_ERROR)
    ints = ctrl.set_parameters([Parameter('Q', value=[1, 1, 1, 1])])[0]
    assert not ints.successful and ints.reason.startswith(TYPE_ERROR)
    for text in ('eight', '7'):          # not a double as rcl reads one: refused
        as_text = ctrl.set_parameters([Parameter('rho', value=text)])[0]
        assert not as_text.successful and as_text.reason.startswith(TYPE_ERROR), text
    prm = ctrl.get_parameter('rho')          # unchanged, and still a double
    assert prm.type_ == Parameter.Type.DOUBLE and prm.value == 6.0 and ctrl.ctrl.rho == 6.0
    assert ctrl.params.refused == 5
    assert ctrl.set_parameters([Parameter('rho', value=7.0)])[0].successful
    assert ctrl.ctrl.rho == 7.0 and ctrl.get_parameter('rho').type_ == Parameter.Type.DOUBLE
    assert harness.service_set('/controller', [Parameter('rho', value=7.5)])[0].successful
    wd = ctrl.set_parameters([Parameter('watchdog_periods', value=5.0)])[0]    # an integer
    assert not wd.successful and wd.reason.startswith(TYPE_ERROR)


def test_a_double_in_exponent_form_sent_as_text_is_taken_as_the_double(harness):
    """`ros2 param set /controller rho 6.5e0` and `ros2 param load` send such a value as text.

    rclpy's tools parse it with PyYAML (YAML 1.1: ``6.5e0``, ``1e-06`` are strings); rcl reads
    a double, and so does the node.
    """
    sent = get_parameter_value('6.5e0')              # what ros2cli's `param set` sends
    assert sent.type == Parameter.Type.STRING.value
    ctrl = harness.add(ControllerNode, rho_min_period=0.0)
    res = harness.service_set('/controller', [ParameterMsg(name='rho', value=sent)])[0]
    assert res.successful, res.reason
    assert ctrl.ctrl.rho == 6.5 and ctrl.get_parameter('rho').type_ == Parameter.Type.DOUBLE
    res = ctrl.set_parameters([Parameter('Q', value=['1e-1', '2.0', '1', '1e0'])])[0]
    assert not res.successful                     # '1' is an integer's text: the array refused
    assert ctrl.set_parameters([Parameter('Q', value=['1e-1', '2.0', '1.0', '1e0'])])[0] \
        .successful
    assert list(ctrl.get_parameter('Q').value) == [0.1, 2.0, 1.0, 1.0]
    name = ctrl.set_parameters([Parameter('reference.kind', value='1e0')])[0]   # a string
    assert not name.successful and 'reference.kind' in name.reason


def test_every_parameter_is_declared_with_its_schema_type(harness):
    nodes = {'plant': harness.add(PlantNode), 'estimator': harness.add(EstimatorNode),
             'controller': harness.add(ControllerNode, rho_min_period=0.0)}
    for name, node in nodes.items():
        specs = node_specs(name, 'vdp_duffing', {})
        described = dict(zip([p.name for p in specs],
                             node.describe_parameters([p.name for p in specs])))
        for p in specs:
            d = described[p.name]
            assert (d.type, d.dynamic_typing, d.read_only) == (
                ROS_TYPES[p.kind], False, p.read_only), (name, p.name)
            assert node.get_parameter(p.name).type_.value == ROS_TYPES[p.kind]


def test_the_sampling_is_read_only_in_the_plant_as_in_the_estimator(harness):
    """The estimator propagates its own Ts, so the plant's cannot change under it."""
    plant, est = harness.add(PlantNode), harness.add(EstimatorNode)
    for node, name, value in ((plant, 'dt', 0.02), (plant, 'substeps', 20),
                              (est, 'dt', 0.02), (est, 'substeps', 20)):
        res = node.set_parameters([Parameter(name, value=value)])[0]
        assert not res.successful and 'read-only' in res.reason, (node.get_name(), name)
    assert plant.sim.dt == est.est.Ts == 0.01 and plant.sim.substeps == est.est.substeps == 10


def test_a_file_integer_for_a_double_fails_the_start_with_the_fix(tmp_path):
    path = tmp_path / 'p.yaml'
    path.write_text('controller:\n  ros__parameters:\n    rho: 7\n')     # rcl: an integer
    h = Harness(args=['--ros-args', '--params-file', str(path)])
    try:
        with pytest.raises(ConfigError, match=r"node 'controller': rho is a double parameter, "
                                              r'got the integer 7: write 7\.0'):
            h.add(ControllerNode)
    finally:
        h.close()
    path.write_text('controller:\n  ros__parameters:\n    rho: 7.0\n')
    h = Harness(args=['--ros-args', '--params-file', str(path)])
    try:
        assert h.add(ControllerNode, rho_min_period=0.0).ctrl.rho == 7.0
    finally:
        h.close()


def test_an_infeasible_rho_fails_the_configure_as_offline_and_at_runtime(harness):
    params = prepare_params('vdp_duffing', 1.0, overrides=['controller.rho=0.001'])
    with pytest.raises(ConfigError) as offline:
        loop_objects(params)
    assert 'rho=0.001 is below rho_min=' in str(offline.value)
    with pytest.raises(ConfigError) as node:
        harness.add(ControllerNode, rho=0.001)
    assert str(node.value) == str(offline.value)
    ctrl = harness.add(ControllerNode, rho_min_period=0.0)      # the default is accepted
    assert ctrl.ctrl.rho == 6.0
    runtime = ctrl.set_parameters([Parameter('rho', value=0.001)])[0]   # before a tick: x̂ = 0
    assert not runtime.successful
    assert str(offline.value) == f"invalid parameter for node 'controller': {runtime.reason}"
