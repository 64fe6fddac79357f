"""The `plant` node: simulates a MEMS and publishes sparse, noisy measurements (DESIGN.md §5).

Publishes `measurement` (the measured subset), `true_state` (ground truth, for evaluation),
`/clock` (simulated time) and `/diagnostics`; subscribes `voltage_command`.

Sample k: the measurement (unless dropped), true_state, then /clock, all stamped t_k.

Modes: `lockstep` publishes sample k, waits for the command whose stamp equals sample k's,
then steps (after `lockstep_timeout` wall seconds it holds the last command, counts a miss and
steps anyway; a watch timer every eighth of the timeout checks the wait: a one-shot timer
cancelled and reset every sample cost ~30 µs a step in the EventsExecutor). It waits for
every sample, dropped or not: the estimator answers a dropped one with a prediction (its
/clock is the cue), as `closed_loop.run_loop` steps the estimator with y = None.
`realtime` steps on a wall timer at `rate` Hz with the latest command.

Either way the last valid command is held while none comes; more than `hold_warn_periods`
samples without one is reported (`holding`, level WARN, /diagnostics at once on the change).
"""
import json
import os
import resource
import time

import numpy as np
from rclpy.task import Future
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from mems_control.config.plant import plant_model, plant_params, simulator_from_values
from mems_control.loop.latency import LatencyStats
from mems_control.loop.rejection import InputRejected
from mems_control.ros import fast_io
from mems_control.ros.loop_node import ERROR, LoopNode, OK, WARN
from mems_control.ros.runtime import main_for

COMMAND_NAMES = ('voltage',)


class PlantNode(LoopNode):
    """ROS wrapper of `PlantSimulator`."""

    component = 'plant'

    def __init__(self, node_name='plant', **kwargs):
        super().__init__(node_name, **kwargs)
        self.sim = None
        v = self.declare_params(plant_params(self.model_name), self._apply)
        qos = self.qos
        self.pub_meas = self.create_publisher(JointState, 'measurement', qos)
        self.pub_true = self.create_publisher(JointState, 'true_state', qos)
        self.pub_clock = self.create_publisher(Clock, '/clock', 10)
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
        self.u = 0.0                  # held command
        self.waiting_ns = None        # lockstep: stamp whose answer we wait for
        self.answered_ns = -1         # newest sample stamp a command answered
        self.misses = 0
        self.command_k = 0            # sample index when the last command was accepted
        self.holding = False
        self.started = False
        self.finish_reason = None
        self.finished_future = Future()   # its result: the finish reason
        self._start_at = None
        self.lockstep = v['mode'] == 'lockstep'
        self._wait_timer = None
        self._tick_timer = None
        # timing: wall time each measurement was published, sense→actuate latency histogram
        self.latency = LatencyStats()
        self._sent_wall = {}          # stamp -> monotonic ns of its measurement's publication
        self.ticks = 0                # realtime timer ticks after sample 0
        self.wall_start_ns = None     # monotonic ns of sample 0
        self.wall_last_ns = None      # monotonic ns of the last sample published
        self._wait_since_ns = None    # lockstep: monotonic ns when the wait for a command began
        if self.lockstep:
            self._wait_timer = self._create_wait_timer(v['lockstep_timeout'])
        self.start_diagnostics(v['diagnostics_period'])
        if v['autostart']:
            self._start_timer = self.create_timer(0.02, self._try_autostart)
        self.announce_ready(f'{self.model_name}, {v["mode"]}')

    # -- parameters -------------------------------------------------------------------------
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
            self.destroy_timer(self._wait_timer)
            self._wait_timer = self._create_wait_timer(v['lockstep_timeout'])

    def _create_wait_timer(self, timeout):
        """The lockstep watch: every timeout/8 (at least 1 ms) it checks the wait."""
        return self.create_timer(max(timeout / 8.0, 1e-3), self._check_wait)

    # -- loop -------------------------------------------------------------------------------
    def loop_connected(self):
        return (self.pub_meas.get_subscription_count() > 0
                and self.sub_cmd.get_publisher_count() > 0)

    def _try_autostart(self):
        now = self.get_clock().now().nanoseconds
        if not self.loop_connected():
            self._start_at = None
            return
        if self._start_at is None:
            self._start_at = now + int(self.params.values['start_delay'] * 1e9)
        if now >= self._start_at:
            self.destroy_timer(self._start_timer)
            self.start()

    def start(self):
        """Publish sample 0 (lockstep) or start the wall timer (realtime)."""
        if self.started:
            return
        self.started = True
        self._publish_sample()
        if not self.lockstep:
            self._tick_timer = self.create_timer(1.0 / self.params.values['rate'],
                                                 self._on_tick)

    def _publish_sample(self):
        """Publish (unless dropped) the measurement, true_state and /clock at t_k; lockstep:
        wait for the command that answers t_k, dropped or not."""
        sim = self.sim
        t_ns = sim.t_ns
        y = sim.measure()
        now = time.monotonic_ns()
        if self.wall_start_ns is None:
            self.wall_start_ns = now
        self.wall_last_ns = now
        if y is not None:             # the measurement first: it starts the loop's latency
            self._publish_meas(self._write_meas(t_ns, y))
            sent = self._sent_wall
            sent[t_ns] = now
            if len(sent) > 64:
                del sent[next(iter(sent))]
        self._publish_true(self._write_true(t_ns, sim.x))
        self._publish_clock(self._write_clock(t_ns))
        if self.lockstep:
            self.waiting_ns = t_ns
            self._wait_since_ns = now

    def _advance(self):
        """Step the simulator with the held command, then publish the next sample."""
        if self._step():
            self._publish_sample()

    def _step(self):
        """One simulator step with the held command; False once the run has finished."""
        duration = self.params.values['duration']
        reason = self.sim.step(self.u)
        if reason:
            self._finish(reason)
            return False
        if duration > 0 and self.sim.t >= duration - 1e-12:
            self._finish('duration')
            return False
        self._set_holding(self.sim.k - self.command_k > self.params.values['hold_warn_periods'])
        return True

    def _set_holding(self, holding):
        if holding == self.holding:
            return
        self.holding = holding
        if holding:
            self.log_throttled('warning', 'holding', f'holding u={self.u:g}: no command for '
                               f'{self.sim.k - self.command_k} samples', 1.0)
        else:
            self.log_throttled('info', 'resumed', 'commands resumed', 1.0)
        self.publish_diagnostics()

    def _finish(self, reason):
        self.finish_reason = reason
        self.finished = True
        if not self.finished_future.done():
            self.finished_future.set_result(reason)
        if self._wait_timer is not None:
            self._wait_timer.cancel()
        if self._tick_timer is not None:
            self._tick_timer.cancel()
        if reason in ('contact', 'non_finite'):
            self.get_logger().error(f'simulation stopped at t={self.sim.t:.4f}: {reason}'
                                    + (' (plate contact, x reached 1)' if reason == 'contact'
                                       else ' (state became non-finite)'))
        else:
            self.get_logger().info(f'simulation finished at t={self.sim.t:.4f}')
        self.publish_diagnostics()

    def _on_command(self, msg):
        try:
            stamp, u = self._read_cmd(msg)
            self.check_stamp(stamp)
            if stamp > self.sim.t_ns:
                raise InputRejected('future', f'stamp {stamp} ahead of sample {self.sim.t_ns}')
        except InputRejected as exc:
            self.rejections.reject('voltage_command', exc)
            return
        sent = self._sent_wall.pop(stamp, None)
        if sent is not None:
            self.latency.add(time.monotonic_ns() - sent)
        self.u = float(u[0])
        self.last_stamp_ns = stamp
        self.answered_ns = stamp
        self.command_k = self.sim.k
        self._set_holding(False)
        if self.finished or not self.started:
            return
        if self.lockstep and self.waiting_ns == stamp:
            self.waiting_ns = None
            self._advance()
        self.tick_done()

    def _check_wait(self):
        if (self.finished or self.waiting_ns is None
                or time.monotonic_ns() - self._wait_since_ns
                < self.params.values['lockstep_timeout'] * 1e9):
            return
        self.misses += 1
        self.log_throttled('warning', 'timeout', f'no command for sample t={self.sim.t:.4f} '
                           f'within {self.params.values["lockstep_timeout"]} s: holding '
                           f'u={self.u:g} ({self.misses} misses)')
        self.waiting_ns = None
        self._advance()

    def _on_tick(self):
        if self.finished:
            return
        self.ticks += 1
        if self.answered_ns < self.sim.t_ns:
            self.misses += 1          # the last sample was not answered before this tick
        self._advance()

    def diagnostic_values(self):
        sim = self.sim
        message = 'running' if self.started and not self.finished else (
            self.finish_reason or 'waiting for the loop to connect')
        level = ERROR if self.finish_reason in ('contact', 'non_finite') else OK
        if self.holding and level == OK:
            level = WARN
            message = (f'holding: no command for {sim.k - self.command_k} samples, '
                       f'u={self.u:g} held')
        lat = self.latency
        return level, message, {'t': sim.t, 'samples': sim.k, 'u': self.u,
                                'command_misses': self.misses, 'holding': self.holding,
                                'contact': self.finish_reason == 'contact',
                                'latency_p50_us': lat.percentile_us(50),
                                'latency_p99_us': lat.percentile_us(99),
                                'latency_max_us': lat.max_ns / 1000.0,
                                'answered': lat.count}

    def timing_summary(self):
        """Rate, ticks answered in time and sense→actuate latency, as a JSON-able dict."""
        v = self.params.values
        wall = None
        if self.wall_start_ns is not None and self.wall_last_ns > self.wall_start_ns:
            wall = (self.wall_last_ns - self.wall_start_ns) * 1e-9
        samples = self.sim.k
        in_time = None
        if not self.lockstep and self.ticks:
            in_time = 1.0 - self.misses / self.ticks
        usage = resource.getrusage(resource.RUSAGE_SELF)
        return {
            'mode': v['mode'], 'rate_hz': v['rate'], 'reliable': v['reliable'],
            'qos_depth': v['qos_depth'], 'samples': samples, 'ticks': self.ticks,
            'command_misses': self.misses, 'in_time_fraction': in_time,
            'wall_time_s': wall,
            'achieved_rate_hz': samples / wall if wall else None,
            'latency': self.latency.summary(),
            'cpu_s': usage.ru_utime + usage.ru_stime, 'max_rss_kb': usage.ru_maxrss,
            'finish_reason': self.finish_reason,
        }

    def write_stats(self, path=None):
        path = path or self.params.values['stats_file']
        if not path:
            return
        tmp = f'{path}.tmp{os.getpid()}'
        with open(tmp, 'w', encoding='utf-8') as fh:
            json.dump(self.timing_summary(), fh, indent=2)
        os.replace(tmp, path)

    def destroy_node(self):
        if getattr(self, 'sim', None) is not None and getattr(self, 'params', None) is not None:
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
