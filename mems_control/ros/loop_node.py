"""What every node of the loop shares: the lifecycle, the stamp gate, /diagnostics, the clock.

Each loop node is a managed (lifecycle) node: `ros.managed_node.ManagedNode`.

The loop's time base is the plant's relative `clock` topic (`/dev1/clock` under
`-r __ns:=/dev1`), followed by a `ClockFollower`: each device in its own namespace has its own
clock. A `use_sim_time` consumer of a single device remaps it to `/clock` (`-r clock:=/clock`
on the plant, or on the consumer `-r /clock:=/dev1/clock`). For each accepted stamp the hooks
are called: `on_clock_reset` when it went back (a restarted plant), then `on_restart_sample`
with the kept stale sample stamped there, if any, then `on_clock` (`on_clock_inactive` while
inactive).
"""
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.duration import Duration
from rclpy.parameter import Parameter
from rclpy.qos import LivelinessPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message
from rosgraph_msgs.msg import Clock

from mems_control.config.schema import ConfigError
from mems_control.loop.clock_follower import ClockFollower, ClockOutcome
from mems_control.loop.rejection import InputRejected, check_newer
from mems_control.loop.sim_period import SimPeriod
from mems_control.ros import fast_io
from mems_control.ros.managed_node import ManagedNode
from mems_control.ros.parameters import ParameterSet
from mems_control.ros.ros_io import RejectionLog, diagnostic_status, loop_qos, ns_to_stamp
from mems_sim.models import MODELS

OK, WARN, ERROR = DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR
CLOCK_TOPIC = 'clock'
ALIVE_TOPIC = 'estimator_alive'   # the estimator's liveliness: a writer that never writes
LIVELINESS_LEASE_S = 0.006        # the reader's lease: kill -9 seen within ~6 ms


def liveliness_qos(offered=False):
    """Return the QoS of `ALIVE_TOPIC`: automatic liveliness, lease `LIVELINESS_LEASE_S`.

    The middleware's own threads assert it, whatever the node's Python thread is doing: it
    lapses when the process dies or is starved of CPU. The writer (`offered`) offers half the
    reader's lease, so it asserts every third of it (rmw: every 2/3 of its own lease): a lapse
    then takes three missed assertions (on a busy 2-core machine about 3× fewer lapses).
    """
    lease = LIVELINESS_LEASE_S / 2 if offered else LIVELINESS_LEASE_S
    return QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                      liveliness=LivelinessPolicy.AUTOMATIC,
                      liveliness_lease_duration=Duration(nanoseconds=int(lease * 1e9)))


class LoopNode(ManagedNode):
    """Base of the plant, estimator and controller nodes.

    Built with `automatically_declare_parameters_from_overrides`: the parameter file's
    names are declared at once, so that `override` reads them and `ParameterSet` refuses
    unknown ones. A subclass sets up its attributes, then calls `finish_init`; it builds
    its objects and topics in `configure_node` and drops its objects in `release_objects`.
    """

    component = 'node'

    def __init__(self, node_name, default_model='vdp_duffing', **kwargs):
        super().__init__(node_name, automatically_declare_parameters_from_overrides=True,
                         **kwargs)
        model_name = self.override('model', default_model)
        if model_name not in MODELS:
            raise ConfigError(f'unknown model {model_name!r}: expected one of {sorted(MODELS)}')
        self.model_name = model_name
        self.rejections = RejectionLog(self.get_logger())
        self.log_throttled = self.rejections.log     # one throttle per node (ThrottledLog)
        self.pub_diag = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.last_stamp_ns = -1
        self.params = None
        self.clock_follower = None      # a ClockFollower once the node follows the clock
        self._apply_fn = None
        self._diagnostics_due = False   # a periodic /diagnostics waits for the next gap
        self._diag_period = None        # SimPeriod: periodic /diagnostics in simulated time
        self._ticking = False           # a tick was answered since the last period

    def finish_init(self):
        """Configure (ConfigError if refused), then activate if `autostart`."""
        self.bring_up(self.override('autostart', True))

    def released(self):
        """Forget the clock, the diagnostics schedule and the last stamp."""
        self.clock_follower = self._diag_period = None
        self.last_stamp_ns = -1

    # -- parameters -------------------------------------------------------------------------
    def announce_ready(self, detail):
        """Log the node's configured line.

        It also pays two first-use costs before the loop runs rather than inside a tick:
        rclpy's first log call (~60 ms with numba loaded: inspect's module cache) and the
        first DiagnosticArray conversion (~35 ms).
        """
        serialize_message(DiagnosticArray(status=[diagnostic_status(
            'warm-up', self.model_name, {'x': 0.0})]))
        self.get_logger().info(f'{self.component} ready: {detail}')

    def override(self, name, default):
        """Return the parameter file's value of `name` (before ParameterSet declares it)."""
        return self.get_parameter_or(name, Parameter(name, value=default)).value

    def declare_params(self, specs, apply):
        """Declare `specs` once (the first configure), else build again from their values.

        `apply(values)` builds the objects (a ValueError refuses); while unconfigured a
        change is not applied (there is nothing to apply it to).
        """
        self._apply_fn = apply
        if self.params is None:
            self.params = ParameterSet(self, specs, self._apply_values)
        else:
            try:
                apply(dict(self.params.values))
            except ValueError as exc:
                raise ConfigError(f'invalid parameter for node {self.get_name()!r}: '
                                  f'{exc}') from None
        v = self.params.values
        self.qos = loop_qos(v.get('reliable', True), v.get('qos_depth', 10))
        return v

    def _apply_values(self, values):
        if self._owned is not None or self.lifecycle_state in ('inactive', 'active'):
            self._apply_fn(values)

    def bind_publish(self, attr, pub):
        """`self.<attr>(data)` publishes on `pub` the fast way (`fast_io.publish_function`)."""
        setattr(self, attr, fast_io.publish_function(pub))

    def check_stamp(self, stamp_ns, newest_ns=None):
        """Refuse a stamp not newer than the last accepted one (stale, duplicate, reordered)."""
        check_newer(stamp_ns, self.last_stamp_ns if newest_ns is None else newest_ns)

    def gated_sample(self, topic, read, msg, newest_ns):
        """Return (stamp_ns, values) of a loop sample (`read(msg)`), or None.

        None if the sample is not newer than `newest_ns` or is `future`, the refusal counted
        under `topic` (a stale one kept: a restarted plant's first sample).
        """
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
            if exc.reason == 'stale' and self.clock_follower is not None:
                self.clock_follower.keep_stale(t_ns, values)
            return None
        return t_ns, values

    # -- the clock --------------------------------------------------------------------------
    def follow_clock(self):
        """Subscribe the plant's `clock` with the loop QoS.

        Reliable by default, since a lost tick would cost the estimator's prediction of a
        dropped sample (lockstep waits for it) and the watchdog a tick; best effort when the
        loop is.
        """
        self.clock_follower = ClockFollower()
        self.create_subscription(Clock, CLOCK_TOPIC, self._on_clock, self.qos,
                                 raw=fast_io.raw())

    @property
    def clock_ns(self):
        """The latest clock stamp (None: none yet, or not following it)."""
        return None if self.clock_follower is None else self.clock_follower.clock_ns

    @property
    def period_ns(self):
        """The sample period seen on the clock (None: not known yet)."""
        return None if self.clock_follower is None else self.clock_follower.period_ns

    @property
    def clock_resets(self):
        """How often the clock went back (a restarted plant)."""
        return 0 if self.clock_follower is None else self.clock_follower.resets

    def _on_clock(self, msg):
        try:
            t_ns = fast_io.read_clock(msg)
            tick = self.clock_follower.tick(t_ns)
        except InputRejected as exc:
            self.rejections.reject('/clock', exc)
            return
        if tick.outcome is ClockOutcome.RESET:
            self.get_logger().info(f'clock went back from {tick.previous_ns * 1e-9:.6f} to '
                                   f'{t_ns * 1e-9:.6f}: plant restarted, {self.component} '
                                   f'reset ({self.clock_resets} resets)')
            self.on_clock_reset(t_ns)
            if tick.restart_sample is not None and self.active:
                self.on_restart_sample(*tick.restart_sample)
        if self.active:
            self.on_clock(t_ns)
        else:
            self.on_clock_inactive(t_ns)

    def on_clock(self, t_ns):
        """Take a new clock stamp (after a reset, if it was one)."""

    def on_clock_inactive(self, t_ns):
        """Take a clock stamp while configured but inactive (override)."""

    def on_clock_reset(self, t_ns):
        """Forget stamps and state: the clock went back to t_ns (override)."""
        self.last_stamp_ns = -1

    def on_restart_sample(self, t_ns, sample):
        """Take the kept stale sample stamped t_ns, after the reset at t_ns (override)."""

    def check_future(self, stamp_ns):
        """Refuse a stamp more than FUTURE_PERIODS periods after the latest clock."""
        if self.clock_follower is not None:
            self.clock_follower.check_future(stamp_ns)

    def clock_age_periods(self, stamp_ns):
        """(latest clock − stamp) in periods; NaN without a clock period or a stamp."""
        if self.clock_follower is None:
            return float('nan')
        return self.clock_follower.age_periods(stamp_ns)

    # -- /diagnostics -----------------------------------------------------------------------
    def diagnostic_values(self):
        """(level, message, values) of this node's /diagnostics status."""
        raise NotImplementedError

    def diagnostics_stamp_ns(self):
        """Return the stamp of the node's /diagnostics: its last sample's."""
        return max(self.last_stamp_ns, 0)

    def sim_time_periods(self, v, lockstep=True):
        """Return True if periodic work follows simulated time (`diagnostics_clock`)."""
        choice = v.get('diagnostics_clock', 'auto')
        return choice == 'sim' or (choice == 'auto' and lockstep)

    def start_diagnostics(self, period, sim_time=False):
        """Publish /diagnostics every `period` s, of simulated time if `sim_time`.

        Simulated time: at the first answered tick (`tick_done`) of each period of the
        samples' stamps (`loop.sim_period`), so a lockstep run has the same points on any
        machine. Wall time: each is sent in the gap after the node's next answered tick, not
        whenever the timer fires: building and sending one takes ~0.1–0.2 ms, enough to make
        a 1 kHz tick late if it falls between a measurement and its command. Either way, a
        node idle for a whole wall period (no tick: before the start, after the end, a
        stalled loop) sends one at once, stamped with its last sample.
        """
        self._diag_period = SimPeriod(period) if sim_time else None
        self.create_timer(period, self._on_diagnostics_timer)

    def _on_diagnostics_timer(self):
        if self._ticking:
            self._ticking = False
            self._diagnostics_due = self._diag_period is None
        else:
            self.publish_diagnostics()

    def tick_done(self):
        """Mark a tick answered (the gap before the next one begins)."""
        self._ticking = True
        if self._diag_period is not None:
            if self._diag_period.due(self.diagnostics_stamp_ns()):
                self.publish_diagnostics()
        elif self._diagnostics_due:
            self.publish_diagnostics()

    def publish_diagnostics(self):
        """Publish the node's /diagnostics status now."""
        self._diagnostics_due = False
        if self.lifecycle_state not in ('inactive', 'active'):
            return
        level, message, values = self.diagnostic_values()
        values = dict(values)
        values['rejected_inputs'] = self.rejections.total
        values.update({f'rejected.{k}': c for k, c in self.rejections.counts.items()})
        values['parameter_refusals'] = self.params.refused
        values['lifecycle_state'] = self.lifecycle_state
        if self.clock_follower is not None:
            values['clock_resets'] = self.clock_resets
        arr = DiagnosticArray()
        arr.header.stamp = ns_to_stamp(self.diagnostics_stamp_ns())
        arr.status = [diagnostic_status(f'{self.get_fully_qualified_name()}: {self.component}',
                                        self.model_name, values, level, message)]
        self.pub_diag.publish(arr)
