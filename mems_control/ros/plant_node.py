"""The `plant` node: simulates a MEMS and publishes sparse, noisy measurements.

Publishes `measurement` (the measured subset), `true_state` (ground truth, for evaluation),
`clock` (simulated time, relative: `/dev1/clock` in namespace /dev1) and `/diagnostics`;
subscribes `voltage_command`.

Sample k: the measurement (unless dropped), true_state, then the clock, all stamped t_k. When
the simulator steps, with which command, and the holding state are `loop.plant_pacing`:
`lockstep` waits for the command answering each sample (a watch timer every eighth of
`lockstep_timeout` checks the wait: a one-shot timer cancelled and reset every sample cost
~30 µs a step in the EventsExecutor), `realtime` steps on a wall timer at `rate` Hz.
`holding` is reported at once on /diagnostics (level WARN).

Lifecycle: configure builds the simulator at t = 0; activate starts the loop once the loop
topics are matched (with `wait_for_recorder`, the recorder too: `loop.start_gate`) and
`start_delay` has passed (`start` starts it at once); deactivate
pauses it (no step, no sample: a command that comes meanwhile is kept, and activate steps
with it, so a paused run goes on as if it had not paused); cleanup
drops the simulator (the next configure starts at t = 0 again).
"""
import time

import numpy as np
from rclpy.task import Future
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from mems_control.config.plant import plant_model, plant_params, simulator_from_values
from mems_control.loop.plant_pacing import FINISH_ERRORS, PlantPacing
from mems_control.loop.start_gate import plant_links_missing
from mems_control.loop.rejection import InputRejected
from mems_control.ros import fast_io
from mems_control.ros.graph import loop_unlinked, recorder_missing
from mems_control.ros.loop_node import CLOCK_TOPIC, ERROR, LoopNode, OK, WARN
from mems_control.ros.runtime import main_for

COMMAND_NAMES = ('voltage',)


def pacing_settings(v):
    return v['duration'], v['lockstep_timeout'], v['hold_warn_periods']


class PlantNode(LoopNode):
    """ROS wrapper of `PlantSimulator`, paced by `PlantPacing`."""

    component = 'plant'

    def __init__(self, node_name='plant', **kwargs):
        super().__init__(node_name, **kwargs)
        self.sim = self.pacing = None
        self.finished_future = Future()   # its result: the finish reason
        self._start_timer = self._wait_timer = self._tick_timer = None
        self._step_pending = False      # a command came while paused (inactive)
        self.finish_init()

    def configure_node(self):
        self.sim = None
        v = self.declare_params(plant_params(self.model_name), self._apply)
        self.pacing = PlantPacing(self.sim, v['mode'] == 'lockstep', *pacing_settings(v))
        self.latency = self.pacing.latency
        qos = self.qos
        self.pub_meas = self.create_publisher(JointState, 'measurement', qos)
        self.pub_true = self.create_publisher(JointState, 'true_state', qos)
        self.pub_clock = self.create_publisher(Clock, CLOCK_TOPIC, 10)
        self.sub_cmd = self.create_subscription(JointState, 'voltage_command', self._on_command,
                                                qos, raw=fast_io.raw())
        # CDR bytes in and out on the loop topics (fast_io): no Python message objects
        self._write_meas = fast_io.writer(self.sim.measured)
        self._write_true = fast_io.writer(self.sim.model.state_names)
        self._write_clock = fast_io.clock_writer()
        self.bind_publish('_publish_meas', self.pub_meas)
        self.bind_publish('_publish_true', self.pub_true)
        self.bind_publish('_publish_clock', self.pub_clock)
        self._read_cmd = fast_io.reader(COMMAND_NAMES, 'effort')
        if self.finished_future.done():
            self.finished_future = Future()
        self.finished = False
        self._start_at = None
        if self.pacing.lockstep:
            self._wait_timer = self._create_wait_timer(v['lockstep_timeout'])
        self.start_diagnostics(v['diagnostics_period'],
                               self.sim_time_periods(v, self.pacing.lockstep))
        self.announce_ready(f'{self.model_name}, {v["mode"]}')

    def release_objects(self):
        self.sim = None
        self._step_pending = False
        self._start_timer = self._wait_timer = self._tick_timer = None

    def activate_node(self):
        if self._step_pending:
            self._step_pending = False
            self._advance()
            self.tick_done()
        if not self.pacing.started:
            self._start_timer = self.create_timer(0.02, self._try_autostart)
            self._made.append(self._start_timer)
        for timer in (self._wait_timer, self._tick_timer):
            if timer is not None:
                timer.reset()

    def deactivate_node(self):
        for timer in (self._start_timer, self._wait_timer, self._tick_timer):
            if timer is not None:
                timer.cancel()

    @property
    def finish_reason(self):
        return self.pacing.finish_reason

    @property
    def misses(self):
        return self.pacing.misses

    def _apply(self, v):
        """Validate a candidate parameter set and, if it all works, apply it to the simulator."""
        if self.sim is None:
            self.sim = simulator_from_values(self.model_name, v)
            return
        model = plant_model(self.model_name, v)
        sim = self.sim
        sim.model, sim.dt, sim.substeps = model, v['dt'], v['substeps']
        sim.noise.sigma_w, sim.noise.sigma_v = v['sigma_w'], v['sigma_v']
        sim.noise.dropout = v['dropout']
        sim.bias = np.asarray(v['disturbance_bias'], dtype=float)
        if self._wait_timer is not None and v['lockstep_timeout'] != self.params.values[
                'lockstep_timeout']:
            self._made.remove(self._wait_timer)
            self.destroy_timer(self._wait_timer)
            self._wait_timer = self._create_wait_timer(v['lockstep_timeout'])
            self._made.append(self._wait_timer)
        self.pacing.configure(*pacing_settings(v))

    def _create_wait_timer(self, timeout):
        """Create the lockstep watch: every timeout/8 (at least 1 ms) it checks the wait."""
        return self.create_timer(max(timeout / 8.0, 1e-3), self._check_wait)

    def _try_autostart(self):
        now = self.get_clock().now().nanoseconds
        recorder = bool(self.params.values.get('wait_for_recorder', ''))
        if (plant_links_missing(self.pub_meas.get_subscription_count(),
                                self.pub_clock.get_subscription_count(),
                                self.sub_cmd.get_publisher_count(), recorder)
                or loop_unlinked(self) or not self._recorder_ready()):
            self._start_at = None
            return
        if self._start_at is None:
            self._start_at = now + int(self.params.values['start_delay'] * 1e9)
        if now >= self._start_at:
            self.start()

    def _recorder_ready(self):
        """Return True without `wait_for_recorder`, or once it has every loop topic."""
        name = self.params.values.get('wait_for_recorder', '')
        if not name:
            return True
        recorder, missing = recorder_missing(self, name, {
            'measurement': self.pub_meas, 'true_state': self.pub_true,
            CLOCK_TOPIC: self.pub_clock})
        if missing:
            self.log_throttled('info', 'recorder', f'waiting for {recorder} on '
                               f'{", ".join(missing)}', 2.0)
        return not missing

    def start(self):
        """Activate if needed, then publish sample 0 (lockstep) or start the wall timer."""
        self.bring_up()
        if self._start_timer is not None:
            self.destroy_timer(self._start_timer)
            self._made.remove(self._start_timer)
            self._start_timer = None
        if not self.pacing.start():
            return
        self._publish_sample()
        if not self.pacing.lockstep:
            self._tick_timer = self.create_timer(1.0 / self.params.values['rate'],
                                                 self._on_tick)
            self._made.append(self._tick_timer)

    def _publish_sample(self):
        """Publish (unless dropped) the measurement, true_state and clock at t_k."""
        t_ns, y, x = self.pacing.measure()
        now = time.monotonic_ns()
        if y is not None:             # the measurement first: it starts the loop's latency
            self._publish_meas(self._write_meas(t_ns, y))
        self._publish_true(self._write_true(t_ns, x))
        self._publish_clock(self._write_clock(t_ns))
        self.pacing.sample_sent(t_ns, y is not None, now)

    def _advance(self):
        """Step the simulator with the held command, then publish the next sample."""
        reason, holding_changed = self.pacing.step()
        if reason:
            return self._finish(reason)
        if holding_changed:
            self._holding_changed()
        self._publish_sample()

    def _holding_changed(self):
        p = self.pacing
        if p.holding:
            self.log_throttled('warning', 'holding', f'holding u={p.u:g}: no command for '
                               f'{p.unanswered} samples', 1.0)
        else:
            self.log_throttled('info', 'resumed', 'commands resumed', 1.0)
        self.publish_diagnostics()

    def finish(self, reason):
        self.finished = True
        if not self.finished_future.done():
            self.finished_future.set_result(reason)

    def _finish(self, reason):
        self.finish(reason)
        for timer in (self._wait_timer, self._tick_timer):
            if timer is not None:
                timer.cancel()
        if reason in FINISH_ERRORS:
            self.get_logger().error(f'simulation stopped at t={self.sim.t:.4f}: {reason} '
                                    f'({FINISH_ERRORS[reason]})')
        else:
            self.get_logger().info(f'simulation finished at t={self.sim.t:.4f}')
        self.publish_diagnostics()

    def _on_command(self, msg):
        p = self.pacing
        try:
            stamp, u = self._read_cmd(msg)
            p.check_command(stamp)
        except InputRejected as exc:
            self.rejections.reject('voltage_command', exc)
            return
        step, resumed = p.command(stamp, float(u[0]), time.monotonic_ns())
        self.last_stamp_ns = stamp
        if resumed:
            self._holding_changed()
        if p.finished or not p.started:
            return
        if step and not self.active:     # paused: the step waits for activate
            self._step_pending = True
            return
        if step:
            self._advance()
        self.tick_done()

    def _check_wait(self):
        p = self.pacing
        if self.active and p.check_wait(time.monotonic_ns()):
            self.log_throttled('warning', 'timeout', f'no command for sample t={self.sim.t:.4f} '
                               f'within {p.lockstep_timeout} s: holding u={p.u:g} '
                               f'({p.misses} misses)')
            self._advance()

    def _on_tick(self):
        if self.active and self.pacing.tick():
            self._advance()

    def diagnostic_values(self):
        severity, message = self.pacing.status()
        return {'ok': OK, 'warn': WARN, 'error': ERROR}[severity], message, (
            self.pacing.diagnostics())

    def write_stats(self):
        """Write the run's timing summary (`PlantPacing.timing`) to `stats_file`, if set."""
        v = self.params.values
        if v['stats_file']:
            self.pacing.write_timing(v['stats_file'], {
                'mode': v['mode'], 'rate_hz': v['rate'], 'reliable': v['reliable'],
                'qos_depth': v['qos_depth']})

    def destroy_node(self):
        if getattr(self, 'pacing', None) is not None:
            try:
                self.write_stats()
            except OSError as exc:
                self.get_logger().error(f'cannot write stats_file: {exc}')
        return super().destroy_node()


def main(argv=None):
    return main_for(lambda context: PlantNode(context=context),
                    'MEMS plant simulator node', argv)


if __name__ == '__main__':
    main()
