"""Fuzzing the loop nodes' inputs with random and adversarial messages.

The messages go as message objects and as raw CDR bytes (the loop subscriptions are raw,
parsed by `fast_io`).

Each node runs in-process on an EventsExecutor; a tester node publishes one message at a time
and spins until the node's subscription callback has been entered for it, so the order of
deliveries is the order of sending. Properties, per delivered message and per example:

* no exception leaves a callback (spin_once would raise it);
* it is either accepted or rejected with exactly one reason (one count of `rejections`);
  the reasons that depend only on the message (malformed, size, names, non_finite) are the
  ones its content calls for, judged with rclpy's deserializer and the rules of
  `ros_io.read_joint_state`; stamp reasons fall only on well-formed messages
  and agree with the stamps accepted before (no stamp gate behind an accepted stamp);
* accepted messages produce what they should: one command (and setpoint) per accepted
  estimate, one estimate per processed measurement, one plant step per command answering the
  current sample;
* every output on the wire is finite, the controller's voltage within ±u_max;
* the node's /diagnostics counts (`rejected_inputs`, `rejected.<reason>`) equal the
  rejections observed.

Hypothesis runs derandomized (fixed examples, no database) with a bounded number of examples;
one hand-written adversarial list per input fixes the exact counts by reason.
"""
import collections
import math
import struct
import sys
import time
from unittest import mock

import pytest
import rclpy
import rclpy.context
from builtin_interfaces.msg import Time
from hypothesis import HealthCheck, Phase, given, settings, strategies as st
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from mems_control.loop.clock_follower import FUTURE_PERIODS
from mems_control.ros.controller_node import ControllerNode
from mems_control.ros.estimator_node import EstimatorNode
from mems_control.ros import fast_io
from mems_control.ros.plant_node import PlantNode

# hostile inputs on purpose: huge finite commands, states and samples overflow the plant's and
# the filters' arithmetic (the run ends or the input is refused, as asserted)
pytestmark = [
    pytest.mark.filterwarnings(
        r'ignore:(overflow|invalid value) encountered:RuntimeWarning:mems_sim\.'),
    pytest.mark.filterwarnings(r'ignore:overflow encountered in dot:RuntimeWarning:numpy\.linalg'),
]

NS = 1_000_000_000
PERIOD = 10_000_000                    # dt = 0.01 of the vdp_duffing defaults, in ns
INT32_MAX = 2 ** 31 - 1
QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
DELIVERY_WALL = 10.0                   # guard against a hang, not a timing assertion
STRUCTURAL = ('malformed', 'size', 'names', 'non_finite')
STAMP_REASONS = ('duplicate', 'stale', 'future')
# no shrinking: every step of it re-runs a ROS sequence (minutes); the failing example is
# printed as drawn
FUZZ = settings(max_examples=25, deadline=None, derandomize=True, database=None,
                phases=(Phase.explicit, Phase.generate), suppress_health_check=list(HealthCheck))

# the nodes' inputs: topic -> (expected names, field)
STATE_NAMES = ('x1', 'x2', 'x3', 'x4')
INPUTS = {
    'plant': {'/voltage_command': (('voltage',), 'effort')},
    'estimator': {'/measurement': (('x1', 'x3'), 'position'),
                  '/voltage_command': (('voltage',), 'effort'), '/clock': None},
    'controller': {'/state_estimate': (STATE_NAMES, 'position'), '/clock': None},
}
OUTPUTS = {'plant': ('/measurement', '/true_state', '/clock'),
           'estimator': ('/state_estimate',),
           'controller': ('/voltage_command', '/setpoint')}
QUIET = [Parameter('diagnostics_period', value=3600.0)]
FACTORIES = {
    'plant': lambda ctx: PlantNode(context=ctx, parameter_overrides=QUIET + [
        Parameter('autostart', value=False), Parameter('duration', value=0.0),
        Parameter('lockstep_timeout', value=3600.0)]),
    'estimator': lambda ctx: EstimatorNode(context=ctx, parameter_overrides=QUIET + [
        Parameter('command_wait', value=60.0), Parameter('loss_wait', value=0.0)]),
    'controller': lambda ctx: ControllerNode(context=ctx, parameter_overrides=QUIET + [
        Parameter('rho_min_period', value=0.0)]),
}


def stamp_ns(sec, nanosec):
    return sec * NS + nanosec


def split_ns(ns):
    """(sec, nanosec) of a stamp, sec clamped to int32."""
    sec, nsec = divmod(ns, NS)
    return max(-2 ** 31, min(INT32_MAX, sec)), nsec


def joint_state(names, field, values, sec, nanosec, others=None, frame_id=''):
    msg = JointState()
    msg.header.stamp = Time(sec=sec, nanosec=nanosec)
    msg.header.frame_id = frame_id
    msg.name = list(names)
    for f in ('position', 'velocity', 'effort'):
        setattr(msg, f, [float(v) for v in (values if f == field else (others or {}).get(f, []))])
    return msg


def clock(sec, nanosec):
    return Clock(clock=Time(sec=sec, nanosec=nanosec))


def structural_reason(msg, names, field):
    """Return the rejection a message's content calls for (None: well formed).

    The rules of `ros_io.read_joint_state`: arrays as long as the names, exactly the expected
    names (any order, no repeat), finite values; first a stamp before 0 or with nanosec ≥ 1e9
    is malformed.
    """
    if msg.header.stamp.sec < 0 or msg.header.stamp.nanosec >= NS:
        return 'malformed'
    values = list(getattr(msg, field))
    if len(values) != len(msg.name):
        return 'size'
    if list(msg.name) != list(names) and (len(set(msg.name)) != len(msg.name)
                                          or set(msg.name) != set(names)):
        return 'names'
    if not all(math.isfinite(v) for v in values):
        return 'non_finite'
    return None


def as_message(payload, msg_type):
    """Return the message rclpy sees in `payload` (bytes are deserialized; None if they fail)."""
    if not isinstance(payload, bytes):
        return payload
    try:
        return deserialize_message(payload, msg_type)
    except RuntimeError:
        return None


# --------------------------------------------------------------------------------------------
# harness
# --------------------------------------------------------------------------------------------

def probe(node):
    """Return the node's counters a delivery may change besides its rejections."""
    pending = getattr(node, 'pending', None)
    return {'finished': bool(getattr(node, 'finished', False)),
            'pending': None if pending is None else ('meas' if pending[1] is not None
                                                     else 'pred'),
            'failures': getattr(node, 'failures', 0),
            'superseded': getattr(getattr(node, 'watchdog', None), 'superseded', 0),
            'resets': getattr(node, 'clock_resets', 0)}


class Delivery:
    """One message as the node's callback saw it.

    Its reason (None: accepted), the slice `outputs[start:end]` the callback published, the
    node's `probe` before and after.
    """

    def __init__(self, topic, payload, reason, start, end, before, after):
        self.topic, self.payload, self.reason = topic, payload, reason
        self.start, self.end, self.before, self.after = start, end, before, after


class Harness:
    """A context, an executor, a tester node and the node under test.

    The tester node has publishers on the inputs and a listener on the outputs; the node
    under test is rebuilt by `new_node()` for every example.
    """

    def __init__(self, kind):
        self.kind = kind
        self.ctx = rclpy.context.Context()
        rclpy.init(context=self.ctx)
        self.ex = EventsExecutor(context=self.ctx)
        self.tester = Node(f'fuzz_tester_{kind}', context=self.ctx)
        self.ex.add_node(self.tester)
        self.pubs = {t: self.tester.create_publisher(Clock if t == '/clock' else JointState, t,
                                                     QOS) for t in INPUTS[kind]}
        self.wire = collections.defaultdict(list)
        self.listeners = [self.tester.create_subscription(
            Clock if t == '/clock' else JointState, t,
            lambda m, t=t: self.wire[t].append(m), QOS) for t in OUTPUTS[kind]]
        self.node = None

    def close(self):
        self.drop_node()
        self.tester.destroy_node()
        self.ex.shutdown()
        if self.ctx.ok():
            rclpy.shutdown(context=self.ctx)

    def drop_node(self):
        if self.node is not None:
            self.ex.remove_node(self.node)
            self.node.destroy_node()
            self.node = None

    def new_node(self):
        self.drop_node()
        # the old node's endpoints must be gone, or they would count as the new one's
        self.spin_until(lambda: all(p.get_subscription_count() == 0 for p in self.pubs.values())
                        and all(s.get_publisher_count() == 0 for s in self.listeners),
                        'the old node never left the graph')
        self.wire.clear()
        self.deliveries = []
        self.errors = []
        self.outputs = []          # (topic, message) of every publication of the node
        bind = fast_io.publish_function        # capture what the node publishes fast
        with mock.patch.object(fast_io, 'publish_function',
                               lambda pub: self._captured(pub, bind(pub))):
            node = self.node = FACTORIES[self.kind](self.ctx)
        self.subs = {}
        for sub in node.subscriptions:
            if sub.topic_name in INPUTS[self.kind]:
                self.subs[sub.topic_name] = sub
                sub.callback = self._counted(node, sub.topic_name, sub.callback)
        assert set(self.subs) == {t for t in INPUTS[self.kind]
                                  if t != '/clock' or t in self.subs}
        for pub in node.publishers:            # and through `publish` (/diagnostics)
            pub.publish = self._captured(pub, pub.publish)
        self.ex.add_node(node)
        self.spin_until(lambda: all(p.get_subscription_count() >= 1 for t, p in self.pubs.items()
                                    if t in self.subs)
                        and all(s.get_publisher_count() >= 1 for s in self.listeners),
                        'the tester never matched the node')
        return node

    def has_clock(self):
        return '/clock' in self.subs

    def _counted(self, node, topic, callback):
        def counted(msg):
            assert node is self.node, 'a message reached a destroyed node'
            before = collections.Counter(self.node.rejections.counts)
            start, state = len(self.outputs), probe(self.node)
            try:
                callback(msg)
            except BaseException as exc:
                self.errors.append((topic, repr(exc)))
                raise
            diff = collections.Counter(self.node.rejections.counts)
            diff.subtract(before)
            changed = {k: c for k, c in diff.items() if c}
            assert sum(changed.values()) <= 1 and all(c == 1 for c in changed.values()), (
                f'one {topic} message counted as {changed}')
            reason = next(iter(changed), None)
            self.deliveries.append(Delivery(
                topic, msg, None if reason is None else reason.rsplit('.', 1)[-1], start,
                len(self.outputs), state, probe(self.node)))
        return counted

    def _captured(self, pub, publish):
        def captured(msg):
            self.outputs.append((pub.topic_name, as_message(msg, pub.msg_type)))
            return publish(msg)
        return captured

    def spin_until(self, cond, what):
        end = time.monotonic() + DELIVERY_WALL
        while not cond():
            assert time.monotonic() < end, what
            self.ex.spin_once(timeout_sec=0.005)

    def send(self, topic, payload):
        """Publish one message (object or bytes) and spin until the node's callback has run.

        Bytes that a plain (not raw) subscription cannot deserialize never reach the node
        (rclpy drops them): for those, spin a little and check nothing arrived.
        """
        n = len(self.deliveries)
        self.pubs[topic].publish(payload)
        sub = self.subs[topic]
        msg_type = Clock if topic == '/clock' else JointState
        if isinstance(payload, bytes) and not sub.raw and as_message(payload, msg_type) is None:
            for _ in range(5):
                self.ex.spin_once(timeout_sec=0.002)
            assert len(self.deliveries) == n, (
                f'undeserializable bytes reached the {topic} callback')
            return None
        self.spin_until(lambda: len(self.deliveries) > n, f'{topic} message never delivered')
        assert len(self.deliveries) == n + 1
        return self.deliveries[-1]

    def finish(self):
        """Every output on the wire too, and /diagnostics with the node's counts."""
        counts = collections.Counter(t for t, _ in self.outputs if t in OUTPUTS[self.kind])
        self.spin_until(lambda: all(len(self.wire[t]) >= c for t, c in counts.items()),
                        'outputs never arrived')
        n = len(self.outputs)
        self.node.publish_diagnostics()
        diag = [m for t, m in self.outputs[n:] if t == '/diagnostics']
        assert len(diag) == 1
        return {kv.key: kv.value for kv in diag[0].status[0].values}


@pytest.fixture
def harnesses():
    """Yield `get(kind)`, which gives the harness of `kind`, one at a time.

    Any other is closed first: all contexts share the test's ROS domain, so two harnesses
    would hear each other.
    """
    made = {}

    def get(kind):
        for other in [k for k in made if k != kind]:
            made.pop(other).close()
        if kind not in made:
            made[kind] = Harness(kind)
        return made[kind]
    yield get
    for h in made.values():
        h.close()


# --------------------------------------------------------------------------------------------
# properties
# --------------------------------------------------------------------------------------------

def check_example(h):
    """Check the properties every example (and every adversarial list) must satisfy."""
    assert not h.errors, h.errors
    for d in h.deliveries:
        if d.topic == '/clock':
            msg = as_message(d.payload, Clock)
            want = ('malformed' if msg is None or msg.clock.sec < 0
                    or msg.clock.nanosec >= NS else None)
        else:
            msg = as_message(d.payload, JointState)
            want = ('malformed' if msg is None
                    else structural_reason(msg, *INPUTS[h.kind][d.topic]))
        if want is not None or d.reason in STRUCTURAL:
            assert d.reason == want, (d.topic, d.reason, want, msg or d.payload)
        else:
            assert d.reason is None or d.reason in STAMP_REASONS, d.reason
    {'plant': check_plant, 'estimator': check_estimator,
     'controller': check_controller}[h.kind](h)
    u_max = h.node.params.values.get('u_max')
    for topic in OUTPUTS[h.kind]:
        for m in h.wire[topic]:
            if topic == '/clock':
                continue
            vals = list(m.position) + list(m.velocity) + list(m.effort)
            assert vals and all(math.isfinite(v) for v in vals), (topic, vals)
            if topic == '/voltage_command':
                assert abs(m.effort[0]) <= u_max, m.effort
    rejected = collections.Counter(d.reason for d in h.deliveries if d.reason is not None)
    values = h.finish()
    assert int(values['rejected_inputs']) == sum(rejected.values()) == h.node.rejections.total
    for reason, c in rejected.items():
        keys = [k for k in values if k.startswith('rejected.')
                and k.rsplit('.', 1)[-1] == reason]
        assert sum(int(values[k]) for k in keys) == c, (reason, values)
    if h.has_clock():
        assert int(values['clock_resets']) == h.deliveries[-1].after['resets'] == sum(
            1 for d in h.deliveries if d.after['resets'] > d.before['resets'])
    return rejected


def stamp_of(topic, msg):
    stamp = msg.clock if topic == '/clock' else msg.header.stamp
    return stamp_ns(stamp.sec, stamp.nanosec)


def produced(h, d, topic):
    """Stamps of the messages on `topic` that the callback of delivery `d` published."""
    return [stamp_of(topic, m) for t, m in h.outputs[d.start:d.end] if t == topic]


def well_formed(h, d):
    """Return the delivered JointState (None if malformed or not well formed)."""
    msg = as_message(d.payload, JointState)
    if msg is None or structural_reason(msg, *INPUTS[h.kind][d.topic]) is not None:
        return None
    return msg


def check_plant(h):
    """Check the plant's commands: stamp gate, `future`, one step per answer.

    Commands: the stamp gate and 'future' predicted exactly (the current sample is the
    stamp of the last /clock the plant published); one step per command answering it.
    """
    gate = -1
    for d in h.deliveries:
        sample = [stamp_of(t, m) for t, m in h.outputs[:d.start] if t == '/clock'][-1]
        msg = well_formed(h, d)
        new_samples = produced(h, d, '/clock')
        if msg is None:
            assert not new_samples
            continue
        s = stamp_of(d.topic, msg)
        want = ('duplicate' if s == gate else 'stale' if s < gate
                else 'future' if s > sample else None)
        assert d.reason == want, (s, gate, sample, d.reason)
        if want is None:
            gate = s
        steps = [sample + PERIOD] if want is None and s == sample and not d.after[
            'finished'] else []
        assert new_samples == steps, (s, sample, new_samples)


class Clock_:
    """The /clock as a node follows it.

    The latest accepted stamp, its positive increments (the node's period is one of them),
    resets when it goes back; a tick far ahead refused (`future`) and held: the next tick past
    it confirms the jump (the increments start anew), one behind it drops it.
    """

    def __init__(self):
        self.latest = None
        self.increments = []
        self.held = None

    def tick(self, d):
        """Account /clock delivery `d`; True if it was a reset."""
        if d.reason is not None:
            assert d.after['resets'] == d.before['resets']
            if d.reason == 'future':
                s = stamp_of('/clock', as_message(d.payload, Clock))
                assert self.future(s), (s, self.latest, self.increments)
                assert self.held is None or s <= self.held, 'a tick past a held one is taken'
                self.held = s
            return False
        s = stamp_of('/clock', as_message(d.payload, Clock))
        assert s != self.latest, 'a repeated /clock must be refused as a duplicate'
        held, self.held = self.held, None
        if held is not None and s > held:        # the clock jumped: taken, period anew
            self.increments = [s - held]
            self.latest = s
            assert d.after['resets'] == d.before['resets']
            return False
        assert not self.future(s, strict=False), ('a far-ahead tick must be held', s,
                                                  self.latest, self.increments)
        back = self.latest is not None and s < self.latest
        if self.latest is not None and s > self.latest:
            self.increments.append(s - self.latest)
        self.latest = s
        assert d.after['resets'] == d.before['resets'] + back, (s, back)
        return back

    def future(self, s, strict=True):
        """Tell whether s is more than FUTURE_PERIODS periods after the latest tick.

        Whichever increment is the period (`strict`: even for the smallest, else: even for the
        largest).
        """
        if not self.increments:
            return False
        period = min(self.increments) if strict else max(self.increments)
        return s > self.latest + FUTURE_PERIODS * period


def check_gate(d, s, clk, behind, accepted_after):
    """Check that a stamp reason agrees with the history.

    A duplicate repeats a stamp the gate may hold (`behind`, with the initial −1), a stale one
    lies behind one of them, 'future' only past the latest /clock + 2 periods; an accepted
    stamp lies after `accepted_after`.
    """
    if d.reason == 'duplicate':
        assert s in behind, (s, sorted(behind))
    elif d.reason == 'stale':
        assert s < max(behind), (s, max(behind))
    elif d.reason == 'future':
        assert clk.future(s), (s, clk.latest, clk.increments)
    else:
        assert s > max(accepted_after) and not clk.future(s, strict=False), (
            s, max(accepted_after), clk.latest, clk.increments)


def check_estimator(h):
    """Check the estimator's measurements against the history.

    Stamps consistent with the history (the gate: the newest sample processed or pending, a
    measurement's or a /clock tick's); every accepted measurement is published once as an
    estimate with its stamp, or is counted as failed, or still pending, or was dropped by a
    /clock reset.
    """
    clk = Clock_()
    behind, published, accepted, kept = {-1}, {-1}, set(), None
    n_accepted = n_published = 0         # accepted measurements, estimates with their stamps
    unpublished = 0                      # accepted measurements pending when a reset came
    for d in h.deliveries:
        out = produced(h, d, '/state_estimate')
        if d.topic == '/clock':
            if clk.tick(d):              # a new epoch: stamps start again
                behind, published, accepted = {-1}, {-1}, set()
                unpublished += d.before['pending'] == 'meas'
                if kept is not None and kept == clk.latest:
                    accepted.add(kept)            # the restarted plant's first sample
                    n_accepted += 1
            if d.reason is None:
                behind.add(clk.latest)
                kept = None
        elif d.topic == '/measurement' and well_formed(h, d) is not None:
            s = stamp_of(d.topic, well_formed(h, d))
            check_gate(d, s, clk, behind, published)
            if d.reason is None:
                behind.add(s)
                accepted.add(s)
                n_accepted += 1
            elif d.reason == 'stale':
                kept = s
        for s in out:
            assert s not in published, f'estimate {s} published twice'
            n_published += s in accepted
        published |= set(out)
        behind |= set(out)
    failures = h.deliveries[-1].after['failures'] if h.deliveries else 0
    pending = int(h.node.pending is not None and h.node.pending[1] is not None)
    missing = n_accepted - n_published
    assert 0 <= missing <= failures + pending + unpublished, (
        missing, failures, pending, unpublished)


def check_controller(h):
    """Check the controller's estimates: stamp gate, one command per answer.

    Estimates: stamps consistent with the history (the gate: the last accepted estimate);
    each accepted one answered by one command and one setpoint with its stamp, unless a safe
    command has answered that sample already (counted as superseded); a rejected one by
    none; a /clock tick by at most one (safe) command, with its stamp.
    """
    clk = Clock_()
    estimates, kept = {-1}, None
    for d in h.deliveries:
        cmds, sps = produced(h, d, '/voltage_command'), produced(h, d, '/setpoint')
        if d.topic == '/clock':
            if clk.tick(d):
                estimates = {-1}
                if kept is not None and kept == clk.latest:
                    estimates.add(kept)
                    assert cmds == sps == [kept]     # the restarted plant's first sample
                    continue
            if d.reason is None:
                kept = None
            assert not sps and len(cmds) <= 1 and (not cmds or cmds == [clk.latest]), cmds
            continue
        msg = well_formed(h, d)
        if msg is not None:
            s = stamp_of(d.topic, msg)
            check_gate(d, s, clk, estimates, estimates)
            if d.reason == 'stale':
                kept = s
        if d.reason is None:
            estimates.add(s)
            superseded = d.after['superseded'] - d.before['superseded']
            want = [] if superseded else [s]
            assert cmds == want and sps == want, (s, cmds, sps, superseded)
        else:
            assert not cmds and not sps, d.reason


# --------------------------------------------------------------------------------------------
# strategies
# --------------------------------------------------------------------------------------------

MODERATE = st.floats(-2.0, 2.0, allow_nan=False)
SPECIAL = st.sampled_from([math.nan, -math.nan, math.inf, -math.inf, 1e300, -1e300,
                           sys.float_info.max, -sys.float_info.max, 5e-324, -5e-324,
                           sys.float_info.min, 0.0, -0.0])
VALUE = st.integers(0, 3).flatmap(lambda i: SPECIAL if i == 0 else MODERATE)
WRONG_NAME = st.text(alphabet='abvxyz0123_', min_size=0, max_size=6)
U32_FIELDS = [0xFFFFFFFF, 0x7FFFFFFF, 0x80000000, 0x10000, 1000, 3, 1, 0]
ENCAPSULATIONS = [b'\x00\x00\x00\x00', b'\x00\x01\x00\x01', b'\x00\x03\x00\x00',
                  b'\x00\x07\x00\x00', b'\x01\x00\x00\x00', b'\xff\xff\xff\xff']


@st.composite
def names_for(draw, names):
    names = list(names)
    kind = draw(st.integers(0, 9))
    if kind <= 3:
        return names
    if kind == 4:
        return draw(st.permutations(names))
    if kind == 5:
        return names[:-1]                                       # missing
    if kind == 6:
        return names + [draw(st.sampled_from(names))]           # duplicated
    if kind == 7:
        return names + [draw(WRONG_NAME)]                       # extra
    if kind == 8:
        i = draw(st.integers(0, len(names) - 1))
        return names[:i] + [draw(WRONG_NAME)] + names[i + 1:]   # wrong
    return draw(st.lists(WRONG_NAME, max_size=5))


@st.composite
def stamps(draw, base, answer=None):
    """Draw (sec, nanosec): mostly the next tick after `base` (or `answer`).

    `answer` is the stamp a node waits for; else a duplicate, an older one, zero, negative,
    far future, max int32, random.
    """
    kind = draw(st.integers(0, 11))
    if kind <= 4:
        return split_ns(answer if answer is not None else base + PERIOD)
    if kind == 5:
        return split_ns(base)
    if kind == 6:
        return split_ns(base - PERIOD * draw(st.integers(1, 5)))
    if kind == 7:
        return 0, 0
    if kind == 8:
        return draw(st.integers(-2 ** 31, -1)), draw(st.integers(0, NS - 1))
    if kind == 9:
        return split_ns(base + draw(st.sampled_from([3 * PERIOD, 10 ** 6 * NS, 10 ** 15])))
    if kind == 10:
        return INT32_MAX, draw(st.sampled_from([0, NS - 1]))
    return draw(st.integers(-2 ** 31, INT32_MAX)), draw(st.integers(0, 2 ** 32 - 1))


@st.composite
def mutated(draw, data):
    """Draw serialized bytes broken.

    Truncated, overwritten, a length field set huge, another encapsulation, trailing bytes, or
    plain random bytes.
    """
    kind = draw(st.integers(0, 6))
    if kind == 0:
        return data[:draw(st.integers(0, len(data) - 1))]
    if kind == 1:
        k = draw(st.integers(0, len(data) - 1))
        junk = draw(st.binary(min_size=1, max_size=8))
        return data[:k] + junk + data[k + len(junk):]
    if kind == 2:
        k = 4 + 4 * draw(st.integers(0, (len(data) - 8) // 4))
        return data[:k] + struct.pack('<I', draw(st.sampled_from(U32_FIELDS))) + data[k + 4:]
    if kind == 3:
        return draw(st.sampled_from(ENCAPSULATIONS)) + data[4:]
    if kind == 4:
        return data + draw(st.binary(min_size=1, max_size=16))
    if kind == 5:
        return b''
    return draw(st.binary(max_size=120))


@st.composite
def joint_state_input(draw, names, field, base, answer=None):
    """Draw a JointState for an input expecting `names` in `field`.

    As a message object, as its own serialized bytes, or as broken bytes; half of them clean
    (the expected names, moderate values, the next stamp), so that the node also does its
    work.
    """
    if draw(st.booleans()):
        values = draw(st.lists(MODERATE, min_size=len(names), max_size=len(names)))
        sec, nsec = split_ns(answer if answer is not None else base + PERIOD)
        msg = joint_state(names, field, values, sec, nsec)
        return msg if draw(st.booleans()) else serialize_message(msg)
    msg_names = draw(names_for(names))
    if draw(st.integers(0, 9)) == 0:
        size = draw(st.integers(0, 6))
    else:
        size = len(msg_names)
    values = draw(st.lists(VALUE, min_size=size, max_size=size))
    others = {}
    if draw(st.integers(0, 5)) == 0:     # values in the other fields are ignored
        other = draw(st.sampled_from([f for f in ('position', 'velocity', 'effort')
                                      if f != field]))
        others[other] = draw(st.lists(VALUE, max_size=4))
    frame_id = draw(st.sampled_from(['', '', 'base', 'x' * 40]))
    sec, nsec = draw(stamps(base, answer))
    msg = joint_state(msg_names, field, values, sec, min(nsec, 2 ** 32 - 1), others, frame_id)
    form = draw(st.integers(0, 5))
    if form <= 2:
        return msg
    data = serialize_message(msg)
    return data if form <= 4 else draw(mutated(data))


@st.composite
def clock_input(draw, base):
    """Draw a /clock message.

    The next tick mostly; same, backwards (a restarted plant), far future; sometimes broken
    bytes.
    """
    kind = draw(st.integers(0, 9))
    if kind <= 5:
        sec, nsec = split_ns(base + PERIOD)
    elif kind == 6:
        sec, nsec = split_ns(base)
    elif kind == 7:
        sec, nsec = split_ns(max(0, base - PERIOD * draw(st.integers(1, 500))))
    elif kind == 8:
        sec, nsec = split_ns(base + draw(st.sampled_from([2 * PERIOD, 50 * PERIOD, 10 ** 6 * NS])))
    else:      # a Clock is 12 bytes: Fast DDS cannot send a longer payload of this type
        return draw(mutated(serialize_message(clock(*split_ns(base + PERIOD)))))[:12]
    return clock(sec, nsec)


def payload_stamp(topic, payload, default):
    msg = as_message(payload, Clock if topic == '/clock' else JointState)
    return default if msg is None else stamp_of(topic, msg)


# --------------------------------------------------------------------------------------------
# the fuzz tests
# --------------------------------------------------------------------------------------------

def fuzz_sequence(h, data, n_max=30):
    """Draw and send up to `n_max` messages to the fresh node's inputs."""
    node = h.new_node()
    if h.kind == 'plant':
        node.start()
    topics = [t for t in INPUTS[h.kind] if t in h.subs]
    n = data.draw(st.integers(1, n_max))
    base = {t: 0 for t in topics}              # the timeline of each input
    for _ in range(n):
        topic = data.draw(st.sampled_from(topics))
        if topic == '/clock':
            payload = data.draw(clock_input(base['/clock']))
        else:
            answer = None
            if h.kind == 'plant':
                answer = node.sim.t_ns
            elif h.kind == 'estimator' and topic == '/voltage_command':
                answer = node.prev_ns if node.prev_ns is not None else 0
            payload = data.draw(joint_state_input(*INPUTS[h.kind][topic], base[topic], answer))
        h.send(topic, payload)
        s = payload_stamp(topic, payload, base[topic])
        if abs(s - base[topic]) <= 10 * PERIOD:     # follow the timeline, not the outliers
            base[topic] = max(0, s)
    return check_example(h)


@pytest.mark.parametrize('kind', ['plant', 'estimator', 'controller'])
def test_fuzzed_inputs_never_crash_and_are_all_accounted_for(harnesses, kind):
    h = harnesses(kind)
    seen = collections.Counter()

    @FUZZ
    @given(st.data())
    def run(data):
        seen.update(fuzz_sequence(h, data))
        seen['examples'] += 1
        seen['delivered'] += len(h.deliveries)
        seen['accepted'] += sum(1 for d in h.deliveries if d.reason is None)

    run()
    # the examples did exercise both sides: accepted messages and each content rejection
    assert seen['accepted'] >= 50, seen
    for reason in STRUCTURAL:
        assert seen[reason] >= 1, seen


# --------------------------------------------------------------------------------------------
# hand-written worst cases: exact counts by reason
# --------------------------------------------------------------------------------------------

def broken(msg):
    """Return serialized `msg` broken four ways (each 'malformed').

    Empty, cut short, its name count set to 2³²−1, an unknown encapsulation over garbage.
    """
    data = serialize_message(msg)
    return [b'', data[:len(data) // 2], data[:20] + struct.pack('<I', 0xFFFFFFFF) + data[24:],
            b'\xff\xff\xff\xff' + b'\xa5' * 40]


def worst_cases(names, field, t, older, future):
    """Return (payload, reason) pairs for an input expecting `names` in `field`.

    `t` is a stamp the node accepts, `older` one behind it, `future` one too far ahead (None:
    no such check).
    """
    n = len(names)
    js = joint_state
    good = [0.5] * n
    sec, nsec = split_ns(t)
    cases = [
        (js(names, field, good, sec, nsec), None),
        (js(names, field, good, sec, nsec), 'duplicate'),
        (js(names, field, good, *split_ns(older)), 'stale' if older >= 0 else 'malformed'),
        (js(names, field, good, -1, 999_999_999), 'malformed'),        # stamp −1 ns
        (js(names, field, good, -2 ** 31, 0), 'malformed'),
        (js(names, field, good, sec + 1, NS), 'malformed'),             # nanosec = 1e9
        (js(names, field, [math.nan] * n, *split_ns(t + PERIOD)), 'non_finite'),
        (js(names, field, [-math.inf] + good[1:], *split_ns(t + PERIOD)), 'non_finite'),
        (js(names, field, good + [1.0], *split_ns(t + PERIOD)), 'size'),
        (js(names, field, [], *split_ns(t + PERIOD)), 'size'),
        (js(list(names) + [names[0]], field, good + [0.5], *split_ns(t + PERIOD)), 'names'),
        (js(['nope'] + list(names[1:]), field, good, *split_ns(t + PERIOD)), 'names'),
        (js(list(names) + ['extra'], field, good + [0.5], *split_ns(t + PERIOD)), 'names'),
        (js([], field, [], *split_ns(t + PERIOD)), 'names'),
        *[(b, 'malformed') for b in broken(js(names, field, good, *split_ns(t + PERIOD)))],
        (js(names, field, [5e-324] * n, *split_ns(t + PERIOD),            # values elsewhere
            others={'velocity': [math.nan] * 7}, frame_id='x' * 40), None),
        (serialize_message(js(list(reversed(names)), field, [-0.0] * n,
                              *split_ns(t + 2 * PERIOD))), None),
    ]
    if future is not None:
        cases.append((js(names, field, good, *split_ns(future)), 'future'))
    return cases


def run_cases(h, topic, cases):
    for payload, _ in cases:
        h.send(topic, payload)
    got = [d.reason for d in h.deliveries if d.topic == topic]
    assert got == [r for _, r in cases], list(zip(got, [r for _, r in cases]))
    return check_example(h)


def test_worst_case_commands_to_the_plant(harnesses):
    """Count the plant's worst-case commands by reason.

    The plant waits at sample 0; 'future' is a command for a sample not yet published.
    The accepted commands step it: 0, 10 ms, 20 ms answered, three samples after start.
    """
    h = harnesses('plant')
    node = h.new_node()
    node.start()
    cases = worst_cases(('voltage',), 'effort', 0, -PERIOD, 5 * PERIOD)
    cases.insert(0, (joint_state(('voltage',), 'effort', [0.1], 0, PERIOD), 'future'))
    run_cases(h, '/voltage_command', cases)
    assert node.sim.t_ns == 3 * PERIOD and not node.finished
    # a huge finite command is taken: the simulated state overflows and the run ends
    h.send('/voltage_command', joint_state(('voltage',), 'effort', [sys.float_info.max], 0,
                                           3 * PERIOD))
    assert node.finished and node.finish_reason == 'non_finite'
    check_example(h)


def test_worst_case_estimates_to_the_controller(harnesses):
    h = harnesses('controller')
    h.new_node()
    run_cases(h, '/state_estimate', worst_cases(STATE_NAMES, 'position', 5 * PERIOD,
                                                4 * PERIOD, None))
    # huge finite estimates: the command stays finite and saturated at ±u_max
    for k, v in enumerate((1e300, -sys.float_info.max, 1e-310)):
        h.send('/state_estimate', joint_state(STATE_NAMES, 'position', [v] * 4, 1,
                                              k * PERIOD))
    check_example(h)
    assert all(d.reason is None for d in h.deliveries[-3:])


def test_worst_case_measurements_and_commands_to_the_estimator(harnesses):
    h = harnesses('estimator')
    h.new_node()
    run_cases(h, '/measurement', worst_cases(('x1', 'x3'), 'position', 0, -PERIOD, None))
    # commands carry no stamp gate: the same stamp twice is taken (the last one counts)
    cmd = worst_cases(('voltage',), 'effort', PERIOD, 0, None)
    cmd = [(p, None if r in STAMP_REASONS else r) for p, r in cmd]
    run_cases(h, '/voltage_command', cmd)


def test_far_ahead_clock_tick_is_held_until_the_next_tick(harnesses):
    """A far-ahead /clock tick is held until the next tick.

    A stray far-future /clock (one bad stamp) is refused as `future` and dropped when the
    next real tick comes behind it: no reset, the loop goes on. A real jump ahead is taken
    at the tick that follows it, with the period measured anew.
    """
    for kind, topic, names in (('estimator', '/measurement', ('x1', 'x3')),
                               ('controller', '/state_estimate', STATE_NAMES)):
        h = harnesses(kind)
        node = h.new_node()
        far = 10 ** 6 * NS
        jump = 2 * PERIOD + 100 * PERIOD
        ticks = [(0, None), (PERIOD, None), (2 * PERIOD, None), (far, 'future'),
                 (3 * PERIOD, None), (jump, 'future'), (jump + 2 * PERIOD, None),
                 (jump + 3 * PERIOD, None)]
        for stamp, _ in ticks:
            h.send('/clock', clock(*split_ns(stamp)))
        assert [d.reason for d in h.deliveries] == [r for _, r in ticks], kind
        assert node.clock_resets == 0 and node.clock_ns == jump + 3 * PERIOD
        assert node.period_ns == PERIOD              # min of 2·PERIOD (the jump's) and PERIOD
        h.send(topic, joint_state(names, 'position', [0.1] * len(names),
                                  *split_ns(jump + 4 * PERIOD)))
        assert h.deliveries[-1].reason is None        # the gate follows the jumped clock
        check_example(h)


def test_worst_case_clock_ticks(harnesses):
    """Worst-case /clock ticks to the estimator and the controller.

    Repeated → duplicate; negative second, nanosec ≥ 1e9 and broken bytes → malformed; going
    back → a reset (no rejection); a measurement/estimate more than FUTURE_PERIODS periods
    after the latest tick → future.
    """
    for kind, topic, names in (('estimator', '/measurement', ('x1', 'x3')),
                               ('controller', '/state_estimate', STATE_NAMES)):
        h = harnesses(kind)
        node = h.new_node()
        ticks = [(clock(0, 0), None), (clock(0, 0), 'duplicate'), (clock(0, PERIOD), None),
                 (clock(-1, 0), 'malformed'), (clock(0, NS), 'malformed'),
                 (clock(0, 2 ** 32 - 1), 'malformed'),
                 (serialize_message(clock(0, 2 * PERIOD))[:8], 'malformed'), (b'', 'malformed'),
                 (b'\xff' * 12, 'malformed'), (clock(0, 3 * PERIOD), None)]
        for payload, _ in ticks:
            h.send('/clock', payload)
        assert [d.reason for d in h.deliveries] == [r for _, r in ticks], (
            kind, [d.reason for d in h.deliveries])
        n = len(h.deliveries)
        for stamp, reason in (((3 + FUTURE_PERIODS) * PERIOD + 1, 'future'),
                              ((3 + FUTURE_PERIODS) * PERIOD, None)):
            h.send(topic, joint_state(names, 'position', [0.1] * len(names), 0, stamp))
            assert h.deliveries[-1].reason == reason, (stamp, h.deliveries[-1].reason)
        h.send('/clock', clock(0, PERIOD))               # back: a restarted plant
        assert h.deliveries[-1].reason is None and node.clock_resets == 1
        h.send(topic, joint_state(names, 'position', [0.1] * len(names), 0, 2 * PERIOD))
        assert h.deliveries[-1].reason is None, 'the gate was reset with the clock'
        assert len(h.deliveries) == n + 4
        check_example(h)


def test_run_collector_ignores_bad_messages():
    """`mems run`'s collector skips (and counts) what it cannot read.

    Instead of raising out of its callback: broken bytes and a stamp with nanosec = 1e9; a
    good row is kept.
    """
    from mems_control.ros.collector import RunCollector
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx)
    try:
        ex = EventsExecutor(context=ctx)
        col = RunCollector(STATE_NAMES, context=ctx)
        tester = Node('collector_tester', context=ctx)
        pub = tester.create_publisher(JointState, 'true_state', QOS)
        for nd in (col, tester):
            ex.add_node(nd)
        deadline = time.monotonic() + 10.0
        while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.01)
        good = joint_state(STATE_NAMES, 'position', [0.1, 0.2, 0.3, 0.4], 0, PERIOD)
        for payload in (*broken(good), joint_state(STATE_NAMES, 'position', [0.0] * 4, 1, NS),
                        good):
            pub.publish(payload)
        while (col.rejected['true_state'] < 5 or not col.data['true_state']) and (
                time.monotonic() < deadline):
            ex.spin_once(timeout_sec=0.01)
        assert col.rejected['true_state'] == 5
        assert list(col.data['true_state']) == [PERIOD]
        assert col.data['true_state'][PERIOD].tolist() == [0.1, 0.2, 0.3, 0.4]
        col.destroy_node()
        tester.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)
