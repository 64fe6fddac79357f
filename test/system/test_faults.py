"""Fault injection: a loop node killed with SIGKILL and restarted, the others recover.

Plant, estimator and controller of vdp_duffing.yaml as three processes, the plant in
realtime at 100 Hz, on the test's private ROS domain. One node is killed with SIGKILL once
tracking has converged, then restarted:

* estimator: the controller's watchdog publishes the safe command (0 V) at most 5 periods
  after the last estimate it received, /diagnostics says `safe_state`; after the restart the
  safe state ends and tracking returns below the bound;
* plant: the new plant starts again from t = 0; estimator and controller reset
  (`clock_resets`) and follow the new clock sample by sample, tracking recovers;
* controller: the plant holds the last command (`holding`), the estimator keeps estimating;
  after the restart tracking recovers.

Everything asserted is judged on the message stamps (simulated time), which do not depend on
the machine's speed; wall-clock figures (detection and recovery) are printed (`pytest -s`),
never asserted. Every wait has a generous wall bound. Deselect with `-m "not faults"`.

Recovery bound: a full window of WINDOW simulated units whose RMS of x1 − x1_d is below the
acceptance bound 0.02 (test_hinf_loop), ending at most RECOVERY units after the loop closed
again (the first command from an estimate of the restarted estimator; the first command the
plant accepts from the restarted controller; for the plant, the new t = 0). RECOVERY = 25:
a fresh start of the ROS-free loop has its first window below the bound at 10.5 units (the
joint estimation of the default learns the five parameters again from their nominal values,
as a restarted estimator does); 25 leaves more than twice that for the realtime loop's late
commands on a loaded machine (with 15, a plant restart at load 13 was still at 0.21).
"""
import collections
import json
import math
import time

import pytest

import rclpy
import rclpy.context
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from mems_control.config.files import load_scenario, resolve_scenario
from mems_control.ros.runtime import close_ros
from mems_control.numerics.setpoints import Reference

pytestmark = pytest.mark.faults

SCENARIO = 'vdp_duffing'
DT_NS = 10_000_000            # sampling period of vdp_duffing.yaml (0.01)
RATE = 100.0                  # realtime plant: one simulated unit per wall second
WATCHDOG = 4                  # controller watchdog_periods (the default)
DETECT_PERIODS = 5            # the safe command within 5 control periods (required)
BOUND = 0.02                  # acceptance bound of x1 (test_hinf_loop.TRACKING_BOUND)
WINDOW = 1.0                  # simulated units of the tracking RMS
RECOVERY = 25.0               # simulated units (module docstring)
OUTAGE = 2.0                  # wall seconds a killed node stays dead
# the controller stays dead longer: after its SIGKILL Fast DDS can hold the estimator's writer
# on the dead reader's shared-memory port (its health check, 1 s by default, longer on a
# loaded machine: seen as 0.84 s without estimates from 1 s after the kill); the estimates
# are judged in the last second of the outage
CONTROLLER_OUTAGE = 3.0
STARTUP_WALL = 90.0           # wall bound on start-up and discovery (a loaded 2-core machine)
RUN_WALL = 90.0               # wall bound on a convergence or a recovery
NODES = ('controller', 'estimator', 'plant')
NODE_PARAMS = {
    'plant': {'mode': 'realtime', 'rate': RATE, 'duration': 0.0, 'start_delay': 1.0,
              'diagnostics_period': 0.2},
    'estimator': {'diagnostics_period': 0.2},
    'controller': {'diagnostics_period': 0.2, 'watchdog_periods': WATCHDOG,
                   'safe_mode': 'zero'},
}

Sample = collections.namedtuple('Sample', 'wall t_ns value')
Diag = collections.namedtuple('Diag', 'wall stamp_ns component level message values')


def stamp_ns(stamp):
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def flag(diag, key):
    return diag.values.get(key, '').lower() == 'true'


class Tracking:
    """Trailing RMS of x1 − x1_d over WINDOW simulated units, fed with true_state.

    A clock jump back (a restarted plant) empties the window.
    """

    def __init__(self, reference):
        self.reference = reference
        self.window = collections.deque()
        self.sum = 0.0
        self.last_ns = None
        self.rms = math.nan
        self.since_ns = None       # a recovery counts for windows starting at or after this
        self.recovered = None      # (stamp ns, wall) at the end of the first such window
        self.added_since_arm = 0

    def add(self, wall, t_ns, x1):
        if self.last_ns is not None and t_ns <= self.last_ns:
            self.window.clear()
            self.sum = 0.0
        self.last_ns = t_ns
        self.added_since_arm += 1
        e2 = (x1 - self.reference.derivatives(t_ns * 1e-9)[0]) ** 2
        self.window.append((t_ns, e2))
        self.sum += e2
        while self.window[0][0] <= t_ns - WINDOW * 1e9:
            self.sum -= self.window.popleft()[1]
        full = len(self.window) >= 0.9 * WINDOW * 1e9 / DT_NS
        self.rms = math.sqrt(max(self.sum, 0.0) / len(self.window)) if full else math.nan
        if (self.since_ns is not None and self.recovered is None and full
                and self.window[0][0] >= self.since_ns and self.rms < BOUND):
            self.recovered = (t_ns, wall)

    def arm(self, since_ns):
        self.since_ns, self.recovered, self.added_since_arm = since_ns, None, 0


class Listener:
    """The loop's topics seen from the test process, arrivals stamped with time.monotonic()."""

    TOPICS = ('voltage_command', 'state_estimate', 'true_state', '/clock', '/diagnostics')

    def __init__(self):
        ref = load_scenario(SCENARIO)['controller']['ros__parameters']['reference']
        self.tracking = Tracking(Reference.from_dict(ref))
        self.commands, self.estimates, self.clock, self.diagnostics = [], [], [], []
        self.ctx = rclpy.context.Context()
        rclpy.init(context=self.ctx)
        self.node = Node('fault_listener', context=self.ctx)
        qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        now = time.monotonic
        sub = self.node.create_subscription
        sub(JointState, 'voltage_command', lambda m: self.commands.append(
            Sample(now(), stamp_ns(m.header.stamp), m.effort[0])), qos)
        sub(JointState, 'state_estimate', lambda m: self.estimates.append(
            Sample(now(), stamp_ns(m.header.stamp), m.position[0])), qos)
        sub(JointState, 'true_state', lambda m: self.tracking.add(
            now(), stamp_ns(m.header.stamp), m.position[0]), qos)
        sub(Clock, '/clock', lambda m: self.clock.append(
            Sample(now(), stamp_ns(m.clock), None)), qos)
        sub(DiagnosticArray, '/diagnostics', self._on_diagnostics, qos)
        self.executor = EventsExecutor(context=self.ctx)
        self.executor.add_node(self.node)

    def _on_diagnostics(self, msg):
        wall, t_ns = time.monotonic(), stamp_ns(msg.header.stamp)
        for s in msg.status:
            self.diagnostics.append(Diag(wall, t_ns, s.name.rpartition(': ')[2], s.level,
                                         s.message, {kv.key: kv.value for kv in s.values}))

    def connected(self):
        return all(self.node.count_publishers(t) >= 1 for t in self.TOPICS)

    def diags(self, component, since_wall=-math.inf):
        return [d for d in self.diagnostics if d.component == component and d.wall >= since_wall]

    def close(self):
        close_ros(self.executor, [self.node], self.ctx)


class FaultLoop:
    """The three node processes and the listener; `expected` are those that must be running."""

    def __init__(self, procs, ros_args, listener, tmp_path):
        self.procs, self.ros_args, self.lis, self.tmp = procs, ros_args, listener, tmp_path
        self.expected = set()
        self.starts = collections.Counter()
        self.figures = {}

    def start(self, name):
        self.starts[name] += 1
        params = dict(NODE_PARAMS[name])
        if name == 'plant':
            params['stats_file'] = str(self.tmp / f'plant_stats_{self.starts[name]}.json')
        self.procs.start(name, *self.ros_args(resolve_scenario(SCENARIO), params))
        self.expected.add(name)
        return time.monotonic()

    def kill(self, name):
        """Kill -9 the node; returns the wall time of the kill."""
        self.expected.discard(name)
        wall = time.monotonic()
        self.procs[name].kill()
        return wall

    def spin_until(self, cond, wall, what):
        deadline = time.monotonic() + wall
        while not cond():
            for name in self.expected:
                assert self.procs[name].running, f'{name} died\n{self.procs[name].describe()}'
            assert time.monotonic() < deadline, (f'no {what} within {wall} s wall\n'
                                                 f'{self.procs.describe()}')
            self.lis.executor.spin_once(timeout_sec=0.02)

    def spin_for(self, seconds):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.lis.executor.spin_once(timeout_sec=0.02)

    def start_and_converge(self):
        """All three nodes; wait until tracking is within the bound."""
        for name in NODES:
            self.start(name)
        self.spin_until(self.lis.connected, STARTUP_WALL, 'discovery of the loop topics')
        tr = self.lis.tracking
        self.spin_until(lambda: tr.rms < BOUND, STARTUP_WALL + RUN_WALL,
                        f'tracking RMS below {BOUND} after the start')
        self.figures['converged_at'] = tr.last_ns * 1e-9

    def await_recovery(self, since_ns):
        """Arm the tracking at `since_ns` and wait for a window below the bound.

        Waits at most RECOVERY simulated units past it; returns the recovery in simulated
        units and its wall time.
        """
        tr = self.lis.tracking
        tr.arm(since_ns)
        self.spin_until(lambda: tr.recovered is not None or (
                        tr.added_since_arm and tr.last_ns > since_ns + (RECOVERY + WINDOW) * 1e9),
                        RUN_WALL, 'recovery or its deadline in simulated time')
        assert tr.recovered is not None, (
            f'tracking RMS still {tr.rms:.4f} > {BOUND} {RECOVERY} units after '
            f't={since_ns * 1e-9:.2f}')
        recovery = (tr.recovered[0] - since_ns) * 1e-9
        assert recovery <= RECOVERY, recovery
        return recovery, tr.recovered[1]

    def finish(self):
        """Send SIGTERM to the running nodes: each exits 0 without a traceback.

        The figures come from the last plant's timing summary.
        """
        for name in sorted(self.expected):
            self.procs[name].stop()
            self.procs[name].assert_clean_exit()
        path = self.tmp / f'plant_stats_{self.starts["plant"]}.json'
        stats = json.loads(path.read_text())
        self.figures['plant_in_time_fraction'] = stats['in_time_fraction']
        self.figures['plant_command_misses'] = stats['command_misses']

    def report(self, scenario):
        print(f'\n[faults] {scenario}: ' + ', '.join(
            f'{k}={v:.3f}' if isinstance(v, float) else f'{k}={v}'
            for k, v in self.figures.items()))


@pytest.fixture
def loop(tmp_path, node_processes, ros_args):
    with node_processes as procs:
        listener = Listener()
        try:
            yield FaultLoop(procs, ros_args, listener, tmp_path)
        finally:
            listener.close()


def test_estimator_killed_controller_goes_safe_then_recovers(loop):
    lis, fig = loop.lis, loop.figures
    loop.start_and_converge()
    safe_before = int(lis.diags('controller')[-1].values['safe_entries'])
    kill_wall = loop.kill('estimator')
    loop.spin_for(0.3)                       # in-flight estimates arrive
    t_seen = max(s.t_ns for s in lis.estimates)

    def safe_seen():
        return (sum(c.t_ns > t_seen for c in lis.commands) >= 50
                and any(flag(d, 'safe_state') for d in lis.diags('controller', kill_wall)))
    loop.spin_until(safe_seen, 30.0, 'safe commands and safe_state after the kill')
    loop.spin_for(max(0.0, OUTAGE - (time.monotonic() - kill_wall)))
    # the last estimate the controller used: the last one heard here, or a later one that the
    # dying estimator's write got to the controller and not to this listener (seen once in
    # CI): its command is the last one that is not the watchdog's 0 V
    t_last = max([t_seen] + [c.t_ns for c in lis.commands if c.value != 0.0])
    assert (t_last - t_seen) // DT_NS <= 2, (t_last - t_seen) // DT_NS
    restart_wall = loop.start('estimator')
    # the loop closes again with the first command computed from a fresh estimate (not 0 V;
    # the listener may discover the new estimator later than the controller does)
    loop.spin_until(lambda: any(c.value != 0.0 for c in lis.commands if c.t_ns > t_last),
                    STARTUP_WALL, 'a command from an estimate of the restarted estimator')
    closed = next(c for c in lis.commands if c.t_ns > t_last and c.value != 0.0)
    # the watchdog: the first command after the last estimate is the safe one (0 V), at most
    # DETECT_PERIODS after that estimate, then one per /clock tick while no estimator runs
    safe = [c for c in lis.commands if c.t_ns > t_last and c.wall < restart_wall]
    assert safe, 'no command between the kill and the restart'
    detect = (safe[0].t_ns - t_last) // DT_NS
    assert detect <= DETECT_PERIODS, detect
    assert all(c.value == 0.0 for c in safe), sorted({c.value for c in safe})
    stamps = [c.t_ns for c in safe]
    assert all(b > a for a, b in zip(stamps, stamps[1:])) and all(s % DT_NS == 0 for s in stamps)
    ticks = (stamps[-1] - stamps[0]) // DT_NS + 1
    assert len(safe) >= 0.9 * ticks, (len(safe), ticks)
    entered = next(d for d in lis.diags('controller', kill_wall) if flag(d, 'safe_state'))
    assert entered.level == DiagnosticStatus.ERROR and entered.message.startswith('safe state:')
    assert int(entered.values['safe_entries']) >= safe_before + 1
    recovery, recovered_wall = loop.await_recovery(closed.t_ns)
    loop.spin_until(lambda: not flag(lis.diags('controller')[-1], 'safe_state'), 10.0,
                    'safe_state false after the restart')
    left = next(d for d in lis.diags('controller', restart_wall) if not flag(d, 'safe_state'))
    loop.finish()
    fig.update(detect_periods=int(detect), safe_commands=len(safe),
               wall_kill_to_safe_command=safe[0].wall - kill_wall,
               wall_kill_to_safe_diag=entered.wall - kill_wall,
               loop_closed_at=closed.t_ns * 1e-9,
               wall_restart_to_loop_closed=closed.wall - restart_wall,
               wall_restart_to_normal_diag=left.wall - restart_wall,
               recovery_sim=recovery, wall_restart_to_recovered=recovered_wall - restart_wall)
    loop.report('estimator kill -9')


def test_plant_restarted_estimator_and_controller_reset_and_recover(loop):
    lis, fig = loop.lis, loop.figures
    loop.start_and_converge()
    kill_wall = loop.kill('plant')
    loop.spin_for(0.3)
    t_last = lis.clock[-1].t_ns
    n_clock = len(lis.clock)
    loop.spin_for(max(0.0, OUTAGE - (time.monotonic() - kill_wall)))
    assert len(lis.clock) == n_clock, 'a /clock after the plant was killed'
    restart_wall = loop.start('plant')
    n_est, n_cmd = len(lis.estimates), len(lis.commands)

    def reset_seen():
        return all(any(int(d.values.get('clock_resets', 0)) >= 1
                       for d in lis.diags(c, restart_wall)) for c in ('estimator', 'controller'))
    loop.spin_until(lambda: any(s.t_ns < t_last for s in lis.clock[n_clock:]) and reset_seen()
                    and any(c.t_ns < t_last for c in lis.commands[n_cmd:]), STARTUP_WALL,
                    'the new plant run, clock_resets and a command of the new run')
    new_clock = next(s for s in lis.clock[n_clock:] if s.t_ns < t_last)
    first_est = next(s for s in lis.estimates[n_est:] if s.t_ns < t_last)
    first_cmd = next(c for c in lis.commands[n_cmd:] if c.t_ns < t_last)
    # Where the loop closes again in the new run is not asserted: a node detects the restart
    # from the new plant's /clock, and samples of the new run that reach it before its /clock
    # subscription has discovered the new plant are refused as stale (discovery: wall time).
    # After the reset the estimates follow the new clock sample by sample.
    recovery, recovered_wall = loop.await_recovery(0)
    est_new = [s.t_ns for s in lis.estimates[n_est:]
               if s.t_ns < t_last and s.wall >= first_est.wall]
    assert all(b > a for a, b in zip(est_new, est_new[1:]))
    assert len(est_new) >= 0.9 * (est_new[-1] - est_new[0]) / DT_NS
    resets = {c: int(lis.diags(c)[-1].values['clock_resets']) for c in ('estimator', 'controller')}
    loop.finish()
    fig.update(clock_resets=resets, new_run_first_estimate=first_est.t_ns * 1e-9,
               new_run_first_command=first_cmd.t_ns * 1e-9,
               wall_restart_to_new_clock=new_clock.wall - restart_wall,
               wall_restart_to_first_command=first_cmd.wall - restart_wall,
               recovery_sim=recovery, wall_restart_to_recovered=recovered_wall - restart_wall)
    loop.report('plant kill -9 and restart')


def test_controller_killed_plant_holds_estimator_continues_then_recovers(loop):
    lis, fig = loop.lis, loop.figures
    loop.start_and_converge()
    kill_wall = loop.kill('controller')
    loop.spin_for(0.3)
    last_cmd = max(lis.commands, key=lambda c: c.t_ns)
    recent = [c.value for c in lis.commands[-5:]]
    loop.spin_until(lambda: any(flag(d, 'holding') for d in lis.diags('plant', kill_wall)),
                    30.0, 'holding in the plant diagnostics')
    holding = next(d for d in lis.diags('plant', kill_wall) if flag(d, 'holding'))
    assert holding.level == DiagnosticStatus.WARN and holding.message.startswith('holding')
    # the plant holds the last valid command it received (exactly: test_plant_node); the
    # kill can fall between the controller's delivery to the plant and to the listener, so
    # here: one of the listener's last commands or within a tick's change of the newest
    held = float(holding.values['u'])
    assert held in recent or abs(held - recent[-1]) <= 0.5, (held, recent)
    loop.spin_for(max(0.0, CONTROLLER_OUTAGE - (time.monotonic() - kill_wall)))
    # the estimator kept estimating from the measurements (the held command as input) while
    # no controller ran: every tick of the outage's last second has its estimate (before it,
    # the shared-memory hold above; the longest gap is reported)
    settled = kill_wall + CONTROLLER_OUTAGE - 1.0
    ticks = sorted(c.t_ns for c in lis.clock if c.wall >= settled)
    restart_wall = loop.start('controller')
    during = [s.t_ns for s in lis.estimates
              if ticks and ticks[0] <= s.t_ns <= ticks[-1] and s.wall < restart_wall]
    assert ticks and len(during) >= 0.9 * len(ticks), (len(during), len(ticks))
    assert not any(flag(d, 'degraded') for d in lis.diags('estimator', kill_wall))
    # the loop closes again with the first command the plant accepts from the new controller
    # (the stamp of the plant's status when `holding` ends)
    loop.spin_until(lambda: any(not flag(d, 'holding') for d in lis.diags('plant', restart_wall)),
                    STARTUP_WALL, 'holding false after the restart')
    resumed = next(d for d in lis.diags('plant', restart_wall) if not flag(d, 'holding'))
    assert resumed.stamp_ns > last_cmd.t_ns and resumed.level == DiagnosticStatus.OK
    recovery, recovered_wall = loop.await_recovery(resumed.stamp_ns)
    loop.finish()
    walls = [kill_wall, *sorted(s.wall for s in lis.estimates
                                if kill_wall <= s.wall < restart_wall), restart_wall]
    fig.update(held_u=float(holding.values['u']), estimates_during_outage=len(during),
               wall_longest_estimate_gap=max(b - a for a, b in zip(walls, walls[1:])),
               ticks_during_outage=len(ticks),
               hold_detect_sim=float(holding.values['t']) - last_cmd.t_ns * 1e-9,
               wall_kill_to_holding_diag=holding.wall - kill_wall,
               loop_closed_at=resumed.stamp_ns * 1e-9,
               wall_restart_to_loop_closed=resumed.wall - restart_wall,
               recovery_sim=recovery, wall_restart_to_recovered=recovered_wall - restart_wall)
    loop.report('controller kill -9 and restart')
