"""The estimator's sequencing: which sample it steps next, and with which command.

Measurement k is processed with the command that answers measurement k−1 (the input applied
over [t_{k−1}, t_k]). If that command has not arrived, the measurement waits for it, at most
`command_wait` wall seconds or until the next sample, and is then processed with the last
command received (counted as `missing_commands`). A lockstep run is thus deterministic
whatever order the two topics are delivered in. Once the command answering k−1 is in, the
H∞ KF's time update for sample k is done ahead (`predict_ahead`), so that only the
measurement update lies between measurement k and its estimate.

Dropouts: a /clock tick with no measurement for it within `loss_wait` wall seconds is a lost
sample (the two topics are not ordered with respect to each other). It is stepped with
y = None (time update only, the same wait for its command) and the prediction is published
with its stamp. After `max_predictions` consecutive missing samples the estimator is
*degraded*: it goes on predicting, unpublished, and the next measurement ends it. Samples
that nothing announced (a gap of more than one period: lost /clock ticks) are stepped through
with y = None, unpublished (at most MAX_GAP_STEPS), before the next sample. `newest_ns` is
the stamp gate for measurements: one arriving after its sample was predicted is a duplicate.
A clock reset (`reset`) returns the estimator to its initial prior and drops what is pending.

Wall time is an argument of the events (`now`); `step_time` alone is measured here.
"""
import collections
import time
from typing import NamedTuple, Optional

import numpy as np

#: a step that fails with these is counted and logged, and the loop goes on: a diverging
#: filter can overflow a Python float power (OverflowError) before any finiteness check
STEP_ERRORS = (ValueError, ArithmeticError, np.linalg.LinAlgError)
MAX_GAP_STEPS = 10_000      # unannounced samples stepped through at most, per gap
COMMAND_HISTORY = 64        # commands kept, by stamp


class Pending(NamedTuple):
    """A sample waiting for the command that answers the one before it."""

    t_ns: int
    y: Optional[np.ndarray]   # None: a missing sample
    since: float              # wall time it began to wait


def _nothing(*args):
    pass


class SamplePairing:
    """Feeds `estimator.step` samples paired with their commands.

    `output(x_hat)` is what an estimate publishes; `clock` is the followed `ClockFollower`
    (its period). The owner is told through `publish(t_ns, out)`, then
    `degraded_changed(degraded)`, then `answered()` (the tick is answered);
    `wait_for_measurement(waiting)` starts (True) or stops its `loss_wait` timer, whose end
    it reports with `loss_timeout`; `log(level, key, message, period=2.0)` as
    `ros_io.ThrottledLog`.
    """

    def __init__(self, estimator, output, clock, loss_wait, command_wait, max_predictions, *,
                 publish, answered=_nothing, degraded_changed=_nothing,
                 wait_for_measurement=_nothing, log=_nothing):
        self.est, self.output, self.clock = estimator, output, clock
        self.loss_wait = loss_wait
        self.command_wait, self.max_predictions = command_wait, max_predictions
        self._publish, self._answered = publish, answered
        self._degraded_changed, self._wait_for_measurement = degraded_changed, wait_for_measurement
        self._log = log
        self._predict_ahead = getattr(estimator, 'predict_ahead', None)
        self.commands = collections.OrderedDict()   # stamp -> u, the last few
        self.u_last = 0.0
        self.pending = None          # a `Pending` sample
        self.prev_ns = None          # stamp of the last processed sample
        self.awaited_ns = None       # a /clock stamp waiting for its measurement
        self.missing_commands = 0
        self.failures = 0
        self.step_time = 0.0
        self.predictions = 0         # samples stepped with y = None
        self.unpublished_predictions = 0
        self.consecutive_missing = 0
        self.degraded = False

    @property
    def newest_ns(self):
        """The newest sample processed or pending (−1: none): a measurement must be newer."""
        if self.pending is not None:
            return self.pending.t_ns
        return -1 if self.prev_ns is None else self.prev_ns

    # -- events -----------------------------------------------------------------------------
    def command(self, stamp_ns, u):
        """Take the command `u` answering sample `stamp_ns`."""
        self.commands[stamp_ns] = self.u_last = u
        while len(self.commands) > COMMAND_HISTORY:
            self.commands.popitem(last=False)
        if stamp_ns != self.prev_ns:
            return
        if self.pending is not None:
            t_ns, y, _ = self.pending
            self.pending = None
            self._process(t_ns, y, u)
        elif self.clock.period_ns and self._predict_ahead is not None:
            # the next sample's time update now, off the path from its measurement to the
            # estimate (the filter redoes it if anything changed meanwhile)
            try:
                self._predict_ahead((stamp_ns + self.clock.period_ns) * 1e-9, u)
            except STEP_ERRORS:
                pass                 # the step itself will meet and report it

    def measurement(self, t_ns, y, now):
        """Take measurement y of sample t_ns (newer than `newest_ns`) at wall time `now`."""
        if self.awaited_ns is not None:
            if t_ns == self.awaited_ns:
                self._stop_waiting()
            else:                    # a later sample: the one awaited was lost
                self.loss_timeout(now)
        self._sample(t_ns, y, now)

    def clock_tick(self, t_ns, now):
        """Take an accepted /clock stamp (after the reset, if it was one)."""
        self.loss_timeout(now)       # an earlier tick still waiting: its sample was lost
        if t_ns > self.newest_ns:    # no measurement for this sample (yet)
            if self.loss_wait <= 0:
                self._sample(t_ns, None, now)
            else:
                self.awaited_ns = t_ns
                self._wait_for_measurement(True)

    def loss_timeout(self, now):
        """End the loss wait: the awaited tick's measurement did not come, its sample is lost."""
        t_ns = self.awaited_ns
        if t_ns is None:
            return
        self._stop_waiting()
        if t_ns > self.newest_ns:
            self._sample(t_ns, None, now)

    def timer(self, now):
        """Give a sample that waited `command_wait` for its command the last one received."""
        if self.pending is not None and now - self.pending.since >= self.command_wait:
            self._flush_pending()

    def reset(self):
        """Start again (the clock went back): the initial prior, nothing pending."""
        self.est.reset()
        self.commands.clear()
        self.u_last = 0.0
        self.pending = None
        self.prev_ns = None
        self._stop_waiting()
        self.consecutive_missing = 0
        self._set_degraded(False)

    # -- steps ------------------------------------------------------------------------------
    def _stop_waiting(self):
        self.awaited_ns = None
        self._wait_for_measurement(False)

    def _sample(self, t_ns, y, now):
        """Process sample t_ns (y None: missing) now, or pending its command.

        The command is the one that answers the previous sample.
        """
        if self.pending is not None:     # its command never came: use the last one
            self._flush_pending()
        if self.prev_ns is None:
            self._process(t_ns, y, 0.0)
        elif self.prev_ns in self.commands:
            self._process(t_ns, y, self.commands[self.prev_ns])
        else:
            self.pending = Pending(t_ns, y, now)

    def _flush_pending(self):
        t_ns, y, _ = self.pending
        self.pending = None
        self.missing_commands += 1
        self._process(t_ns, y, self.u_last)

    def _process(self, t_ns, y, u_prev):
        t0 = time.perf_counter()
        try:
            u_prev = self._step_through_gap(t_ns, u_prev)
            x_hat = self.est.step(t_ns * 1e-9, y, u_prev)
        except STEP_ERRORS as exc:
            self.failures += 1
            self._log('error', 'step', f'estimator step failed at t={t_ns * 1e-9:.4f}: {exc}')
            return
        self.step_time = time.perf_counter() - t0
        self.prev_ns = t_ns
        if y is None:
            self._missing()
            if self.degraded:
                return
        else:
            self.consecutive_missing = 0
        out = self.output(x_hat)
        if not np.isfinite(out).all():      # the method: ~1/5 the cost of np.all(...)
            self.failures += 1
            return
        self._publish(t_ns, out)
        if y is not None:
            self._set_degraded(False)
        self._answered()

    def _missing(self, published=True):
        """Count a sample stepped with y = None; beyond max_predictions: degraded."""
        self.predictions += 1
        self.consecutive_missing += 1
        if self.consecutive_missing > self.max_predictions:
            self._set_degraded(True)
        if self.degraded or not published:
            self.unpublished_predictions += 1

    def _step_through_gap(self, t_ns, u_prev):
        """Step the samples before t_ns that nothing announced with y = None.

        Unpublished, at most MAX_GAP_STEPS; returns the command over the last interval
        before t_ns.
        """
        period = self.clock.period_ns
        if self.prev_ns is None or not period:
            return u_prev
        gap = round((t_ns - self.prev_ns) / period) - 1
        if gap > MAX_GAP_STEPS:
            self._log('warning', 'gap', f'{gap} samples lost before t={t_ns * 1e-9:.4f}: '
                      f'stepping through the first {MAX_GAP_STEPS} only')
            gap = MAX_GAP_STEPS
        s, u = self.prev_ns, u_prev
        for _ in range(gap):
            s += period
            self.est.step(s * 1e-9, None, u)
            self._missing(published=False)
            u = self.commands.get(s, u)
        return u

    def _set_degraded(self, degraded):
        if degraded != self.degraded:
            self.degraded = degraded
            self._degraded_changed(degraded)
