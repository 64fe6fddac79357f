"""The `controller` node: per-tick linearization, Riccati solve and voltage command.

Subscribes `state_estimate`; publishes `voltage_command` (name `voltage`, effort [V], stamp of
the measurement it answers), `setpoint` (desired state at that tick) and `/diagnostics`.
Methods: `hinf` (6.96–6.112) and `lqr` (ρ = ∞, the baseline) for the coupled MEMS;
`adaptive_fuzzy` (6.32–6.67) for the microactuator, which reads the flatness observer's
estimate (`x v q y_ddot e1_tilde`) and never the plant's ζ or r_e.

The node follows the plant's `clock`; its watchdog (`loop.watchdog`, both methods) answers each
tick with the safe command while no estimate comes for more than `watchdog_periods` periods
(`watchdog_late_periods` while the estimator's liveliness on `estimator_alive` is asserted; a
lapsed one with an overdue estimate at once, or a lease after the controller's own silence,
looked at again by a timer if no event comes: `ros.estimator_link`);
entering and leaving are announced on /diagnostics at once (level ERROR while safe, message
`safe state: ...`). A /clock that goes back (a restarted plant) resets the controller (stamp
gate, watchdog, warm starts, adaptive weights and reference). Estimates stamped more than
FUTURE_PERIODS periods after the latest /clock are rejected (`future`).

Runtime parameters (`ros2 param set /controller rho 8.0`) take effect at the next tick; a
value that cannot work is refused with the reason, e.g. ρ below ρ_min at the current
operating point (computed by bisection at that moment, and every `rho_min_period` seconds
off the hot path for /diagnostics: `loop.rho_min_worker`), every `rho_min_period` of
simulated time in lockstep (`diagnostics_clock`).

Lifecycle: configure builds the control law and its watchdog; a configured but inactive
controller (deactivated, or `autostart` false) answers every clock tick with the safe command
(`safe_mode`: 0, or the last command decaying), through the same saturation and slew limit,
and never runs the law; activate counts the estimate's age afresh (no safe entry for the
inactive time); cleanup drops the law (the next configure starts afresh).
"""
import copy
import time

import numpy as np
from sensor_msgs.msg import JointState

from mems_control.config import actuator_methods
from mems_control.config.controller import (DEFAULT_METHOD, check_method,
                                            controller_from_values, controller_specs,
                                            update_hinf)
from mems_control.loop.rho_min_worker import RhoMinWorker
from mems_control.loop.sim_period import SimPeriod
from mems_control.loop.watchdog import ENTERED, LEFT, Watchdog
from mems_control.ros import fast_io
from mems_control.ros.estimator_link import EstimatorLink
from mems_control.ros.loop_node import ERROR, LIVELINESS_LEASE_S, LoopNode, OK, WARN
from mems_control.ros.runtime import main_for
from mems_sim.models import MODELS


def watchdog_settings(v):
    return (v['watchdog_periods'], v['safe_mode'], v['safe_decay'],
            v['watchdog_late_periods'])


class ControllerNode(LoopNode):
    """ROS wrapper of `HInfController` (or the adaptive fuzzy law) and its `Watchdog`."""

    component = 'controller'

    def __init__(self, node_name='controller', **kwargs):
        super().__init__(node_name, **kwargs)
        self.ctrl = None
        self.method = check_method(self.model_name, self.override('method', DEFAULT_METHOD))
        self.adaptive = self.method == 'adaptive_fuzzy'
        self.rho_worker = None if self.adaptive else RhoMinWorker(
            lambda exc: self.log_throttled('warning', 'rho_min',
                                           f'rho_min evaluation failed: {exc}', 10.0))
        self.finish_init()

    def configure_node(self):
        v = self.declare_params(controller_specs(self.model_name, self.method), self._apply)
        self.watchdog = Watchdog(self.ctrl, *watchdog_settings(v),
                                 dead_wall_ns=int(LIVELINESS_LEASE_S * 1e9))
        self.state_names = MODELS[self.model_name].state_names
        estimate_names = actuator_methods.ESTIMATE_NAMES if self.adaptive else (
            self.state_names + self.ctrl.estimated)     # + estimated parameters, forces
        self.tick_time = 0.0
        self.pub_cmd = self.create_publisher(JointState, 'voltage_command', self.qos)
        self.pub_sp = self.create_publisher(JointState, 'setpoint', self.qos)
        # CDR bytes in and out on the loop topics (fast_io): no Python message objects
        self._write_cmd = fast_io.writer(('voltage',), 'effort')
        self._write_sp = fast_io.writer(self.state_names)
        self.bind_publish('_publish_cmd', self.pub_cmd)
        self.bind_publish('_publish_sp', self.pub_sp)
        self._read_est = fast_io.reader(estimate_names)
        self.create_subscription(JointState, 'state_estimate', self._on_estimate, self.qos,
                                 raw=fast_io.raw())
        self._alive = EstimatorLink(self)
        # a LOST link's waiting sample judged again a lease later if no event comes first
        self._recheck_timer = self.create_timer(LIVELINESS_LEASE_S + 1e-3, self._on_recheck)
        self._recheck_timer.cancel()
        self.follow_clock()
        sim_time = self.sim_time_periods(v)
        self._rho_period = None
        if self.rho_worker is not None and v['rho_min_period'] > 0:
            if sim_time:
                self._rho_period = SimPeriod(v['rho_min_period'])
            else:
                self.create_timer(v['rho_min_period'], lambda: self.rho_worker.submit(self.ctrl))
        self.start_diagnostics(v['diagnostics_period'], sim_time)
        if not self.adaptive:     # the first tick's cold paths (Schur start, LAPACK), on a copy
            copy.deepcopy(self.ctrl).compute(0.0, np.zeros(len(self.state_names)))
        self.announce_ready(f'{self.method} on state_estimate -> voltage_command')

    def release_objects(self):
        self.ctrl = self.watchdog = self._rho_period = self._recheck_timer = None

    def activate_node(self):
        self._after_watchdog(self.watchdog.resume())

    def _apply(self, v):
        if self.ctrl is None:
            self.ctrl = controller_from_values(self.model_name, v)
            return
        if self.adaptive:
            actuator_methods.update_controller(self.ctrl, v)
        else:
            self._update_hinf(v)
        self.watchdog.configure(*watchdog_settings(v))

    def _update_hinf(self, v):
        update_hinf(self.ctrl, self.model_name, self.params.values, v)

    def _on_estimate(self, msg):
        if not self.active:
            return
        last = self.watchdog.last_estimate_ns
        sample = self.gated_sample('state_estimate', self._read_est, msg,
                                   -1 if last is None else last)
        if sample is not None:
            self._estimate(*sample)

    def on_restart_sample(self, t_ns, x_hat):
        self._estimate(t_ns, x_hat)

    def _estimate(self, t_ns, x_hat):
        answer, change = self.watchdog.estimate(t_ns, time.monotonic_ns())
        if answer:
            t0 = time.perf_counter()
            u = self.ctrl.compute(t_ns * 1e-9, x_hat)
            self.watchdog.commanded(t_ns, u)
            self.last_stamp_ns = t_ns
            self._publish_cmd(self._write_cmd(t_ns, (u,)))
            self.tick_time = time.perf_counter() - t0
            self._publish_sp(self._write_sp(t_ns, self.ctrl.last_setpoint))
            if self.period_ns and not self.adaptive:   # the next tick's setpoint, in the gap
                self.ctrl.prepare((t_ns + self.period_ns) * 1e-9)
            self.tick_done()
            if self.rho_worker is not None:
                if self._rho_period is not None and self._rho_period.due(t_ns):
                    self.rho_worker.submit(self.ctrl)
                self.rho_worker.tick_gap()
        self._after_watchdog(change)

    def on_clock(self, t_ns):
        u, change = self.watchdog.clock(t_ns, self.period_ns, time.monotonic_ns())
        if u is not None:
            self.last_stamp_ns = t_ns
            self._publish_cmd(self._write_cmd(t_ns, (u,)))
        self._after_watchdog(change)

    def on_link(self, state):
        """Take what is known of the estimator now (`EstimatorLink`): dead goes safe at once."""
        if self.watchdog is None:
            return
        if not self.active:
            self.watchdog.state = state
            return
        u, change = self.watchdog.link(state, time.monotonic_ns())
        if u is not None:
            self.last_stamp_ns = self.watchdog.answered_ns
            self._publish_cmd(self._write_cmd(self.last_stamp_ns, (u,)))
        self._after_watchdog(change)

    def _on_recheck(self):
        if self._recheck_timer is None:      # released (cleanup) while this call was queued
            return
        self._recheck_timer.cancel()
        if self.active and self.watchdog.recheck_due():
            self.on_link(self.watchdog.state)     # judged again, as if the event came now

    def on_clock_inactive(self, t_ns):
        """Inactive (deactivated, or configured without autostart): the safe command."""
        u = self.watchdog.safe_command(t_ns)
        if u is not None:
            self.last_stamp_ns = t_ns
            self._publish_cmd(self._write_cmd(t_ns, (u,)))

    def on_clock_reset(self, t_ns):
        super().on_clock_reset(t_ns)
        self.ctrl.reset()
        self._after_watchdog(self.watchdog.reset())

    def _after_watchdog(self, change):
        """After a watchdog event: arm the recheck when due, announce the change."""
        if self.watchdog.recheck_due() and self._recheck_timer.is_canceled():
            self._recheck_timer.reset()
        self._announce(change)

    def _announce(self, change):
        """Announce a safe state entered or left: /diagnostics at once, a log line.

        At most one log line a second each way.
        """
        if change == ENTERED:
            self.log_throttled('warning', 'safe', self._safe_message(), 1.0)
        elif change == LEFT:
            self.log_throttled('info', 'unsafe', 'estimates resumed: safe state left', 1.0)
        else:
            return
        self.publish_diagnostics()

    def _safe_message(self):
        return (f'safe state: no estimate for '
                f'{self.clock_age_periods(self.watchdog.last_estimate_ns):.0f} periods, '
                f'estimator {self.watchdog.state}, {self.watchdog.mode} command')

    def diagnostic_values(self):
        wd = self.watchdog
        values = dict(self.ctrl.diagnostics())
        values.update({'tick_time_us': self.tick_time * 1e6, 'safe_state': wd.safe,
                       'safe_entries': wd.entries,
                       'estimate_age_periods': self.clock_age_periods(wd.last_estimate_ns),
                       'superseded_estimates': wd.superseded, 'estimator_link': wd.state,
                       'safe_entries_lost': wd.dead_entries,
                       'max_estimate_age_periods': wd.max_age_periods,
                       'late_ticks': wd.late_ticks, 'silent_gaps': wd.silent_gaps})
        level = OK
        if not self.adaptive:
            values.update({'rho': self.ctrl.rho, 'rho_min': self.rho_worker.rho_min,
                           'hamiltonian_rho_min': self.rho_worker.hamiltonian_rho_min})
            level = WARN if self.ctrl.infeasible_ticks else OK
        if wd.safe:
            return ERROR, self._safe_message(), values
        return level, 'running', values


def main(argv=None):
    return main_for(lambda context: ControllerNode(context=context),
                    'MEMS controller node', argv)


if __name__ == '__main__':
    main()
