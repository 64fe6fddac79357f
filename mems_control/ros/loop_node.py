"""What every node of the loop shares: model parameters, stamp gate, rejections, diagnostics,
and (estimator, controller) the plant's /clock.

/clock is the time base of the loop: the plant publishes it once per sample, after the
measurement. A node that follows it (`follow_clock`) keeps `clock_ns` and `period_ns` (the
smallest of the last PERIOD_WINDOW positive increments between consecutive stamps: the last
one, unless /clock messages were lost), refuses samples stamped more than
`FUTURE_PERIODS` periods after it (`check_future`, reason `future`) and treats a clock that
goes back as a restarted plant: `on_clock_reset` (stamp gate and state back to the start,
counted as `clock_resets`). A /clock itself more than FUTURE_PERIODS periods ahead is held and
refused (`future`) until the next tick shows whether the clock jumped (the tick follows it:
taken, the period measured anew) or it was a stray stamp (the tick is behind it: dropped; a
stray far-future tick adopted at once made the next real tick look like a restart). A restarted plant's first measurement reaches a node before the
/clock that reveals the restart, so it is rejected as stale; one such sample is kept
(`keep_stale`) and taken as the first sample after the reset if the clock jumps back to its
stamp (`on_restart_sample`).
"""
import collections

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.node import Node
from rclpy.serialization import serialize_message
from rosgraph_msgs.msg import Clock

from mems_control.config.schema import ConfigError
from mems_control.ros import fast_io
from mems_control.ros.parameters import ParameterSet
from mems_control.ros.ros_io import (InputRejected, RejectionLog, diagnostic_status, loop_qos,
                                     ns_to_stamp)
from mems_sim.models import MODELS


class LoopNode(Node):
    """Base of the plant, estimator and controller nodes."""

    component = 'node'

    def __init__(self, node_name, default_model='vdp_duffing', **kwargs):
        super().__init__(node_name, **kwargs)
        model_name = self.override('model', default_model)
        if model_name not in MODELS:
            raise ConfigError(f'unknown model {model_name!r}: expected one of {sorted(MODELS)}')
        self.model_name = model_name
        self.rejections = RejectionLog(self.get_logger())
        self.log_throttled = self.rejections.log     # one throttle per node (ThrottledLog)
        self.pub_diag = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.last_stamp_ns = -1
        self.finished = False
        self.clock_ns = None          # latest /clock stamp (follow_clock)
        self.period_ns = None         # sample period seen on /clock
        self.clock_resets = 0
        self._increments = collections.deque(maxlen=PERIOD_WINDOW)
        self._follows_clock = False
        self._kept_stale = None       # (stamp_ns, sample) of the last stale sample
        self._clock_jump = None       # a far-ahead /clock stamp, held until the next tick
        self._fast_publishers = {}    # attribute -> publisher (bind_publish)
        self._diagnostics_due = False  # a periodic /diagnostics waits for the next gap
        self._ticking = False         # a tick was answered since the last period

    def announce_ready(self, detail):
        """The node's start-up line, once it is built; it also pays two first-use costs before
        the loop runs rather than inside a tick: rclpy's first log call (~60 ms with numba
        loaded: inspect's module cache) and the first DiagnosticArray conversion (~35 ms)."""
        serialize_message(DiagnosticArray(status=[diagnostic_status(
            'warm-up', self.model_name, {'x': 0.0})]))
        self.get_logger().info(f'{self.component} ready: {detail}')

    def override(self, name, default):
        """A value given in the parameter file (before it is declared)."""
        prm = (getattr(self, '_parameter_overrides', {}) or {}).get(name)
        return default if prm is None else prm.value

    def declare_params(self, specs, apply):
        self.params = ParameterSet(self, specs, apply)
        v = self.params.values
        self.qos = loop_qos(v.get('reliable', True), v.get('qos_depth', 10))
        return v

    def bind_publish(self, attr, pub):
        """`self.<attr>(data)` publishes on `pub` the fast way (`fast_io.publish_function`)."""
        self._fast_publishers[attr] = pub
        setattr(self, attr, fast_io.publish_function(pub))

    def rebind_publishers(self):
        """Bind again, after a publisher's `publish` was replaced (tests)."""
        for attr, pub in self._fast_publishers.items():
            setattr(self, attr, fast_io.publish_function(pub))

    def check_stamp(self, stamp_ns, newest_ns=None):
        """Refuse a stamp not newer than the last accepted one (stale, duplicate, reordered)."""
        last = self.last_stamp_ns if newest_ns is None else newest_ns
        if stamp_ns == last:
            raise InputRejected('duplicate', f'stamp {stamp_ns} already processed')
        if stamp_ns < last:
            raise InputRejected('stale', f'stamp {stamp_ns} older than {last}')

    def gated_sample(self, topic, read, msg, newest_ns):
        """(stamp_ns, values) of a loop sample (`read(msg)`) newer than `newest_ns` and not
        `future`; else None, the refusal counted under `topic` (a stale one kept: a
        restarted plant's first sample, `keep_stale`)."""
        try:
            t_ns, values = read(msg)
        except InputRejected as exc:
            self.rejections.reject(topic, exc)
            return None
        try:
            self.check_stamp(t_ns, newest_ns)
            self.check_future(t_ns)
        except InputRejected as exc:
            self.rejections.reject(topic, exc)
            if exc.reason == 'stale':
                self.keep_stale(t_ns, values)
            return None
        return t_ns, values

    # -- /clock -----------------------------------------------------------------------------
    def follow_clock(self):
        """Subscribe the plant's /clock with the loop QoS: reliable by default, since a lost
        tick would cost the estimator's prediction of a dropped sample (lockstep waits for
        it) and the watchdog a tick; best effort when the loop is."""
        self._follows_clock = True
        self.create_subscription(Clock, '/clock', self._on_clock, self.qos, raw=fast_io.raw())

    def _on_clock(self, msg):
        try:
            t_ns = fast_io.read_clock(msg)
            if t_ns == self.clock_ns:
                raise InputRejected('duplicate', f'clock stamp {t_ns} again')
            jump, self._clock_jump = self._clock_jump, None
            confirmed = jump is not None and t_ns > jump
            if (not confirmed and self.period_ns and self.clock_ns is not None
                    and t_ns > self.clock_ns + FUTURE_PERIODS * self.period_ns):
                self._clock_jump = t_ns
                raise InputRejected('future', f'clock stamp {t_ns} more than {FUTURE_PERIODS} '
                                    f'periods after {self.clock_ns}: taken once the next '
                                    'tick follows it')
        except InputRejected as exc:
            self.rejections.reject('/clock', exc)
            return
        last, kept = self.clock_ns, self._kept_stale
        self.clock_ns, self._kept_stale = t_ns, None
        if confirmed:                    # the clock did jump ahead: its period starts anew
            self._increments.clear()
            self._increments.append(t_ns - jump)
            self.period_ns = t_ns - jump
        elif last is not None and t_ns < last:
            self.clock_resets += 1
            self.get_logger().info(f'/clock went back from {last * 1e-9:.6f} to '
                                   f'{t_ns * 1e-9:.6f}: plant restarted, {self.component} '
                                   f'reset ({self.clock_resets} resets)')
            self.on_clock_reset(t_ns)
            if kept is not None and kept[0] == t_ns:
                self.on_restart_sample(*kept)
        elif last is not None:
            self._increments.append(t_ns - last)
            self.period_ns = min(self._increments)
        self.on_clock(t_ns)

    def on_clock(self, t_ns):
        """A new /clock stamp (after a reset, if it was one)."""

    def on_clock_reset(self, t_ns):
        """The clock went back to t_ns: forget stamps and state (override)."""
        self.last_stamp_ns = -1

    def on_restart_sample(self, t_ns, sample):
        """The kept stale sample stamped t_ns, after the reset at t_ns (override)."""

    def keep_stale(self, t_ns, sample):
        """Keep one sample rejected as stale, in case it is a restarted plant's first."""
        if self._follows_clock:
            self._kept_stale = (t_ns, sample)

    def check_future(self, stamp_ns):
        """Refuse a stamp more than FUTURE_PERIODS periods after the latest /clock."""
        if self.period_ns and stamp_ns > self.clock_ns + FUTURE_PERIODS * self.period_ns:
            raise InputRejected('future', f'stamp {stamp_ns} more than {FUTURE_PERIODS} '
                                f'periods after /clock {self.clock_ns}')

    def clock_age_periods(self, stamp_ns):
        """(latest /clock − stamp) in periods; NaN without a clock period or a stamp."""
        if stamp_ns is None or not self.period_ns:
            return float('nan')
        return (self.clock_ns - stamp_ns) / self.period_ns

    def diagnostic_values(self):
        """(level, message, values) of this node's /diagnostics status."""
        raise NotImplementedError

    def start_diagnostics(self, period):
        """Periodic /diagnostics every `period` s. While the loop runs, each is sent in the
        gap after the node's next answered tick (`tick_done`), not whenever the timer fires:
        building and sending one takes ~0.1–0.2 ms, enough to make a 1 kHz tick late if it
        falls between a measurement and its command. Idle (no tick for a period): at once."""
        self.create_timer(period, self._on_diagnostics_timer)

    def _on_diagnostics_timer(self):
        if self._ticking:
            self._ticking = False
            self._diagnostics_due = True
        else:
            self.publish_diagnostics()

    def tick_done(self):
        """The node has answered a tick (the gap before the next one begins)."""
        self._ticking = True
        if self._diagnostics_due:
            self.publish_diagnostics()

    def publish_diagnostics(self):
        self._diagnostics_due = False
        level, message, values = self.diagnostic_values()
        values = dict(values)
        values['rejected_inputs'] = self.rejections.total
        values.update({f'rejected.{k}': c for k, c in self.rejections.counts.items()})
        values['parameter_refusals'] = self.params.refused
        if self._follows_clock:
            values['clock_resets'] = self.clock_resets
        arr = DiagnosticArray()
        arr.header.stamp = ns_to_stamp(max(self.last_stamp_ns, 0))
        arr.status = [diagnostic_status(f'{self.get_fully_qualified_name()}: {self.component}',
                                        self.model_name, values, level, message)]
        self.pub_diag.publish(arr)


OK, WARN, ERROR = DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR
# A sample may legitimately lead the latest /clock that reached a node: with best-effort
# depth-1 QoS a late event takes the newest sample, with its /clock ticks still queued
# (seen as false rejections at 250 Hz under load with 2 periods). A bogus stamp up to this
# far ahead costs at most this many samples rejected as stale afterwards.
FUTURE_PERIODS = 10
PERIOD_WINDOW = 8
