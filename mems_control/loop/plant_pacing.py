"""When the plant simulator steps and with which command, and its timing figures (no ROS).

Sample k is measured (`measure`) and sent (`sample_sent`, with the wall time); then

* `lockstep`: the plant waits for the command whose stamp equals t_k and steps when it comes
  (`command` → True); a wait longer than `lockstep_timeout` wall seconds (`check_wait`) counts
  a miss and steps with the last command held. Every sample is waited for, dropped or not:
  the estimator answers a dropped one with a prediction (its /clock is the cue), as
  `closed_loop.run_loop` steps the estimator with y = None;
* `realtime`: a wall timer steps with the latest command (`tick`); a tick that finds the last
  sample unanswered counts a miss.

Either way the last valid command is held while none comes; more than `hold_warn_periods`
samples without one is `holding`. A command is refused when it is not newer than the last one
taken (`duplicate`, `stale`) or is stamped after the current sample (`future`). Wall times are
monotonic nanoseconds passed in by the caller.
"""
import json
import os
import resource

from mems_control.loop.latency import LatencyStats
from mems_control.loop.rejection import InputRejected, check_newer

SENT_KEPT = 64      # measurements whose wall time of publication is kept for the latency
FINISH_ERRORS = {'contact': 'plate contact, x reached 1',       # the finishes that are faults
                 'non_finite': 'state became non-finite'}


class PlantPacing:
    """The pacing of `sim` (a `PlantSimulator`).

    Held command, lockstep wait, misses, holding, finish, sense→actuate latency (`latency`)
    and the run's timing.
    """

    def __init__(self, sim, lockstep, duration=0.0, lockstep_timeout=1.0, hold_warn_periods=3):
        self.sim = sim
        self.lockstep = lockstep
        self.configure(duration, lockstep_timeout, hold_warn_periods)
        self.u = 0.0                  # held command
        self.waiting_ns = None        # lockstep: the sample whose answer is awaited
        self.answered_ns = -1         # newest sample stamp a command answered
        self.misses = 0
        self.command_k = 0            # sample index when the last command was taken
        self.holding = False
        self.started = False
        self.finish_reason = None
        self.ticks = 0                # realtime timer ticks after sample 0
        self.latency = LatencyStats()
        self.wall_start_ns = None     # wall time of sample 0
        self.wall_last_ns = None      # wall time of the last sample sent
        self._wait_since_ns = None    # lockstep: wall time the wait for a command began
        self._sent_wall = {}          # stamp -> wall time its measurement was sent

    def configure(self, duration, lockstep_timeout, hold_warn_periods):
        """Take new settings (runtime parameters); `duration`: simulated time (0: no end)."""
        self.duration = duration
        self.lockstep_timeout = lockstep_timeout
        self.hold_warn_periods = hold_warn_periods

    @property
    def finished(self):
        return self.finish_reason is not None

    @property
    def unanswered(self):
        """Samples stepped since the last command was taken."""
        return self.sim.k - self.command_k

    def start(self):
        """Start the run: True the first time (send sample 0, start a realtime timer)."""
        if self.started:
            return False
        self.started = True
        return True

    def measure(self):
        """Measure sample k: (t_ns, the measured subset or None if dropped, true state)."""
        sim = self.sim
        return sim.t_ns, sim.measure(), sim.x

    def sample_sent(self, t_ns, measured, now_ns):
        """Record that sample t_ns went out at `now_ns` (its measurement too, if `measured`).

        Lockstep: the wait for its command begins.
        """
        if self.wall_start_ns is None:
            self.wall_start_ns = now_ns
        self.wall_last_ns = now_ns
        if measured:
            sent = self._sent_wall
            sent[t_ns] = now_ns
            if len(sent) > SENT_KEPT:
                del sent[next(iter(sent))]
        if self.lockstep:
            self.waiting_ns = t_ns
            self._wait_since_ns = now_ns

    def check_command(self, stamp_ns):
        """Refuse (`InputRejected`) a command stamp that cannot be taken.

        Not newer than the last one taken: `duplicate`, `stale`; after the current sample:
        `future`.
        """
        check_newer(stamp_ns, self.answered_ns)
        if stamp_ns > self.sim.t_ns:
            raise InputRejected('future', f'stamp {stamp_ns} ahead of sample {self.sim.t_ns}')

    def command(self, stamp_ns, u, now_ns):
        """Take the command u stamped `stamp_ns` (not refused), received at `now_ns`.

        Returns (step now, holding ended); lockstep steps when it answers the awaited sample.
        """
        sent = self._sent_wall.pop(stamp_ns, None)
        if sent is not None:
            self.latency.add(now_ns - sent)
        self.u = u
        self.answered_ns = stamp_ns
        self.command_k = self.sim.k
        resumed, self.holding = self.holding, False
        if self.finished or not self.started:
            return False, resumed
        if self.lockstep and self.waiting_ns == stamp_ns:
            self.waiting_ns = None
            return True, resumed
        return False, resumed

    def check_wait(self, now_ns):
        """Check the lockstep wait: True if it has timed out.

        That is a miss; the plant steps with the held command.
        """
        if (self.finished or self.waiting_ns is None
                or now_ns - self._wait_since_ns < self.lockstep_timeout * 1e9):
            return False
        self.misses += 1
        self.waiting_ns = None
        return True

    def tick(self):
        """Take a realtime wall tick: True to step (a miss if the last sample is unanswered)."""
        if self.finished:
            return False
        self.ticks += 1
        if self.answered_ns < self.sim.t_ns:
            self.misses += 1
        return True

    def step(self):
        """Step the simulator with the held command: (finish reason or None, holding changed).

        The run finishes on the simulator's stop reason or at `duration`.
        """
        sim = self.sim
        reason = sim.step(self.u)
        if not reason and self.duration > 0 and sim.t >= self.duration - 1e-12:
            reason = 'duration'
        if reason:
            self.finish_reason = reason
            return reason, False
        holding = self.unanswered > self.hold_warn_periods
        changed, self.holding = holding != self.holding, holding
        return None, changed

    def in_time_fraction(self):
        """Return the fraction of realtime ticks whose sample was answered before the next.

        None in lockstep or before the first tick.
        """
        if self.lockstep or not self.ticks:
            return None
        return 1.0 - self.misses / self.ticks

    def status(self):
        """Return (severity 'ok', 'warn' or 'error', message) of the plant's /diagnostics."""
        message = 'running' if self.started and not self.finished else (
            self.finish_reason or 'waiting for the loop to connect')
        if self.finish_reason in FINISH_ERRORS:
            return 'error', message
        if self.holding:
            return 'warn', (f'holding: no command for {self.unanswered} samples, '
                            f'u={self.u:g} held')
        return 'ok', message

    def diagnostics(self):
        """Return the figures of the plant's /diagnostics."""
        lat = self.latency
        return {'t': self.sim.t, 'samples': self.sim.k, 'u': self.u,
                'command_misses': self.misses, 'holding': self.holding,
                'contact': self.finish_reason == 'contact',
                'latency_p50_us': lat.percentile_us(50), 'latency_p99_us': lat.percentile_us(99),
                'latency_max_us': lat.max_ns / 1000.0, 'answered': lat.count}

    def timing(self):
        """Return the run's timing as a JSON-able dict.

        Samples, ticks, misses, in-time fraction, wall time, achieved rate, latency, the
        process's CPU time and peak memory, the finish reason.
        """
        wall = None
        if self.wall_start_ns is not None and self.wall_last_ns > self.wall_start_ns:
            wall = (self.wall_last_ns - self.wall_start_ns) * 1e-9
        samples = self.sim.k
        usage = resource.getrusage(resource.RUSAGE_SELF)
        return {'samples': samples, 'ticks': self.ticks, 'command_misses': self.misses,
                'in_time_fraction': self.in_time_fraction(), 'wall_time_s': wall,
                'achieved_rate_hz': samples / wall if wall else None,
                'latency': self.latency.summary(),
                'cpu_s': usage.ru_utime + usage.ru_stime, 'max_rss_kb': usage.ru_maxrss,
                'finish_reason': self.finish_reason}

    def write_timing(self, path, header):
        """Write `header` and `timing()` as JSON to `path` (whole: a temporary file moved)."""
        tmp = f'{path}.tmp{os.getpid()}'
        with open(tmp, 'w', encoding='utf-8') as fh:
            json.dump({**header, **self.timing()}, fh, indent=2)
        os.replace(tmp, path)
