"""The `estimator` node: full state from sparse measurements (DESIGN.md §5).

Subscribes `measurement`, `voltage_command` and the plant's `/clock`, publishes
`state_estimate` (stamp of the measurement used) and `/diagnostics`. Methods: `hinf_kf`
(6.124–6.125), `ekf` (filterpy), and for the microactuator `flatness_observer` (6.43–6.44),
whose estimate carries `x v q y_ddot e1_tilde` (the flat ÿ and the innovation the adaptive
controller needs).

Measurement k is processed with the command that answers measurement k−1 (the input applied
over [t_{k−1}, t_k]). If that command has not arrived yet the measurement waits for it, at
most `command_wait` wall seconds or until the next measurement, and is then processed with the
last command received (counted as `missing_commands`). This makes a lockstep run
deterministic whatever order the executor delivers the two topics in. The H∞ KF's time update
for sample k is done as soon as the command answering k−1 is in (`predict_ahead`), so that
in real time only the measurement update lies between measurement k and its estimate.

Dropouts: the plant publishes /clock t_k after measurement k, so a /clock stamp with no
measurement for it within `loss_wait` wall seconds (the two topics are not ordered with
respect to each other on the wire; in one process the measurement is already queued) is a
lost sample. It takes the measurement's path with y = None (time update only, the same wait
for its command) and the prediction is published stamped t_k, which answers the sample in
lockstep as `closed_loop.run_loop` does. After `max_predictions` consecutive missing samples
the estimator stops publishing (the controller's watchdog takes over) and is *degraded*
(/diagnostics at once, level ERROR); it goes on predicting, unpublished, and the next
measurement ends it. Samples that neither a measurement nor a /clock announced (a gap of more
than one period, e.g. lost /clock messages) are stepped through with y = None, unpublished,
before the next sample, so that the filter propagates the time that passed (its time update
covers one period). A measurement that arrives after its sample was predicted is rejected as
a duplicate. A /clock that goes back (a restarted plant) resets the estimator to its initial
prior and drops what is pending (`base.LoopNode`).
"""
import collections
import copy
import time

import numpy as np
from sensor_msgs.msg import JointState

from mems_control.config import actuator_methods
from mems_control.config.estimator import (DEFAULT_METHOD, FILTERS, check_method,
                                           estimator_from_values, estimator_params)
from mems_control.config.models import model_from_values
from mems_control.config.schema import diag_or_full
from mems_control.ros import fast_io
from mems_control.ros.loop_node import ERROR, LoopNode, OK, WARN
from mems_control.ros.ros_io import InputRejected
from mems_control.ros.runtime import main_for

COMMAND_NAMES = ('voltage',)


MAX_GAP_STEPS = 10_000      # unannounced samples stepped through at most, per gap


class EstimatorNode(LoopNode):
    """ROS wrapper of an estimator of `mems_control.numerics.estimators`."""

    component = 'estimator'

    def __init__(self, node_name='estimator', **kwargs):
        super().__init__(node_name, **kwargs)
        self.est = None
        self.method = check_method(self.model_name, self.override('method', DEFAULT_METHOD))
        v = self.declare_params(estimator_params(self.model_name, self.method), self._apply)
        if self.method in FILTERS:
            self.state_names = self.est.model.state_names
            self._output = lambda x_hat: x_hat
        else:
            self.state_names = actuator_methods.ESTIMATE_NAMES
            self._output = lambda x_hat: self.est.estimate_vector()
        self.measured = tuple(v['measured'])
        self.commands = collections.OrderedDict()   # stamp -> u, the last few
        self.u_last = 0.0
        self.pending = None                         # (t_ns, y, wall time) waiting for a command
        self.prev_ns = None                         # stamp of the last processed measurement
        self.missing_commands = 0
        self.failures = 0
        self.step_time = 0.0
        self.predictions = 0                        # samples stepped with y = None
        self.unpublished_predictions = 0            # of those: not published
        self.consecutive_missing = 0
        self.degraded = False
        self.lost_at = None                         # /clock stamp waiting for its measurement
        self.pub_est = self.create_publisher(JointState, 'state_estimate', self.qos)
        # CDR bytes in and out on the loop topics (fast_io): no Python message objects
        self._write_est = fast_io.writer(self.state_names)
        self.bind_publish('_publish_est', self.pub_est)
        self._predict_ahead = getattr(self.est, 'predict_ahead', None)
        self._read_meas = fast_io.reader(self.measured)
        self._read_cmd = fast_io.reader(COMMAND_NAMES, 'effort')
        self.create_subscription(JointState, 'measurement', self._on_measurement, self.qos,
                                 raw=fast_io.raw())
        self.create_subscription(JointState, 'voltage_command', self._on_command, self.qos,
                                 raw=fast_io.raw())
        self.follow_clock()        # after `measurement`: the same order as the plant's
        self.create_timer(max(0.01, v['command_wait'] / 2) if v['command_wait'] > 0 else 0.01,
                          self._on_wait_timer)
        self._loss_timer = None
        if v['loss_wait'] > 0:
            self._loss_timer = self.create_timer(v['loss_wait'], self._resolve_loss)
            self._loss_timer.cancel()
        self.start_diagnostics(v['diagnostics_period'])
        if self.method in FILTERS:   # the first steps' cold paths (both updates), on a copy
            twin, y0 = copy.deepcopy(self.est), np.zeros(len(self.measured))
            twin.step(0.0, y0, 0.0)
            twin.step(v['dt'], y0, 0.0)
        self.announce_ready(f'{self.method} on measurement -> state_estimate')

    # -- parameters -------------------------------------------------------------------------
    def _apply(self, v):
        if self.est is None:
            self.est = estimator_from_values(self.model_name, v)
            return
        if self.method not in FILTERS:
            actuator_methods.update_observer(self.est, v)
            return
        model = model_from_values(self.model_name, v)
        n, m = model.n, len(v['measured'])
        Q, R, W = (diag_or_full('Q', v['Q'], n), diag_or_full('R', v['R'], m),
                   diag_or_full('W', v['W'], n))
        est = self.est
        for name, value in (('Q', Q), ('R', R), ('W', W)):
            check = getattr(est, f'check_{name}', None)
            if check is not None:
                ok, reason = check(value)
                if not ok:
                    raise ValueError(reason)
        ok, reason = est.check_theta(v['theta'])
        if not ok:
            raise ValueError(reason)
        est.model = model
        est.set_Q(Q)
        est.set_R(R)
        if hasattr(est, 'set_W'):
            est.set_W(W)
        est.set_theta(v['theta'])

    # -- inputs -----------------------------------------------------------------------------
    def _on_command(self, msg):
        try:
            stamp, u = self._read_cmd(msg)
        except InputRejected as exc:
            self.rejections.reject('voltage_command', exc)
            return
        self.commands[stamp] = float(u[0])
        self.u_last = float(u[0])
        while len(self.commands) > 64:
            self.commands.popitem(last=False)
        if self.pending is not None and stamp == self.prev_ns:
            t_ns, y, _ = self.pending
            self.pending = None
            self._process(t_ns, y, self.commands[stamp])
        elif stamp == self.prev_ns and self.period_ns and self._predict_ahead is not None:
            # the next sample's time update now, off the path from its measurement to the
            # estimate (the filter redoes it if anything changed meanwhile)
            try:
                self._predict_ahead((stamp + self.period_ns) * 1e-9, self.commands[stamp])
            except (ValueError, np.linalg.LinAlgError):
                pass                     # the step itself will meet and report it

    def _on_measurement(self, msg):
        sample = self.gated_sample('measurement', self._read_meas, msg, self._newest_ns())
        if sample is None:
            return
        t_ns, y = sample
        if self.lost_at is not None:
            if t_ns == self.lost_at:
                self._cancel_loss()
            else:                        # a later sample: the one awaited was lost
                self._resolve_loss()
        self._sample(t_ns, y)

    def on_clock(self, t_ns):
        self._resolve_loss()             # an earlier tick still waiting: its sample was lost
        if t_ns > self._newest_ns():     # no measurement for this sample (yet)
            if self._loss_timer is None:
                self._sample(t_ns, None)
            else:
                self.lost_at = t_ns
                self._loss_timer.reset()

    def _cancel_loss(self):
        self.lost_at = None
        if self._loss_timer is not None:
            self._loss_timer.cancel()

    def _resolve_loss(self):
        """The sample of the /clock tick waiting for its measurement was lost."""
        t_ns = self.lost_at
        if t_ns is None:
            return
        self._cancel_loss()
        if t_ns > self._newest_ns():
            self._sample(t_ns, None)

    def on_clock_reset(self, t_ns):
        super().on_clock_reset(t_ns)
        self.est.reset()
        self.commands.clear()
        self.u_last = 0.0
        self.pending = None
        self.prev_ns = None
        self._cancel_loss()
        self.consecutive_missing = 0
        self._set_degraded(False)

    def on_restart_sample(self, t_ns, y):
        self._sample(t_ns, y)

    def _sample(self, t_ns, y):
        """Sample t_ns (y None: missing): processed now, or pending the command that answers
        the previous sample."""
        if self.pending is not None:     # its command never came: use the last one
            self._flush_pending()
        if self.prev_ns is None:
            self._process(t_ns, y, 0.0)
        elif self.prev_ns in self.commands:
            self._process(t_ns, y, self.commands[self.prev_ns])
        else:
            self.pending = (t_ns, y, time.monotonic())

    def _newest_ns(self):
        if self.pending is not None:
            return self.pending[0]
        return -1 if self.prev_ns is None else self.prev_ns

    def _flush_pending(self):
        t_ns, y, _ = self.pending
        self.pending = None
        self.missing_commands += 1
        self._process(t_ns, y, self.u_last)

    def _on_wait_timer(self):
        if self.pending is not None and (
                time.monotonic() - self.pending[2] >= self.params.values['command_wait']):
            self._flush_pending()

    def _process(self, t_ns, y, u_prev):
        t0 = time.perf_counter()
        try:
            u_prev = self._step_through_gap(t_ns, u_prev)
            x_hat = self.est.step(t_ns * 1e-9, y, u_prev)
        except (ValueError, np.linalg.LinAlgError) as exc:
            self.failures += 1
            self.log_throttled('error', 'step', f'estimator step failed at '
                               f't={t_ns * 1e-9:.4f}: {exc}')
            return
        self.step_time = time.perf_counter() - t0
        self.prev_ns = t_ns
        self.last_stamp_ns = t_ns
        if y is None:
            self._missing()
            if self.degraded:
                return
        else:
            self.consecutive_missing = 0
        out = self._output(x_hat)
        if not np.all(np.isfinite(out)):
            self.failures += 1
            return
        self._publish_est(self._write_est(t_ns, out))
        if y is not None:
            self._set_degraded(False)
        self.tick_done()

    def _missing(self, published=True):
        """Count a sample stepped with y = None; beyond max_predictions: degraded."""
        self.predictions += 1
        self.consecutive_missing += 1
        if self.consecutive_missing > self.params.values['max_predictions']:
            self._set_degraded(True)
        if self.degraded or not published:
            self.unpublished_predictions += 1

    def _step_through_gap(self, t_ns, u_prev):
        """Step the samples between the last one and t_ns that nothing announced with
        y = None (unpublished, at most MAX_GAP_STEPS); returns the command over the last
        interval before t_ns."""
        period = self.period_ns
        if self.prev_ns is None or not period:
            return u_prev
        gap = round((t_ns - self.prev_ns) / period) - 1
        if gap > MAX_GAP_STEPS:
            self.log_throttled('warning', 'gap', f'{gap} samples lost before '
                               f't={t_ns * 1e-9:.4f}: stepping through the first '
                               f'{MAX_GAP_STEPS} only')
            gap = MAX_GAP_STEPS
        s, u = self.prev_ns, u_prev
        for _ in range(gap):
            s += period
            self.est.step(s * 1e-9, None, u)
            self._missing(published=False)
            u = self.commands.get(s, u)
        return u

    def _set_degraded(self, degraded):
        if degraded == self.degraded:
            return
        self.degraded = degraded
        if degraded:
            self.log_throttled('error', 'degraded', f'degraded: {self.consecutive_missing} '
                               'consecutive missing samples, no estimate published until a '
                               'measurement arrives', 1.0)
        else:
            self.log_throttled('info', 'resumed', 'measurements resumed: estimator no longer '
                               'degraded', 1.0)
        self.publish_diagnostics()

    def diagnostic_values(self):
        values = dict(self.est.diagnostics())
        values.update({'step_time_us': self.step_time * 1e6,
                       'missing_commands': self.missing_commands, 'failures': self.failures,
                       'degraded': self.degraded, 'predictions': self.predictions,
                       'unpublished_predictions': self.unpublished_predictions,
                       'consecutive_missing': self.consecutive_missing})
        if self.degraded:
            return ERROR, (f'degraded: {self.consecutive_missing} consecutive missing samples, '
                           'no estimate published'), values
        level = WARN if self.failures or values.get('theta_fallbacks', 0) else OK
        return level, 'running', values


def main(argv=None):
    return main_for(lambda context: EstimatorNode(context=context),
                    'MEMS state estimator node', argv)


if __name__ == '__main__':
    main()
