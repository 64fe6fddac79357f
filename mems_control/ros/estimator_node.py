"""The `estimator` node: full state from sparse measurements.

Subscribes `measurement`, `voltage_command` and the plant's `clock`, publishes
`state_estimate` (stamp of the measurement used) and `/diagnostics`; its writer on
`estimator_alive` never writes: it offers the liveliness the controller's watchdog follows.
Methods: `hinf_kf` (6.124–6.125), `ekf` (filterpy), and for the microactuator
`flatness_observer` (6.43–6.44),
whose estimate carries `x v q y_ddot e1_tilde` (the flat ÿ and the innovation the adaptive
controller needs). Which sample is stepped with which command, the losses and the degraded
state: `loop.sample_pairing.SamplePairing`.

Lifecycle: configure builds the estimator; inactive, the node ignores its inputs and
publishes no estimate; cleanup drops the estimator (the next configure starts afresh).
"""
import copy
import time

import numpy as np
from sensor_msgs.msg import JointState
from std_msgs.msg import Empty

from mems_control.config import actuator_methods
from mems_control.config.estimator import (DEFAULT_METHOD, FILTERS, check_method,
                                           estimator_from_values, estimator_params,
                                           update_filter)
from mems_control.loop.rejection import InputRejected
from mems_control.loop.sample_pairing import SamplePairing
from mems_control.ros import fast_io
from mems_control.ros.loop_node import (ALIVE_TOPIC, ERROR, LoopNode, OK, WARN,
                                        liveliness_qos)
from mems_control.ros.runtime import main_for

COMMAND_NAMES = ('voltage',)


def _of_pairing(name):
    return property(lambda self: getattr(self.pairing, name),
                    doc=f'`SamplePairing.{name}` of the node.')


class EstimatorNode(LoopNode):
    """ROS wrapper of an estimator of `mems_control.numerics.estimators`."""

    component = 'estimator'
    (pending, prev_ns, commands, missing_commands, failures, predictions,
     unpublished_predictions, consecutive_missing, degraded) = map(_of_pairing, (
         'pending', 'prev_ns', 'commands', 'missing_commands', 'failures', 'predictions',
         'unpublished_predictions', 'consecutive_missing', 'degraded'))

    def __init__(self, node_name='estimator', **kwargs):
        super().__init__(node_name, **kwargs)
        self.est = self.pairing = None
        self.method = check_method(self.model_name, self.override('method', DEFAULT_METHOD))
        self.finish_init()

    def configure_node(self):
        v = self.declare_params(estimator_params(self.model_name, self.method), self._apply)
        if self.method in FILTERS:
            self.state_names = self.est.model.state_names
            self._output = lambda x_hat: x_hat
        else:
            self.state_names = actuator_methods.ESTIMATE_NAMES
            self._output = lambda x_hat: self.est.estimate_vector()
        self.measured = tuple(v['measured'])
        self.pub_est = self.create_publisher(JointState, 'state_estimate', self.qos)
        self.pub_alive = self.create_publisher(Empty, ALIVE_TOPIC, liveliness_qos(offered=True))
        # CDR bytes in and out on the loop topics (fast_io): no Python message objects
        self._write_est = fast_io.writer(self.state_names)
        self.bind_publish('_publish_est', self.pub_est)
        self._read_meas = fast_io.reader(self.measured)
        self._read_cmd = fast_io.reader(COMMAND_NAMES, 'effort')
        self.create_subscription(JointState, 'measurement', self._on_measurement, self.qos,
                                 raw=fast_io.raw())
        self.create_subscription(JointState, 'voltage_command', self._on_command, self.qos,
                                 raw=fast_io.raw())
        self.follow_clock()        # after `measurement`: the same order as the plant's
        self.pairing = SamplePairing(
            self.est, self._output, self.clock_follower, v['loss_wait'], v['command_wait'],
            v['max_predictions'], publish=self._publish, answered=self.tick_done,
            degraded_changed=self._degraded_changed,
            wait_for_measurement=self._wait_for_measurement, log=self.log_throttled)
        self.create_timer(max(0.01, v['command_wait'] / 2) if v['command_wait'] > 0 else 0.01,
                          self._on_pairing_timer)
        self._loss_timer = None
        if v['loss_wait'] > 0:
            self._loss_timer = self.create_timer(
                v['loss_wait'], lambda: self.pairing.loss_timeout(time.monotonic()))
            self._loss_timer.cancel()
        self.start_diagnostics(v['diagnostics_period'], self.sim_time_periods(v))
        if self.method in FILTERS:   # the first steps' cold paths (both updates), on a copy
            twin, y0 = copy.deepcopy(self.est), np.zeros(len(self.measured))
            twin.step(0.0, y0, 0.0)
            twin.step(v['dt'], y0, 0.0)
        self.announce_ready(f'{self.method} on measurement -> state_estimate')

    def release_objects(self):
        self.est = self.pairing = self._loss_timer = None

    def deactivate_node(self):
        if self._loss_timer is not None:
            self._loss_timer.cancel()

    def _on_pairing_timer(self):
        if self.active:
            self.pairing.timer(time.monotonic())

    # -- parameters -------------------------------------------------------------------------
    def _apply(self, v):
        if self.est is None:
            self.est = estimator_from_values(self.model_name, v)
        elif self.method not in FILTERS:
            actuator_methods.update_observer(self.est, v)
        else:
            self._update_filter(v)
        if self.pairing is not None:
            self.pairing.command_wait = v['command_wait']
            self.pairing.max_predictions = v['max_predictions']

    def _update_filter(self, v):
        update_filter(self.est, self.model_name, v)

    # -- inputs -----------------------------------------------------------------------------
    def _on_command(self, msg):
        if not self.active:
            return
        try:
            stamp, u = self._read_cmd(msg)
        except InputRejected as exc:
            self.rejections.reject('voltage_command', exc)
            return
        self.pairing.command(stamp, float(u[0]))

    def _on_measurement(self, msg):
        if not self.active:
            return
        sample = self.gated_sample('measurement', self._read_meas, msg,
                                   self.pairing.newest_ns)
        if sample is not None:
            self.pairing.measurement(*sample, time.monotonic())

    def on_clock(self, t_ns):
        self.pairing.clock_tick(t_ns, time.monotonic())

    def on_clock_reset(self, t_ns):
        super().on_clock_reset(t_ns)
        self.pairing.reset()

    def on_restart_sample(self, t_ns, y):
        self.pairing.measurement(t_ns, y, time.monotonic())

    # -- outputs ----------------------------------------------------------------------------
    def _publish(self, t_ns, out):
        self._publish_est(self._write_est(t_ns, out))

    def _wait_for_measurement(self, waiting):
        if self._loss_timer is not None:
            if waiting:
                self._loss_timer.reset()
            else:
                self._loss_timer.cancel()

    def _degraded_changed(self, degraded):
        if degraded:
            self.log_throttled('error', 'degraded', f'degraded: {self.consecutive_missing} '
                               'consecutive missing samples, no estimate published until a '
                               'measurement arrives', 1.0)
        else:
            self.log_throttled('info', 'resumed', 'measurements resumed: estimator no longer '
                               'degraded', 1.0)
        self.publish_diagnostics()

    def diagnostics_stamp_ns(self):
        return 0 if self.pairing.prev_ns is None else self.pairing.prev_ns

    def diagnostic_values(self):
        p = self.pairing
        values = dict(self.est.diagnostics())
        values.update({'step_time_us': p.step_time * 1e6,
                       'missing_commands': p.missing_commands, 'failures': p.failures,
                       'degraded': p.degraded, 'predictions': p.predictions,
                       'unpublished_predictions': p.unpublished_predictions,
                       'consecutive_missing': p.consecutive_missing})
        if p.degraded:
            return ERROR, (f'degraded: {p.consecutive_missing} consecutive missing samples, '
                           'no estimate published'), values
        level = WARN if p.failures or values.get('theta_fallbacks', 0) else OK
        return level, 'running', values


def main(argv=None):
    return main_for(lambda context: EstimatorNode(context=context),
                    'MEMS state estimator node', argv)


if __name__ == '__main__':
    main()
