"""The loop nodes as managed nodes, driven through the standard lifecycle services."""
import time

import numpy as np
import pytest
import rclpy
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetState
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from mems_control.config.factories import loop_objects
from mems_control.loop.closed_loop import run_loop
from mems_control.ros.controller_node import ControllerNode
from mems_control.ros.ros_io import ns_to_stamp
from mems_control.tools.session import LoopSession, prepare_params

pytestmark = pytest.mark.ros
PERIOD = 10_000_000       # 10 ms of simulated time
STATES = ('x1', 'x2', 'x3', 'x4')


class Harness:
    """A controller (autostart false), a tester node with the services' clients, one executor."""

    def __init__(self):
        self.ctx = rclpy.context.Context()
        rclpy.init(context=self.ctx)
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ctrl = ControllerNode(context=self.ctx, parameter_overrides=[
            Parameter('autostart', value=False), Parameter('rho_min_period', value=0.0),
            Parameter('diagnostics_period', value=3600.0)])
        self.tester = Node('tester', context=self.ctx)
        self.commands = []
        self.tester.create_subscription(JointState, 'voltage_command',
                                        lambda m: self.commands.append(m), 10)
        self.pub_clock = self.tester.create_publisher(Clock, 'clock', 10)
        self.pub_est = self.tester.create_publisher(JointState, 'state_estimate', 10)
        self.change = self.tester.create_client(ChangeState, '/controller/change_state')
        self.get = self.tester.create_client(GetState, '/controller/get_state')
        for nd in (self.ctrl, self.tester):
            self.ex.add_node(nd)
        self.t_ns = 0
        assert self.spin_until(lambda: self.change.service_is_ready()
                               and self.get.service_is_ready()
                               and self.pub_clock.get_subscription_count() == 1
                               and self.pub_est.get_subscription_count() == 1
                               and self.ctrl.pub_cmd.get_subscription_count() == 1)

    def spin_until(self, cond, timeout=30.0):
        end = time.monotonic() + timeout
        while not cond():
            if time.monotonic() > end:
                return False
            self.ex.spin_once(timeout_sec=0.01)
        return True

    def call(self, client, request):
        future = client.call_async(request)
        assert self.spin_until(future.done), 'no answer from the lifecycle service'
        return future.result()

    def set_state(self, transition_id):
        return self.call(self.change, ChangeState.Request(
            transition=Transition(id=transition_id))).success

    def state(self):
        return self.call(self.get, GetState.Request()).current_state.label

    def tick(self, estimate=None):
        """Send the clock of the next sample (and an estimate for it); wait for its command."""
        self.t_ns += PERIOD
        n = len(self.commands)
        if estimate is not None:
            msg = JointState(name=list(STATES), position=list(estimate))
            msg.header.stamp = ns_to_stamp(self.t_ns)
            self.pub_est.publish(msg)
        self.pub_clock.publish(Clock(clock=ns_to_stamp(self.t_ns)))
        assert self.spin_until(lambda: len(self.commands) > n), f'no command at {self.t_ns}'
        msg = self.commands[-1]
        return msg.header.stamp.sec * 10 ** 9 + msg.header.stamp.nanosec, msg.effort[0]

    def close(self):
        for nd in (self.ctrl, self.tester):
            self.ex.remove_node(nd)
            nd.destroy_node()
        self.ex.shutdown()
        rclpy.shutdown(context=self.ctx)


@pytest.fixture
def h():
    harness = Harness()
    yield harness
    harness.close()


def test_transitions_through_the_lifecycle_services(h):
    """Inactive → safe command each tick; active → the law; cleanup, refused configure, again.

    The safe command of the default `safe_mode` (zero) is 0 V exactly; a state away from the
    setpoint gives the law a command that is not 0.
    """
    far = (0.5, 0.0, -0.5, 0.0)
    assert h.state() == 'inactive'             # autostart false: configured, not active
    for _ in range(3):
        stamp, u = h.tick(estimate=far)
        assert (stamp, u) == (h.t_ns, 0.0)
    assert h.ctrl.ctrl.last_x is None          # the law never ran
    assert h.set_state(Transition.TRANSITION_ACTIVATE) and h.state() == 'active'
    stamp, u = h.tick(estimate=far)
    assert stamp == h.t_ns and u != 0.0 and h.ctrl.ctrl.last_x is not None
    assert h.set_state(Transition.TRANSITION_DEACTIVATE) and h.state() == 'inactive'
    for _ in range(3):
        assert h.tick(estimate=far) == (h.t_ns, 0.0)
    assert h.set_state(Transition.TRANSITION_CLEANUP) and h.state() == 'unconfigured'
    assert h.ctrl.ctrl is None
    # unconfigured: a change is only type-checked; configure refuses what cannot be built
    assert h.ctrl.set_parameters([Parameter('Q', value=[1.0, 2.0, 3.0])])[0].successful
    assert not h.set_state(Transition.TRANSITION_CONFIGURE)
    assert h.state() == 'unconfigured'
    assert 'Q' in h.ctrl.configure_error
    assert h.ctrl.set_parameters([Parameter('Q', value=[1.0] * 4)])[0].successful
    assert h.set_state(Transition.TRANSITION_CONFIGURE) and h.state() == 'inactive'
    assert h.set_state(Transition.TRANSITION_ACTIVATE) and h.state() == 'active'
    h.t_ns = 0                                  # a fresh law takes the clock from the start
    stamp, u = h.tick(estimate=far)
    assert stamp == h.t_ns and u != 0.0
    assert h.set_state(Transition.TRANSITION_ACTIVE_SHUTDOWN) and h.state() == 'finalized'
    assert h.ctrl.finished


def test_a_refused_change_while_active_keeps_the_loop():
    """Not a lifecycle matter: an invalid Q while active is refused at once (ParameterSet)."""
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx)
    try:
        ctrl = ControllerNode(context=ctx, parameter_overrides=[
            Parameter('rho_min_period', value=0.0)])
        assert ctrl.lifecycle_state == 'active'
        assert not ctrl.set_parameters([Parameter('Q', value=[1.0, 2.0, 3.0])])[0].successful
        assert ctrl.params.values['Q'] == [1.0] * 4
        ctrl.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)


def test_a_paused_plant_goes_on_as_if_it_had_not_paused(tmp_path):
    """Deactivate the plant mid-run (service), no step while inactive, activate: same run.

    The run equals the offline loop of the same parameters to 1e-12, without a miss.
    """
    params = prepare_params('vdp_duffing', 1.0)
    clients = []

    def tester(ctx):
        node = Node('lifecycle_tester', context=ctx)
        clients.append(node.create_client(ChangeState, '/plant/change_state'))
        return node
    with LoopSession(params, str(tmp_path / 'params.yaml'), extra_nodes=[tester]) as s:
        change = clients[0]

        def call(transition_id):
            s.spin_until(change.service_is_ready, 30.0)
            future = change.call_async(ChangeState.Request(
                transition=Transition(id=transition_id)))
            s.spin_until(future.done, 30.0)
            return future.result().success
        s.start()
        s.spin_until(lambda: s.plant.sim.k >= 30, 60.0)
        assert call(Transition.TRANSITION_DEACTIVATE)
        k0 = s.plant.sim.k
        end = time.monotonic() + 0.5
        s.spin_until(lambda: time.monotonic() > end, 30.0)
        assert s.plant.sim.k == k0 and s.plant.lifecycle_state == 'inactive'
        assert call(Transition.TRANSITION_ACTIVATE)
        s.run_until_finished(120.0)
        steps = int(round(1.0 / 0.01))    # the last tick's messages may be on their way
        s.spin_until(lambda: all(len(v) >= steps for v in s.collector.data.values()), 30.0)
        got = s.collector.arrays()
        assert s.plant.misses == 0 and s.controller.watchdog.entries == 0
    sim, est, ctrl, steps = loop_objects(params)
    solo = run_loop(sim, est, ctrl, steps)
    assert got['t'].size == steps
    for key in ('x', 'x_hat', 'x_d', 'u'):
        np.testing.assert_allclose(got[key], solo[key], rtol=0, atol=1e-12, err_msg=key)


def test_reactivated_the_first_tick_gets_the_law_not_a_safe_entry(h):
    """Active, deactivated for 20 ticks, active again: the clock then its estimate.

    As the loop sends them (the controller hears sample k's /clock before its estimate), the
    first sample after the activation is answered by the law: no safe entry for the time
    the controller was inactive (its last estimate's age counts afresh).
    """
    far = (0.5, 0.0, -0.5, 0.0)
    assert h.set_state(Transition.TRANSITION_ACTIVATE)
    for _ in range(3):
        assert h.tick(estimate=far)[1] != 0.0
    assert h.set_state(Transition.TRANSITION_DEACTIVATE)
    for _ in range(20):
        assert h.tick() == (h.t_ns, 0.0)
    assert h.set_state(Transition.TRANSITION_ACTIVATE)
    h.t_ns += PERIOD
    n = len(h.commands)
    h.pub_clock.publish(Clock(clock=ns_to_stamp(h.t_ns)))
    h.spin_until(lambda: h.ctrl.watchdog.clock_ns == h.t_ns)
    msg = JointState(name=list(STATES), position=list(far))
    msg.header.stamp = ns_to_stamp(h.t_ns)
    h.pub_est.publish(msg)
    assert h.spin_until(lambda: len(h.commands) > n)
    cmd = h.commands[-1]
    assert cmd.header.stamp.sec * 10 ** 9 + cmd.header.stamp.nanosec == h.t_ns
    assert cmd.effort[0] != 0.0 and h.ctrl.watchdog.entries == 0
