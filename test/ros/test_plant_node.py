"""The `plant` node: topics, timing, input validation, parameters, process entry.

Topics, lockstep and realtime timing, input validation, runtime parameters, contact; and the
process entry (bad parameter files, signals).

Executors are spun in-process with bounded `spin_once` loops; every test has its own
rclpy Context. Wall-time bounds below are generous guards against hangs, not assertions on
speed (except the realtime rate test, whose bound is stated).
"""
import contextlib
import math
import signal
import time

import numpy as np
import pytest
import rclpy
import rclpy.context
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.executors import SingleThreadedExecutor
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from mems_sim.integrate import NoiseModel
from mems_sim.models import make_model
from mems_control.ros.plant_node import PlantNode
from mems_sim.simulator import PlantSimulator

NS = 1_000_000_000
QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)


def to_ns(stamp):
    return stamp.sec * NS + stamp.nanosec


def to_stamp(ns):
    return Time(sec=ns // NS, nanosec=ns % NS)


# --------------------------------------------------------------------------------------------
# harness
# --------------------------------------------------------------------------------------------

class FakeController(Node):
    """A controller stand-in that answers measurements by a policy.

    Answers each measurement with `policy(self, stamp_ns, y)` (None: no answer) on
    `voltage_command`, stamped with the measurement's stamp; with `hold_dropped`, answers a
    /clock tick that came without a measurement (a dropped sample, which the lockstep plant
    waits for too) with the last command sent. Records what the plant sends.
    """

    def __init__(self, context, policy, name='fake_controller', hold_dropped=False):
        super().__init__(name, context=context)
        self.policy = policy
        self.hold_dropped = hold_dropped
        self.held = 0.0
        self.pub = self.create_publisher(JointState, 'voltage_command', QOS)
        self.meas = []           # (stamp_ns, names, positions, wall time)
        self.true = {}           # stamp_ns -> (names, positions)
        self.sent = {}           # stamp_ns -> u of the (last) valid answer to that sample
        self.diag = []
        self.clock = []
        self.create_subscription(JointState, 'measurement', self._on_meas, QOS)
        self.create_subscription(JointState, 'true_state', self._on_true, QOS)
        self.create_subscription(DiagnosticArray, '/diagnostics', self.diag.append, 100)
        self.create_subscription(Clock, '/clock', self._on_clock, QOS)

    def _on_clock(self, msg):
        stamp = to_ns(msg.clock)
        self.clock.append(stamp)
        # measurement k is published before /clock k, and in one process it is delivered first
        if self.hold_dropped and not (self.meas and self.meas[-1][0] == stamp):
            self.send(stamp, [self.held])

    def _on_meas(self, msg):
        stamp = to_ns(msg.header.stamp)
        y = np.array(msg.position)
        self.meas.append((stamp, list(msg.name), list(msg.position), time.monotonic()))
        u = self.policy(self, stamp, y)
        if u is not None:
            self.send(stamp, [u])
            self.sent[stamp] = self.held = float(u)

    def _on_true(self, msg):
        self.true[to_ns(msg.header.stamp)] = (list(msg.name), list(msg.position))

    def send(self, stamp_ns, effort, names=('voltage',)):
        msg = JointState()
        msg.header.stamp = to_stamp(stamp_ns)
        msg.name = list(names)
        msg.effort = [float(e) for e in effort]
        self.pub.publish(msg)


class Loop:
    """A context, an executor and the nodes on it; `close()` tears all down."""

    def __init__(self, executor='events'):
        self.ctx = rclpy.context.Context()
        rclpy.init(context=self.ctx)
        self.ex = (EventsExecutor(context=self.ctx) if executor == 'events'
                   else SingleThreadedExecutor(context=self.ctx))
        self.nodes = []

    def add(self, node):
        self.ex.add_node(node)
        self.nodes.append(node)
        return node

    def plant(self, namespace=None, **params):
        params = {'duration': 1.0, 'start_delay': 0.05, **params}
        kw = {} if namespace is None else {'namespace': namespace}
        return self.add(PlantNode(context=self.ctx, parameter_overrides=[
            Parameter(k, value=v) for k, v in params.items()], **kw))

    def controller(self, policy, **kw):
        return self.add(FakeController(self.ctx, policy, **kw))

    def spin_until(self, cond, timeout=15.0):
        """Spin until cond() holds (True) or `timeout` wall seconds pass (False)."""
        end = time.monotonic() + timeout
        while not cond():
            if time.monotonic() > end:
                return False
            self.ex.spin_once(timeout_sec=0.01)
        return True

    def spin_for(self, seconds):
        self.spin_until(lambda: False, seconds)

    def close(self):
        for n in self.nodes:
            self.ex.remove_node(n)
            n.destroy_node()
        self.ex.shutdown()
        if self.ctx.ok():
            rclpy.shutdown(context=self.ctx)


@contextlib.contextmanager
def ros_loop(executor='events'):
    loop = Loop(executor)
    try:
        yield loop
    finally:
        loop.close()


@pytest.fixture
def loop():
    with ros_loop() as lp:
        yield lp


def feedback(ctrl, stamp, y):
    """Answer with a policy that depends on the measurement (noise enters the trajectory)."""
    return 0.5 * math.sin(stamp * 1e-9) - 0.3 * y[0]


def offline_twin(plant, commands):
    """Run a `PlantSimulator` with the node's parameters on `commands`.

    Fed `commands[stamp]` (held when absent); returns the list of states at each sample and
    the final state.
    """
    v = plant.params.values
    model = make_model(plant.model_name, {k: v[k] for k in plant.sim.model.params.__dict__},
                       input_mode=v['input_mode'])
    sim = PlantSimulator(model, v['initial_state'], v['dt'], v['substeps'], v['measured'],
                         v['sigma_w'], v['sigma_v'], v['dropout'], v['seed'],
                         v['disturbance_bias'])
    u, xs = 0.0, []
    while sim.t < v['duration'] - 1e-12:
        xs.append((sim.t_ns, sim.x.copy()))
        u = commands.get(sim.t_ns, u)
        if sim.step(u):
            break
    return xs, sim.x


# --------------------------------------------------------------------------------------------
# topics
# --------------------------------------------------------------------------------------------

EXPECTED_TOPICS = {
    'measurement': 'sensor_msgs/msg/JointState',
    'true_state': 'sensor_msgs/msg/JointState',
    'voltage_command': 'sensor_msgs/msg/JointState',
    '/clock': 'rosgraph_msgs/msg/Clock',
    '/diagnostics': 'diagnostic_msgs/msg/DiagnosticArray',
}


def expected(ns):
    return {(t if t.startswith('/') else f'{ns.rstrip("/")}/{t}'): ty
            for t, ty in EXPECTED_TOPICS.items()}


def test_topic_names_and_types(loop):
    """Relative loop topics (so `-r __ns:=/dev1` works), absolute /clock and /diagnostics."""
    plant = loop.plant(autostart=False)
    plant2 = loop.plant(namespace='/dev1', autostart=False)
    probe = loop.add(Node('probe', context=loop.ctx))
    want = {**expected('/'), **expected('/dev1')}

    def graph():
        return dict(probe.get_topic_names_and_types())

    def complete():
        g = graph()
        return all(t in g for t in want)

    assert loop.spin_until(complete, 10.0), f'topics seen: {graph()}'
    g = graph()
    for topic, ty in want.items():
        assert g[topic] == [ty], (topic, g[topic])
    assert plant.get_fully_qualified_name() == '/plant'
    assert plant2.get_fully_qualified_name() == '/dev1/plant'


# --------------------------------------------------------------------------------------------
# lockstep
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize('executor', ['events', 'single'])
def test_measured_subset_and_stamps(executor):
    """Measure the subset x1, x3 at exact stamps.

    measurement carries x1, x3 only; true_state x1..x4; σ_v = 0 so measurement equals
    true_state's x1, x3 exactly; stamps (and /clock) are k·dt in exact nanoseconds.
    """
    with ros_loop(executor) as lp:
        plant = lp.plant(duration=0.2)
        ctrl = lp.controller(lambda c, s, y: 0.2)
        assert lp.spin_until(lambda: plant.finished), 'lockstep run did not finish'
        assert plant.finish_reason == 'duration' and plant.misses == 0
        lp.spin_for(0.1)          # let the last true_state/clock messages arrive
    stamps = [m[0] for m in ctrl.meas]
    assert stamps == [k * 10_000_000 for k in range(20)], stamps
    assert sorted(ctrl.true) == stamps and ctrl.clock[:20] == stamps
    for stamp, names, pos, _ in ctrl.meas:
        tnames, tpos = ctrl.true[stamp]
        assert names == ['x1', 'x3'] and len(pos) == 2
        assert tnames == ['x1', 'x2', 'x3', 'x4'] and len(tpos) == 4
        assert pos == [tpos[0], tpos[2]]
    assert abs(plant.sim.t - 0.2) <= 1e-12 and plant.sim.k == 20
    assert plant.pacing.u == 0.2


NOISY = dict(sigma_w=0.05, sigma_v=0.02, dropout=0.1, duration=1.0)


def lockstep_run(seed):
    with ros_loop() as lp:
        plant = lp.plant(seed=seed, **NOISY)
        ctrl = lp.controller(feedback, hold_dropped=True)
        assert lp.spin_until(lambda: plant.finished), 'lockstep run did not finish'
        lp.spin_for(0.05)
        twin_xs, twin_final = offline_twin(plant, ctrl.sent)
        result = dict(true={s: tuple(p) for s, (_, p) in ctrl.true.items()},
                      meas=[(s, tuple(p)) for s, _, p, _ in ctrl.meas],
                      sent=dict(ctrl.sent), final=plant.sim.x.copy(), misses=plant.misses,
                      reason=plant.finish_reason, twin=(twin_xs, twin_final))
    return result


def test_lockstep_determinism():
    """Run lockstep bit for bit again, and as the offline simulator.

    Same seed: bit-identical trajectories, measurements and commands over two runs;
    different seed: different. The node's trajectory is also bit-identical to an offline
    PlantSimulator fed the commands the controller sent (each sample stepped once, with the
    answer to that sample, held over dropped samples).
    """
    a, b, c = lockstep_run(3), lockstep_run(3), lockstep_run(4)
    for r in (a, b, c):
        assert r['reason'] == 'duration' and r['misses'] == 0
        assert len(r['true']) == 100, len(r['true'])
        assert 75 <= len(r['meas']) < 100, 'dropout 0.1 drops some samples'
    assert a['true'] == b['true'] and a['meas'] == b['meas'] and a['sent'] == b['sent']
    assert np.array_equal(a['final'], b['final'])
    assert a['true'] != c['true'] and a['meas'] != c['meas']
    assert np.max(np.abs(a['final'] - c['final'])) > 1e-4
    for r in (a, c):
        twin_xs, twin_final = r['twin']
        assert [s for s, _ in twin_xs] == sorted(r['true'])
        for s, x in twin_xs:
            assert np.array_equal(x, r['true'][s]), s
        assert np.array_equal(twin_final, r['final'])


def test_lockstep_long_dropout_run(loop):
    """Step over a long run of lost samples without a miss.

    dropout 0.99, seed 1: 605 consecutive lost samples (checked offline), each waited for
    and answered on its /clock, are stepped over without a miss and without exhausting the
    stack (regression: lockstep once recursed _publish_sample → _advance per lost sample).
    """
    noise, run, longest = NoiseModel(4, 2, dropout=0.99, seed=1), 0, 0
    for _ in range(4500):
        run = run + 1 if noise.draw()[2] else 0
        longest = max(longest, run)
    assert longest >= 550, f'seed 1 no longer has a long dropout run ({longest})'
    plant = loop.plant(dropout=0.99, seed=1, substeps=1, duration=45.0)
    ctrl = loop.controller(lambda c, s, y: 0.1, hold_dropped=True)
    assert loop.spin_until(lambda: plant.finished, 60.0)
    assert plant.finish_reason == 'duration' and plant.sim.k == 4500 and plant.misses == 0
    assert 10 <= len(ctrl.meas) <= 120, len(ctrl.meas)


def test_lockstep_timeout_holds_last_command(loop):
    """Hold the last command when lockstep times out.

    A controller that answers only sample 0 (u = 0.7): the plant waits lockstep_timeout,
    counts a miss per sample and steps with u = 0.7 held; the trajectory equals the offline
    twin with u = 0.7 throughout. A valid runtime change of lockstep_timeout is taken.
    """
    plant = loop.plant(duration=0.2, lockstep_timeout=0.05)
    ctrl = loop.controller(lambda c, s, y: 0.7 if s == 0 else None)
    assert loop.spin_until(lambda: len(ctrl.meas) >= 5)
    res = plant.set_parameters([Parameter('lockstep_timeout', value=0.03)])[0]
    assert res.successful, res.reason
    assert loop.spin_until(lambda: plant.finished, 20.0)
    assert plant.finish_reason == 'duration'
    assert plant.misses == 19, plant.misses          # samples 1..19 unanswered
    assert plant.pacing.u == 0.7
    assert plant.params.values['lockstep_timeout'] == 0.03
    _, final = offline_twin(plant, {0: 0.7})
    assert np.array_equal(final, plant.sim.x)


def test_lockstep_waits_for_dropped_samples_too(loop):
    """Wait for dropped samples too in lockstep.

    dropout 0.3, seed 2: a controller that answers measurements only leaves each dropped
    sample unanswered: the plant waits lockstep_timeout for it (one miss per dropped sample,
    counted offline) instead of stepping past it.
    """
    noise = NoiseModel(4, 2, dropout=0.3, seed=2)
    dropped = sum(bool(noise.draw()[2]) for _ in range(20))
    assert 3 <= dropped <= 12, dropped
    plant = loop.plant(duration=0.2, dropout=0.3, seed=2, lockstep_timeout=0.02)
    ctrl = loop.controller(lambda c, s, y: 0.1)
    assert loop.spin_until(lambda: plant.finished, 30.0)
    assert plant.sim.k == 20 and len(ctrl.meas) == 20 - dropped
    assert plant.misses == dropped


def test_holding_reported_when_commands_stop(loop):
    """Report `holding` when commands stop, clear it when they resume.

    Commands for samples 0..4 only, then again from sample 12: after more than
    hold_warn_periods (3) samples without one the plant reports `holding` (WARN, at once) and
    holds u_4; the first command after that clears it.
    """
    plant = loop.plant(duration=0.3, lockstep_timeout=0.02, hold_warn_periods=3)
    ms = 10_000_000
    ctrl = loop.controller(lambda c, s, y: 0.1 * (s // ms) if not 5 <= s // ms < 12 else None)
    assert loop.spin_until(lambda: plant.finished, 30.0)
    loop.spin_for(0.1)
    statuses = [(st.level, st.message, {kv.key: kv.value for kv in st.values})
                for arr in ctrl.diag for st in arr.status if st.name.endswith(': plant')]
    held = [s for s in statuses if s[2]['holding'] == 'True']
    assert held and held[0][0] == DiagnosticStatus.WARN and held[0][1].startswith('holding')
    assert held[0][2]['u'] == '0.4'
    after = statuses[statuses.index(held[-1]) + 1:]
    assert after and all(s[2]['holding'] == 'False' for s in after)
    assert not plant.pacing.holding and plant.misses == 7


# --------------------------------------------------------------------------------------------
# realtime
# --------------------------------------------------------------------------------------------

def test_realtime_rate(loop):
    """Publish at the realtime rate.

    rate 100 Hz: measurements arrive at 60..130 Hz over 1.5 s of wall time (generous
    bound for a loaded machine), with consecutive sample stamps.
    """
    plant = loop.plant(mode='realtime', rate=100.0, duration=0.0)
    ctrl = loop.controller(lambda c, s, y: 0.1)
    assert loop.spin_until(lambda: len(ctrl.meas) >= 1, 10.0), 'realtime plant never started'
    loop.spin_for(1.5)
    t = [m[3] for m in ctrl.meas]
    rate = (len(t) - 1) / (t[-1] - t[0])
    assert 60.0 <= rate <= 130.0, f'realtime rate {rate:.1f} Hz for 100 Hz'
    stamps = [m[0] for m in ctrl.meas]
    assert stamps == [stamps[0] + k * 10_000_000 for k in range(len(stamps))]
    assert not plant.finished and plant.pacing.u == 0.1


# --------------------------------------------------------------------------------------------
# bad input
# --------------------------------------------------------------------------------------------

def test_bad_commands_rejected_and_counted(loop):
    """Reject and count bad commands, hold the last good one.

    At sample 5 the controller sends only bad commands: NaN, Inf, 2 efforts for 1 name,
    no effort, wrong name, duplicate names, stale / duplicate / future stamps. All are
    rejected and counted by reason; the plant holds the last good command (u_4), times out
    once, and goes on; the trajectory is the offline twin's with u_5 = u_4.
    """
    plant = loop.plant(duration=0.2, lockstep_timeout=0.3)
    seen_u = {}
    ms = 10_000_000

    def policy(c, stamp, y):
        k = stamp // ms
        seen_u[k] = plant.pacing.u                # the command the plant holds at this sample
        if k != 5:
            return 0.1 + 0.01 * k
        c.send(stamp, [math.nan])
        c.send(stamp, [math.inf])
        c.send(stamp, [1.0, 2.0])
        c.send(stamp, [])
        c.send(stamp, [1.0], names=['current'])
        c.send(stamp, [1.0, 1.0], names=['voltage', 'voltage'])
        c.send(3 * ms, [9.0])                # older than the last accepted (4 ms·10)
        c.send(4 * ms, [9.0])                # the last accepted stamp again
        c.send(6 * ms, [9.0])                # ahead of the current sample
        return None

    ctrl = loop.controller(policy)
    assert loop.spin_until(lambda: plant.finished, 20.0)
    loop.spin_for(0.1)
    assert plant.finish_reason == 'duration' and plant.sim.k == 20, 'node kept running'
    assert dict(plant.rejections.counts) == {'non_finite': 2, 'size': 2, 'names': 2,
                                             'stale': 1, 'duplicate': 1, 'future': 1}
    assert plant.rejections.total == 9
    assert plant.misses == 1
    assert seen_u[6] == pytest.approx(0.14, abs=0), 'last good command (u_4) held'
    assert plant.pacing.u == 0.1 + 0.01 * 19
    _, final = offline_twin(plant, ctrl.sent)
    assert 5 * ms not in ctrl.sent and np.array_equal(final, plant.sim.x)
    last = ctrl.diag[-1].status[0]
    values = {kv.key: kv.value for kv in last.values}
    assert values['rejected_inputs'] == '9' and values['rejected.non_finite'] == '2'
    assert values['command_misses'] == '1'


# --------------------------------------------------------------------------------------------
# parameters
# --------------------------------------------------------------------------------------------

INVALID = [('dt', -0.01), ('dt', 0.0), ('k', 0.0), ('dropout', 1.5), ('sigma_v', -1.0),
           ('substeps', 0), ('sigma_w', math.nan), ('disturbance_bias', [0.0, 1.0])]
READ_ONLY = [('model', 'microactuator'), ('measured', ['x1']), ('seed', 5),
             ('mode', 'realtime'), ('initial_state', [0.0, 0.0, 0.0, 0.0])]


def test_invalid_parameter_changes_refused_loop_keeps_running(loop):
    """Refuse invalid parameter changes; the loop keeps running.

    Each invalid value (what `ros2 param set` ends in) → successful False with a reason
    naming the parameter; the old value stays (parameter, committed values, simulator); a
    batch with one bad value is refused whole; the loop keeps running.
    """
    plant = loop.plant(duration=0.0, sigma_v=0.01)
    ctrl = loop.controller(feedback)
    assert loop.spin_until(lambda: len(ctrl.meas) >= 20)
    before = {n: plant.get_parameter(n).value for n, _ in INVALID + READ_ONLY}
    committed = dict(plant.params.values)
    sim_state = (plant.sim.dt, plant.sim.substeps, plant.sim.model.params, plant.sim.noise.dropout,
                 plant.sim.noise.sigma_v, plant.sim.noise.sigma_w, plant.sim.bias.tolist())
    for name, value in INVALID:
        res = plant.set_parameters([Parameter(name, value=value)])[0]
        assert not res.successful, (name, value)
        assert name in res.reason, (name, res.reason)
    for name, value in READ_ONLY:
        res = plant.set_parameters([Parameter(name, value=value)])[0]
        assert not res.successful and 'read-only' in res.reason, (name, res.reason)
    res = plant.set_parameters_atomically([Parameter('sigma_v', value=0.2),
                                           Parameter('k', value=0.0)])
    assert not res.successful and 'k' in res.reason
    after = {n: plant.get_parameter(n).value for n, _ in INVALID + READ_ONLY}
    assert after == before
    assert plant.params.values == committed
    assert sim_state == (plant.sim.dt, plant.sim.substeps, plant.sim.model.params,
                         plant.sim.noise.dropout, plant.sim.noise.sigma_v,
                         plant.sim.noise.sigma_w, plant.sim.bias.tolist())
    n = len(ctrl.meas)
    assert loop.spin_until(lambda: len(ctrl.meas) >= n + 20), 'loop stopped after refusals'
    assert not plant.finished and plant.misses == 0


def test_valid_runtime_sigma_v_change(loop):
    """Take a valid runtime change of sigma_v at once.

    σ_v 0 → 0.5 at runtime: residuals measurement − true_state are exactly 0 before and
    exactly 0.5·v_k after (v_k the seeded standard normals, 1e-12), switching once.
    """
    plant = loop.plant(duration=1.0, sigma_v=0.0, seed=5)
    ctrl = loop.controller(feedback)
    assert loop.spin_until(lambda: len(ctrl.meas) >= 30)
    res = plant.set_parameters([Parameter('sigma_v', value=0.5)])[0]
    assert res.successful, res.reason
    assert plant.get_parameter('sigma_v').value == 0.5 and plant.sim.noise.sigma_v == 0.5
    assert loop.spin_until(lambda: plant.finished)
    loop.spin_for(0.05)
    ref = NoiseModel(4, 2, sigma_v=1.0, seed=5)      # draw k is sample k's noise
    normals = [ref.draw()[1] for _ in range(100)]
    kinds = []
    for stamp, _, pos, _ in ctrl.meas:
        k = stamp // 10_000_000
        _, tpos = ctrl.true[stamp]
        r = np.array(pos) - np.array(tpos)[[0, 2]]
        if np.all(r == 0.0):
            kinds.append(0)
        else:
            assert np.allclose(r, 0.5 * normals[k], rtol=0, atol=1e-12), (k, r)
            kinds.append(1)
    assert kinds == sorted(kinds), 'one switch from noise-free to σ_v = 0.5'
    assert kinds.count(0) >= 30 and kinds.count(1) >= 30, kinds


# --------------------------------------------------------------------------------------------
# microactuator contact
# --------------------------------------------------------------------------------------------

def test_microactuator_contact_ends_run(loop):
    """End the run on plate contact.

    u = 3 (3 × pull-in) drives the plates into contact: finish_reason 'contact', finished,
    state finite with x ≥ 1, an ERROR diagnostic with contact True; no exception.
    """
    plant = loop.plant(model='microactuator', initial_state=[0.0, 0.0, 0.0], dt=0.05,
                       duration=0.0)
    ctrl = loop.controller(lambda c, s, y: 3.0)
    assert loop.spin_until(lambda: plant.finished, 30.0), 'no contact'
    loop.spin_for(0.1)
    assert plant.finish_reason == 'contact'
    assert np.all(np.isfinite(plant.sim.x)) and plant.sim.x[0] >= 1.0
    assert all(m[1] == ['x'] for m in ctrl.meas) and len(ctrl.meas) > 5
    assert all(names == ['x', 'v', 'q'] for names, _ in ctrl.true.values())
    last = ctrl.diag[-1].status[0]
    values = {kv.key: kv.value for kv in last.values}
    assert last.level == DiagnosticStatus.ERROR and values['contact'] == 'True'
    assert last.message == 'contact'
    n = len(ctrl.meas)
    loop.spin_for(0.2)
    assert len(ctrl.meas) == n, 'no samples after contact'


# --------------------------------------------------------------------------------------------
# process entry
# --------------------------------------------------------------------------------------------

def run_plant(run_node, ros_args, tmp_path, yaml_text, timeout=60):
    path = tmp_path / 'BAD.yaml'
    path.write_text(yaml_text)
    return run_node('plant', *ros_args(path), timeout=timeout, cwd=str(tmp_path)), path


def assert_clean_error(p, *needles):
    assert p.returncode != 0, p
    assert 'Traceback' not in p.stderr, p.stderr
    lines = [ln for ln in p.stderr.splitlines() if ln.startswith('error:')]
    assert len(lines) == 1, p.stderr
    for n in needles:
        assert n in lines[0], (n, lines[0])


@pytest.mark.parametrize('text', ['plant: [unclosed\n', 'plant: {a: 1\n'])
def test_malformed_yaml_clean_error(tmp_path, text, run_node, ros_args):
    p, path = run_plant(run_node, ros_args, tmp_path, text)
    assert_clean_error(p, str(path))
    assert 'yaml' in p.stderr.lower()


def test_missing_params_file_clean_error(tmp_path, run_node, ros_args):
    p = run_node('plant', *ros_args(tmp_path / 'nothere.yaml'))
    assert_clean_error(p, 'nothere.yaml')


@pytest.mark.parametrize('body,needles', [
    ('    bogus: 1.0\n', ['unknown parameter', 'bogus']),
    ('    model: nosuch\n', ['nosuch']),
    ('    sigma_v: -1.0\n', ['sigma_v']),
    ('    k: 0.0\n', ['k must be non-zero']),
    ('    initial_state: [1.0, 0.0]\n', ['initial state']),
    ('    mode: fast\n', ['mode']),
    ('    dt: -1.0\n', ['dt']),
    ('    dropout: 1.5\n', ['dropout']),
])
def test_bad_parameter_file_clean_error(tmp_path, body, needles, run_node, ros_args):
    p, _ = run_plant(run_node, ros_args, tmp_path, 'plant:\n  ros__parameters:\n' + body)
    assert_clean_error(p, *needles)


@pytest.mark.parametrize('sig,mode', [(signal.SIGTERM, 'lockstep'), (signal.SIGINT, 'realtime'),
                                      (signal.SIGTERM, 'realtime')])
def test_signal_ends_running_plant_cleanly(sig, mode, node_process, ros_args):
    """End a running plant process cleanly on a signal.

    A plant process looping with an in-process controller: SIGTERM/SIGINT → exit 0, no
    traceback.
    """
    proc = node_process('plant', *ros_args(params={'mode': mode, 'start_delay': 0.05},
                                           remaps={'__node': 'plant_proc'}))
    try:
        with ros_loop() as lp:
            ctrl = lp.controller(lambda c, s, y: 0.1, name='proc_controller')
            assert lp.spin_until(lambda: len(ctrl.meas) >= 20 or not proc.running,
                                 30.0), 'plant process did not start looping'
            assert proc.running, proc.describe()
            proc.stop(sig, timeout=15)
    finally:
        proc.close()
    proc.assert_clean_exit()


def test_periodic_diagnostics_wait_for_the_gap_after_a_tick(loop):
    """Send periodic /diagnostics in the gap after a tick.

    While ticks are answered, the timer's /diagnostics is sent by the next `tick_done`
    (the gap after a tick), not by the timer; idle, or when no tick came for a whole
    period, the timer sends it itself. Immediate ones (state changes) are not deferred.
    """
    plant = loop.plant(autostart=False, diagnostics_period=3600.0, diagnostics_clock='wall')
    sent = []
    plant.pub_diag.publish = sent.append
    plant._on_diagnostics_timer()                  # idle: at once
    assert len(sent) == 1
    plant.tick_done()
    plant._on_diagnostics_timer()                  # ticking: deferred
    assert len(sent) == 1
    plant.tick_done()                              # the gap: sent now, once
    plant.tick_done()
    assert len(sent) == 2
    plant._on_diagnostics_timer()                  # a tick since the last period: deferred
    plant._on_diagnostics_timer()                  # no tick in a whole period: sent
    assert len(sent) == 3
    plant.tick_done()
    plant._on_diagnostics_timer()
    plant.publish_diagnostics()                    # an immediate one clears the due one
    plant.tick_done()
    assert len(sent) == 4
    assert all(isinstance(m, DiagnosticArray) for m in sent)
