"""Watchdogs and safe states of the estimator and controller nodes.

The controller's safe state, the slew-rate limit, the estimator's predictions through dropouts
and its degraded state, clock resets (a restarted plant) and future stamps.

The estimator and controller nodes are driven in-process by hand-published /clock,
measurement, voltage_command and state_estimate messages (stamps in simulated time, Ts = 0.01),
on their own Context and EventsExecutor; spin loops have generous wall bounds against hangs,
nothing is timed. Expected values come from independent core objects (filter, controller)
stepped through the same history.
"""
import math

import numpy as np
import pytest

import rclpy
import rclpy.context
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from mems_control.numerics.controllers.hinf import HInfController
from mems_control.numerics.weights import weight_matrix
from mems_control.config import actuator_methods
from mems_control.loop.clock_follower import FUTURE_PERIODS
from mems_control.config.models import model_from_values
from mems_control.config.controller import reference_from_values
from mems_control.ros.controller_node import ControllerNode
from mems_control.config.estimator import estimator_from_values
from mems_control.ros.estimator_node import EstimatorNode
from mems_control.numerics.setpoints import FlatSetpoint

NS = 1_000_000_000
TS = 10_000_000                          # 0.01 in ns
QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
X_HAT = np.array([0.3, -0.1, 0.2, 0.05])


def stamp(ns):
    return Time(sec=ns // NS, nanosec=ns % NS)


def joint(ns, names, position=(), effort=()):
    msg = JointState()
    msg.header.stamp = stamp(ns)
    msg.name = list(names)
    msg.position = [float(v) for v in position]
    msg.effort = [float(v) for v in effort]
    return msg


class Driver(Node):
    """Publishes the loop's inputs by hand and records the nodes' outputs."""

    def __init__(self, context):
        super().__init__('driver', context=context)
        self.pub_clock = self.create_publisher(Clock, '/clock', QOS)
        self.pub_meas = self.create_publisher(JointState, 'measurement', QOS)
        self.pub_cmd = self.create_publisher(JointState, 'voltage_command', QOS)
        self.pub_est = self.create_publisher(JointState, 'state_estimate', QOS)
        self.estimates, self.commands, self.diag = [], [], []
        self.create_subscription(JointState, 'state_estimate', self._keep(self.estimates,
                                                                          'position'), QOS)
        self.create_subscription(JointState, 'voltage_command', self._keep(self.commands,
                                                                           'effort'), QOS)
        self.create_subscription(DiagnosticArray, '/diagnostics',
                                 lambda m: self.diag.extend(m.status), QOS)

    @staticmethod
    def _keep(store, field):
        def keep(msg):
            st = msg.header.stamp
            store.append((st.sec * NS + st.nanosec, np.array(getattr(msg, field))))
        return keep

    def clock(self, ns):
        self.pub_clock.publish(Clock(clock=stamp(ns)))

    def measure(self, ns, y):
        self.pub_meas.publish(joint(ns, ('x1', 'x3'), position=y))

    def command(self, ns, u):
        self.pub_cmd.publish(joint(ns, ('voltage',), effort=[u]))

    def estimate(self, ns, x, names=('x1', 'x2', 'x3', 'x4')):
        self.pub_est.publish(joint(ns, names, position=x))

    def status(self, component):
        """Return the node's diagnostic statuses received so far, as (level, message, values)."""
        return [(s.level, s.message, {kv.key: kv.value for kv in s.values})
                for s in self.diag if s.name.endswith(f': {component}')]


class Harness:
    """One rclpy Context and EventsExecutor with the Driver and the nodes under test."""

    def __init__(self):
        self.ctx = rclpy.context.Context()
        rclpy.init(context=self.ctx)
        self.ex = EventsExecutor(context=self.ctx)
        self.nodes = []
        self.driver = self.add(Driver(self.ctx))

    def add(self, node):
        self.ex.add_node(node)
        self.nodes.append(node)
        return node

    def node(self, cls, **params):
        return self.add(cls(context=self.ctx, parameter_overrides=[
            Parameter(k, value=v) for k, v in params.items()]))

    def spin_until(self, cond, timeout=20.0):
        import time
        end = time.monotonic() + timeout
        while not cond():
            assert time.monotonic() < end, 'condition not reached (hang guard)'
            self.ex.spin_once(timeout_sec=0.01)

    def settle(self, rounds=30):
        """Dispatch what is queued (and a few 2 ms loss waits); nothing is expected to come."""
        for _ in range(rounds):
            self.ex.spin_once(timeout_sec=0.005)

    def connect(self, est=None, ctrl=None):
        """Wait until the driver and the nodes see each other on every topic they share."""
        d = self.driver
        pairs = []
        for node in (est, ctrl):
            if node is not None:
                pairs += [(d.pub_clock, (est is not None) + (ctrl is not None)),
                          (node.pub_diag, 1)]
        if est is not None:
            pairs += [(d.pub_meas, 1), (d.pub_cmd, 1), (est.pub_est, 1 + (ctrl is not None))]
        if ctrl is not None:
            pairs += [(d.pub_est, 1), (ctrl.pub_cmd, 1 + (est is not None))]
        self.spin_until(lambda: all(p.get_subscription_count() >= n for p, n in pairs))

    def close(self):
        for n in self.nodes:
            self.ex.remove_node(n)
            n.destroy_node()
        self.ex.shutdown()
        rclpy.shutdown(context=self.ctx)


@pytest.fixture
def h():
    harness = Harness()
    try:
        yield harness
    finally:
        harness.close()


def vdp_controller(slew_rate=0.0):
    from mems_control.config.controller import controller_params
    v = {p.name: p.default for p in controller_params('vdp_duffing')}
    model = model_from_values('vdp_duffing', v)
    return HInfController(model, FlatSetpoint(model, reference_from_values(v)),
                          weight_matrix('Q', v['Q'], 4), v['r'], v['rho'], v['method'],
                          v['feedforward'], v['u_max'], v['ff_gate'], slew_rate=slew_rate)


# --------------------------------------------------------------------------------------------
# controller watchdog
# --------------------------------------------------------------------------------------------

def run_until_safe(h, ctrl, n, last=1):
    """Run estimates at samples 0..last, then clocks only, until the safe command.

    Estimates at samples 0..last with their clocks (clock first, as in the loop), then
    clocks only: the commands, by stamp.
    """
    d = h.driver
    for k in range(last + 1):
        d.clock(k * TS)
        d.estimate(k * TS, X_HAT * (1 + 0.1 * k))
        h.spin_until(lambda: len(d.commands) == k + 1)
    for k in range(last + 1, last + 2 + n):
        d.clock(k * TS)
        h.settle(5)
    h.spin_until(lambda: any(s == (last + 1 + n) * TS for s, _ in d.commands))
    return dict((s, u[0]) for s, u in d.commands)


@pytest.mark.parametrize('mode', ['zero', 'hold'])
def test_controller_safe_state_and_recovery(h, mode):
    n = 3
    ctrl = h.node(ControllerNode, watchdog_periods=n, safe_mode=mode, safe_decay=0.02,
                  rho_min_period=0.0)
    h.connect(ctrl=ctrl)
    d = h.driver
    cmds = run_until_safe(h, ctrl, n)
    # samples 2..4 (ages 1..3 periods) get no command; 5 (age 4 > 3) the safe one
    assert sorted(cmds) == [0, TS, 5 * TS], sorted(cmds)
    twin = vdp_controller()
    u0 = twin.compute(0.0, X_HAT)
    u1 = twin.compute(0.01, X_HAT * 1.1)
    assert cmds[0] == u0 and cmds[TS] == u1
    want = 0.0 if mode == 'zero' else u1 * math.exp(-(0.05 - 0.01) / 0.02)
    assert cmds[5 * TS] == pytest.approx(want, rel=0, abs=1e-12)
    h.spin_until(lambda: any(v['safe_state'] == 'True' for _, _, v in d.status('controller')))
    level, message, values = next(s for s in d.status('controller')
                                  if s[2]['safe_state'] == 'True')
    assert level == DiagnosticStatus.ERROR and message.startswith('safe state:')
    assert values['safe_entries'] == '1' and float(values['estimate_age_periods']) == 4.0
    # one safe command per tick while safe
    d.clock(6 * TS)
    h.spin_until(lambda: len(d.commands) == 4)
    assert d.commands[-1][0] == 6 * TS
    assert twin.external_command(0.05, want) == pytest.approx(want, abs=1e-12)
    u_safe6 = twin.external_command(0.06, 0.0 if mode == 'zero'
                                    else u1 * math.exp(-(0.06 - 0.01) / 0.02))
    assert d.commands[-1][1][0] == pytest.approx(u_safe6, rel=0, abs=1e-12)
    # a fresh estimate: back to the law, the same command as the core with this history
    d.estimate(7 * TS, X_HAT * 0.7)
    h.spin_until(lambda: len(d.commands) == 5)
    assert d.commands[-1][0] == 7 * TS
    assert d.commands[-1][1][0] == twin.compute(0.07, X_HAT * 0.7)
    assert not ctrl.watchdog.safe
    h.spin_until(lambda: d.status('controller')[-1][2]['safe_state'] == 'False')
    assert d.status('controller')[-1][0] != DiagnosticStatus.ERROR


def test_late_estimate_of_a_live_estimator_is_waited_for_a_dead_one_goes_safe_without_a_tick(h):
    """Late versus dead, through the liveliness of `estimator_alive`.

    A stub offers the estimator's liveliness writer: the controller's link is alive, and
    clocks past `watchdog_periods` without an estimate get no command (the late estimate is
    waited for), unless the liveliness lapsed meanwhile (a busy machine delays the
    middleware's assertions: then the lapse with the overdue estimate is dead, by the rule
    the core tests hold exactly). The writer destroyed (the estimator gone): the latest
    sample is answered with the safe command with no further /clock (at once, or after the
    controller's own silence a lease later, by its recheck timer).
    """
    from std_msgs.msg import Empty
    from mems_control.ros.loop_node import ALIVE_TOPIC, liveliness_qos
    ctrl = h.node(ControllerNode, watchdog_periods=2, watchdog_late_periods=50,
                  rho_min_period=0.0)
    d = h.driver
    # the estimator's process: its own context (DDS participant); within one participant
    # the middleware reports no liveliness (the link stays unknown: the period count)
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx)
    estimator = Node('estimator_stub', context=ctx)
    alive = estimator.create_publisher(Empty, ALIVE_TOPIC, liveliness_qos(offered=True))
    h.connect(ctrl=ctrl)
    h.spin_until(lambda: ctrl.watchdog.state == 'alive')
    for k in (0, 1):
        d.clock(k * TS)
        d.estimate(k * TS, X_HAT)
        h.spin_until(lambda: len(d.commands) == k + 1)
    changes = ctrl._alive.changes
    for k in range(2, 9):                        # ages 1..7 periods > 2: late, alive
        d.clock(k * TS)
        h.settle(5)
    if ctrl._alive.changes == changes:           # no lapse of liveliness meanwhile
        assert [s for s, _ in d.commands] == [0, TS] and not ctrl.watchdog.safe
        assert ctrl.watchdog.state == 'alive' and ctrl.watchdog.late_ticks == 5
    try:
        estimator.destroy_publisher(alive)       # the estimator is gone
    finally:
        estimator.destroy_node()
        rclpy.shutdown(context=ctx)
    h.spin_until(lambda: ctrl.watchdog.state == 'lost'
                 and any(s == 8 * TS for s, _ in d.commands))
    assert d.commands[-1][0] == 8 * TS and d.commands[-1][1][0] == 0.0
    assert ctrl.watchdog.safe
    assert ctrl.watchdog.dead_entries >= 1
    h.spin_until(lambda: any(v['safe_state'] == 'True' and v['estimator_link'] == 'lost'
                             for _, _, v in d.status('controller')))
    d.estimate(9 * TS, X_HAT)                    # an estimate ends it, as always
    d.clock(9 * TS)
    h.spin_until(lambda: d.commands[-1][0] == 9 * TS)
    assert d.commands[-1][1][0] != 0.0 and not ctrl.watchdog.safe


def test_estimate_for_a_sample_answered_by_a_safe_command_ends_the_safe_state(h):
    """End the safe state on an estimate for a sample the safe command answered.

    Lockstep order: /clock k reaches the controller before the estimate k. When the
    estimate resumes at a sample the safe command has answered, it ends the safe state but
    gives no second command for that sample; the next sample is commanded by the law.
    """
    ctrl = h.node(ControllerNode, watchdog_periods=2, rho_min_period=0.0)
    h.connect(ctrl=ctrl)
    d = h.driver
    run_until_safe(h, ctrl, 2)                   # safe command at sample 4
    d.estimate(4 * TS, X_HAT)
    h.settle()
    assert not ctrl.watchdog.safe and ctrl.watchdog.superseded == 1
    assert [s for s, _ in d.commands] == [0, TS, 4 * TS]
    d.clock(5 * TS)
    d.estimate(5 * TS, X_HAT)
    h.spin_until(lambda: len(d.commands) == 4)
    assert d.commands[-1][0] == 5 * TS and not ctrl.watchdog.safe and ctrl.watchdog.entries == 1


def test_watchdog_off_never_goes_safe(h):
    ctrl = h.node(ControllerNode, watchdog_periods=0, rho_min_period=0.0)
    h.connect(ctrl=ctrl)
    d = h.driver
    d.clock(0)
    d.estimate(0, X_HAT)
    h.spin_until(lambda: len(d.commands) == 1)
    for k in range(1, 30):
        d.clock(k * TS)
    h.settle()
    assert len(d.commands) == 1 and not ctrl.watchdog.safe and ctrl.watchdog.entries == 0


def test_slew_rate_parameter_limits_node_commands(h):
    """Limit the node's commands by the slew_rate parameter.

    slew_rate set at runtime (validated: -1 refused): consecutive commands differ by at
    most slew_rate·Ts, the safe command included; counted as slew_limited.
    """
    ctrl = h.node(ControllerNode, watchdog_periods=1, rho_min_period=0.0)
    h.connect(ctrl=ctrl)
    bad = ctrl.set_parameters([Parameter('slew_rate', value=-1.0)])[0]
    assert not bad.successful and 'slew_rate' in bad.reason
    assert ctrl.set_parameters([Parameter('slew_rate', value=100.0)])[0].successful
    d = h.driver
    for k, s in enumerate((1, -40, 40, -40, 40)):
        d.clock(k * TS)
        d.estimate(k * TS, X_HAT * s)
        h.spin_until(lambda: len(d.commands) == k + 1)
    for k in range(5, 12):                       # safe from sample 6: 0 reached by slewing
        d.clock(k * TS)
    h.spin_until(lambda: len(d.commands) == 11)
    u = np.array([c[1][0] for c in d.commands])
    t = np.array([c[0] for c in d.commands]) * 1e-9
    assert [c[0] for c in d.commands] == [k * TS for k in (0, 1, 2, 3, 4, *range(6, 12))]
    assert np.all(np.abs(np.diff(u)) <= 100.0 * np.diff(t) + 1e-12)
    assert ctrl.ctrl.diagnostics()['slew_limited'] >= 4
    for k in range(5, 11):                       # the safe 0, reached at 100 V per unit
        step = 100.0 * (t[k] - t[k - 1])
        assert u[k] == pytest.approx(u[k - 1] - np.clip(u[k - 1], -step, step), abs=1e-12)


def test_adaptive_controller_hold_safe_command_within_bounds(h):
    """Keep the adaptive controller's hold safe command within its bounds.

    The microactuator's controller: 'hold' decays the last command, stays in [0, u_max].
    """
    names = actuator_methods.ESTIMATE_NAMES
    ctrl = h.node(ControllerNode, model='microactuator', method='adaptive_fuzzy',
                  watchdog_periods=1, safe_mode='hold', safe_decay=0.5)
    h.connect(ctrl=ctrl)
    d = h.driver
    est = [-0.005, 0.0, 0.0, 0.0, 0.0]      # below the reference: the law pushes, u > 0
    d.clock(0)
    d.estimate(0, est, names)
    d.clock(TS)
    d.estimate(TS, est, names)
    h.spin_until(lambda: len(d.commands) == 2)
    d.clock(2 * TS)
    d.clock(3 * TS)
    h.spin_until(lambda: len(d.commands) == 3)
    u1 = d.commands[1][1][0]
    assert 0.0 < u1 <= 3.0
    assert d.commands[2][0] == 3 * TS
    assert d.commands[2][1][0] == pytest.approx(u1 * math.exp(-0.02 / 0.5), abs=1e-12)
    assert ctrl.watchdog.safe


# --------------------------------------------------------------------------------------------
# estimator: predictions through dropouts, degraded, gaps
# --------------------------------------------------------------------------------------------

def twin_filter(node):
    return estimator_from_values('vdp_duffing', node.params.values)


def y_at(k):
    return [0.5 * math.cos(0.3 * k), 0.4 * math.sin(0.2 * k)]


def u_at(k):
    return 0.2 * math.sin(0.7 * k)


def measured_sample(h, k):
    d = h.driver
    d.measure(k * TS, y_at(k))
    d.clock(k * TS)


def test_estimator_predicts_max_predictions_then_degrades_then_recovers(h):
    """Through /clock alone the estimator predicts max_predictions samples, then degrades.

    Samples 0, 1 measured; then /clock only: exactly max_predictions predictions, each the
    pure time update of an independent filter (y = None) with the command answering the
    sample before; then none, `degraded` (ERROR, at once); a measurement ends it.
    """
    m = 4
    est = h.node(EstimatorNode, max_predictions=m, theta=0.01)
    h.connect(est=est)
    d = h.driver
    ref = twin_filter(est)
    want = {}
    for k in range(2 + m + 3):
        if k < 2:
            measured_sample(h, k)
        else:
            d.clock(k * TS)
        if k < 2 + m:
            want[k * TS] = ref.step(k * 0.01, y_at(k) if k < 2 else None, u_at(k - 1)
                                    if k else 0.0)
            h.spin_until(lambda: len(d.estimates) == k + 1)
        else:
            ref.step(k * 0.01, None, u_at(k - 1))
            h.spin_until(lambda: est.prev_ns == k * TS)
        d.command(k * TS, u_at(k))      # the controller's (or the watchdog's) answer
        h.spin_until(lambda: k * TS in est.commands)
    got = dict((s, x) for s, x in d.estimates)
    assert sorted(got) == sorted(want)
    for s, x in want.items():
        np.testing.assert_allclose(got[s], x, rtol=0, atol=1e-12)
    assert est.degraded and est.consecutive_missing == m + 3
    h.spin_until(lambda: any(v.get('degraded') == 'True' for _, _, v in d.status('estimator')))
    level, message, values = next(s for s in d.status('estimator')
                                  if s[2].get('degraded') == 'True')
    assert level == DiagnosticStatus.ERROR and message.startswith('degraded:')
    assert values['consecutive_missing'] == str(m + 1) and values['predictions'] == str(m + 1)
    k = 2 + m + 3
    measured_sample(h, k)
    x = ref.step(k * 0.01, y_at(k), u_at(k - 1))
    h.spin_until(lambda: len(d.estimates) == 2 + m + 1)
    np.testing.assert_allclose(d.estimates[-1][1], x, rtol=0, atol=1e-12)
    assert not est.degraded and est.consecutive_missing == 0
    h.spin_until(lambda: d.status('estimator')[-1][2]['degraded'] == 'False')
    assert est.predictions == m + 3 and est.unpublished_predictions == 3


def test_unannounced_gaps_are_stepped_through(h):
    """The filter is stepped with y = None through the samples nothing announced.

    Samples 0, 1 measured (the clock period becomes known). A measurement at sample 3 with
    no /clock for 2 (2 periods ahead of the clock: not `future`), then a /clock at 7 with none
    for 4..6: the filter steps through the time that passed, not one period, unpublished; 3
    and 7 are published.
    """
    est = h.node(EstimatorNode)
    h.connect(est=est)
    d = h.driver
    ref = twin_filter(est)
    for k in (0, 1):
        measured_sample(h, k)
        ref.step(k * 0.01, y_at(k), u_at(k - 1) if k else 0.0)
        h.spin_until(lambda: len(d.estimates) == k + 1)
        d.command(k * TS, u_at(k))
        h.spin_until(lambda: k * TS in est.commands)
    ref.step(0.02, None, u_at(1))
    d.measure(3 * TS, y_at(3))
    x3 = ref.step(0.03, y_at(3), u_at(1))
    h.spin_until(lambda: len(d.estimates) == 3)
    assert d.estimates[-1][0] == 3 * TS
    np.testing.assert_allclose(d.estimates[-1][1], x3, rtol=0, atol=1e-12)
    one_period = twin_filter(est)
    for k in (0, 1):
        one_period.step(k * 0.01, y_at(k), u_at(k - 1) if k else 0.0)
    assert np.max(np.abs(one_period.step(0.03, y_at(3), u_at(1)) - x3)) > 1e-6
    d.command(3 * TS, u_at(3))
    h.spin_until(lambda: 3 * TS in est.commands)
    for k in (4, 5, 6):
        ref.step(k * 0.01, None, u_at(3))
    x7 = ref.step(0.07, None, u_at(3))
    d.clock(7 * TS)
    h.spin_until(lambda: len(d.estimates) == 4)
    assert d.estimates[-1][0] == 7 * TS
    np.testing.assert_allclose(d.estimates[-1][1], x7, rtol=0, atol=1e-12)
    assert est.predictions == 5 and est.unpublished_predictions == 4
    assert est.consecutive_missing == 4 and not est.degraded


# --------------------------------------------------------------------------------------------
# clock jump back (restarted plant) and future stamps
# --------------------------------------------------------------------------------------------

def test_clock_jump_back_resets_estimator_and_controller(h):
    """A clock that jumps back (a restarted plant) resets the estimator and the controller.

    After 5 samples the plant restarts: its measurement at 0 comes before the /clock at 0
    (rejected stale, kept), the clock jumps back: both nodes reset (clock_resets 1), the
    estimator's first output is the fresh filter's first step, the controller's command a
    fresh controller's; the new stamps 0, 1, 2 go through.
    """
    est = h.node(EstimatorNode)
    ctrl = h.node(ControllerNode, rho_min_period=0.0)
    h.connect(est, ctrl)
    d = h.driver
    for k in range(5):
        measured_sample(h, k)
        h.spin_until(lambda: len(d.commands) == k + 1)
    fresh_est, fresh_ctrl = twin_filter(est), vdp_controller()
    n_est, n_cmd = len(d.estimates), len(d.commands)
    measured_sample(h, 0)
    h.spin_until(lambda: len(d.estimates) == n_est + 1 and len(d.commands) == n_cmd + 1)
    x0 = fresh_est.step(0.0, y_at(0), 0.0)
    np.testing.assert_allclose(d.estimates[-1][1], x0, rtol=0, atol=1e-12)
    assert d.estimates[-1][0] == 0 and d.commands[-1][0] == 0
    assert d.commands[-1][1][0] == fresh_ctrl.compute(0.0, d.estimates[-1][1])
    assert est.clock_resets == 1 and ctrl.clock_resets == 1
    for k in (1, 2):
        measured_sample(h, k)
        h.spin_until(lambda: len(d.commands) == n_cmd + 1 + k)
        assert d.estimates[-1][0] == k * TS and d.commands[-1][0] == k * TS
    est.publish_diagnostics()
    h.spin_until(lambda: d.status('estimator') and
                 d.status('estimator')[-1][2].get('clock_resets') == '1')


def test_future_stamps_rejected_and_counted(h):
    """Inputs stamped more than 2 periods after the latest /clock are rejected as `future`.

    Once the clock's period is known, a measurement (estimator) or an estimate (controller)
    stamped so is rejected and counted on /diagnostics; FUTURE_PERIODS ahead is accepted.
    """
    est = h.node(EstimatorNode)
    ctrl = h.node(ControllerNode, rho_min_period=0.0, watchdog_periods=0)
    h.connect(est, ctrl)
    d = h.driver
    d.clock(0)
    d.clock(TS)
    h.spin_until(lambda: est.period_ns == TS and ctrl.period_ns == TS)
    ahead = (1 + FUTURE_PERIODS) * TS          # the latest /clock is at TS
    d.measure(ahead + 1, y_at(2))
    d.estimate(ahead + 1, X_HAT)
    h.settle()
    assert dict(est.rejections.counts) == {'future': 1}
    assert dict(ctrl.rejections.counts) == {'future': 1}
    d.estimate(ahead, X_HAT)
    h.spin_until(lambda: any(c[0] == ahead for c in d.commands))
    ctrl.publish_diagnostics()
    h.spin_until(lambda: d.status('controller') and
                 d.status('controller')[-1][2].get('rejected.future') == '1')


def test_clock_remapped_per_device():
    """Two devices in one domain: `-r /clock:=/dev1/clock` moves the nodes' /clock.

    This is the README's advice, beside `__ns:=/dev1` for the relative loop topics.
    """
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx, args=['--ros-args', '-r', '__ns:=/dev1',
                                  '-r', '/clock:=/dev1/clock'])
    try:
        nodes = [EstimatorNode(context=ctx), ControllerNode(context=ctx, parameter_overrides=[
            Parameter('rho_min_period', value=0.0)])]
        for node in nodes:
            topics = {s.topic_name for s in node.subscriptions}
            assert '/dev1/clock' in topics and '/clock' not in topics, topics
            node.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)
