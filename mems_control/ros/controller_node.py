"""The `controller` node: per-tick linearization, Riccati solve and voltage command (§5).

Subscribes `state_estimate`; publishes `voltage_command` (name `voltage`, effort [V], stamp of
the measurement it answers), `setpoint` (desired state at that tick) and `/diagnostics`.
Methods: `hinf` (6.96–6.112) and `lqr` (ρ = ∞, the baseline) for the coupled MEMS;
`adaptive_fuzzy` (6.32–6.67) for the microactuator, which reads the flatness observer's
estimate (`x v q y_ddot e1_tilde`) and never the plant's ζ or r_e.

Watchdog (both methods): the node follows the plant's /clock. When an estimate has been
accepted before and the latest /clock is more than `watchdog_periods` periods after it, the
controller is in the *safe state*: on every /clock tick it publishes the safe command stamped
with that tick (so the plant takes it, and in lockstep it answers the sample): 0
(`safe_mode: zero`) or the last command from an estimate decayed as u·exp(−(t − t_last)/τ),
t_last that estimate's stamp, τ = `safe_decay` (`hold`), through the controller's saturation
and slew limit. Entering and leaving are announced on /diagnostics at once (level ERROR while
safe, message `safe state: ...`). The next estimate ends it; one stamped with a sample a safe
command has answered already gives no command (counted `superseded_estimates`), later ones
are processed normally. A /clock that goes back (a restarted plant) resets the controller
(stamp gate, watchdog, warm starts, adaptive weights and reference). Estimates stamped more
than FUTURE_PERIODS (10) periods after the latest /clock are rejected (`future`).

Runtime parameters (`ros2 param set /controller rho 8.0`) take effect at the next tick; a
value that cannot work is refused with the reason, e.g. ρ below ρ_min at the current
operating point (computed by bisection at that moment, and every `rho_min_period` seconds
off the hot path for /diagnostics).
"""
import copy
import math
import queue
import sys
import threading
import time

import numpy as np
from sensor_msgs.msg import JointState

from mems_control.config.controller import (DEFAULT_METHOD, check_method,
                                            controller_from_values, controller_specs,
                                            reference_from_values)
from mems_control.config import actuator_methods
from mems_control.config.models import model_from_values
from mems_control.numerics.controllers.command_guard import safe_value
from mems_control.numerics.setpoints import FlatSetpoint
from mems_control.numerics.weights import weight_matrix
from mems_control.ros import fast_io
from mems_control.ros.loop_node import ERROR, LoopNode, OK, WARN
from mems_control.ros.runtime import main_for
from mems_sim.models import MODELS

PACE_WAIT = 0.05   # s: the ρ_min worker's longest wait for a tick


class ControllerNode(LoopNode):
    """ROS wrapper of `HInfController`."""

    component = 'controller'

    def __init__(self, node_name='controller', **kwargs):
        super().__init__(node_name, **kwargs)
        self.ctrl = None
        self.rho_min_value = math.nan
        self.hamiltonian_rho_min = math.nan
        self.method = check_method(self.model_name, self.override('method', DEFAULT_METHOD))
        self.adaptive = self.method == 'adaptive_fuzzy'
        v = self.declare_params(controller_specs(self.model_name, self.method), self._apply)
        self.state_names = MODELS[self.model_name].state_names
        estimate_names = actuator_methods.ESTIMATE_NAMES if self.adaptive else self.state_names
        self.tick_time = 0.0
        self.last_estimate_ns = None  # stamp of the last accepted estimate
        self.safe = False
        self.safe_entries = 0
        self.superseded_estimates = 0
        self._u_law = 0.0             # the last command computed from an estimate
        self._tick_gap = None         # set after each command (the ρ_min worker's pace)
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
        self.follow_clock()
        if not self.adaptive and v['rho_min_period'] > 0:
            self.create_timer(v['rho_min_period'], self._update_rho_min)
        self.start_diagnostics(v['diagnostics_period'])
        if not self.adaptive:     # the first tick's cold paths (Schur start, LAPACK), on a copy
            copy.deepcopy(self.ctrl).compute(0.0, np.zeros(len(self.state_names)))
        self.announce_ready(f'{self.method} on state_estimate -> voltage_command')

    def _apply(self, v):
        if self.ctrl is None:
            self.ctrl = controller_from_values(self.model_name, v)
            return
        if self.adaptive:
            actuator_methods.update_controller(self.ctrl, v)
            return
        model = model_from_values(self.model_name, v)
        setpoint = FlatSetpoint(model, reference_from_values(v))
        Q = weight_matrix('Q', v['Q'], model.n)
        if v['method'] == 'hinf' and self.ctrl.last_x is not None:
            bound = self.ctrl.rho_min(Q=Q, r=v['r'])
            if not v['rho'] > bound.rho_min:
                raise ValueError(f'rho={v["rho"]} is below rho_min={bound.rho_min:.4g} at the '
                                 'current operating point: (6.111) has no positive '
                                 'semi-definite stabilizing solution')
        c = self.ctrl
        c.model, c.setpoint, c.Q, c.r, c.rho = model, setpoint, Q, v['r'], v['rho']
        c.set_method(v['method'])
        c.feedforward, c.u_max, c.ff_gate = v['feedforward'], v['u_max'], v['ff_gate']
        c.slew.rate = v['slew_rate']

    def _on_estimate(self, msg):
        sample = self.gated_sample('state_estimate', self._read_est, msg,
                                   -1 if self.last_estimate_ns is None else self.last_estimate_ns)
        if sample is not None:
            self._estimate(*sample)

    def on_restart_sample(self, t_ns, x_hat):
        self._estimate(t_ns, x_hat)

    def _estimate(self, t_ns, x_hat):
        self.last_estimate_ns = t_ns
        if t_ns <= self.last_stamp_ns:      # a safe command answered this sample already
            self.superseded_estimates += 1
        else:
            t0 = time.perf_counter()
            u = self._u_law = self.ctrl.compute(t_ns * 1e-9, x_hat)
            self.last_stamp_ns = t_ns
            self._publish_cmd(self._write_cmd(t_ns, (u,)))
            self.tick_time = time.perf_counter() - t0
            self._publish_sp(self._write_sp(t_ns, self.ctrl.last_setpoint))
            if self.period_ns and not self.adaptive:   # the next tick's setpoint, in the gap
                self.ctrl.setpoint.prepare((t_ns + self.period_ns) * 1e-9)
            self.tick_done()
            if self._tick_gap is not None:      # a ρ_min worker waits for this gap
                self._tick_gap.set()
        if self.safe:
            self._set_safe(False)

    # -- watchdog ---------------------------------------------------------------------------
    def on_clock(self, t_ns):
        v = self.params.values
        n = v['watchdog_periods']
        stale = (n > 0 and self.last_estimate_ns is not None and self.period_ns is not None
                 and t_ns - self.last_estimate_ns > n * self.period_ns)
        if not stale:
            if self.safe:                   # the watchdog was relaxed or turned off
                self._set_safe(False)
            return
        entering = not self.safe
        self.safe = True
        if t_ns > self.last_stamp_ns:
            t = t_ns * 1e-9
            u = self.ctrl.external_command(t, safe_value(
                v['safe_mode'], self._u_law, t, self.last_estimate_ns * 1e-9, v['safe_decay']))
            self.last_stamp_ns = t_ns
            self._publish_cmd(self._write_cmd(t_ns, (u,)))
        if entering:
            self._set_safe(True)

    def _set_safe(self, safe):
        """Enter or leave the safe state: /diagnostics at once, a log line (at most one a
        second each way)."""
        self.safe = safe
        if safe:
            self.safe_entries += 1
            self.log_throttled('warning', 'safe', self._safe_message(), 1.0)
        else:
            self.log_throttled('info', 'unsafe', 'estimates resumed: safe state left', 1.0)
        self.publish_diagnostics()

    def _safe_message(self):
        return (f'safe state: no estimate for '
                f'{self.clock_age_periods(self.last_estimate_ns):.0f} periods, '
                f'{self.params.values["safe_mode"]} command')

    def on_clock_reset(self, t_ns):
        super().on_clock_reset(t_ns)
        self.ctrl.reset()
        self.last_estimate_ns = None
        self._u_law = 0.0
        if self.safe:
            self._set_safe(False)

    def _update_rho_min(self):
        """Hand a ρ_min bisection (~30 per-tick solves and Hamiltonian tests, the final bracket
        by scipy: ~10 ms, 1/3 of the plain scipy bisection) at the last operating point to a
        worker thread, which runs one solve per tick, in the gap after the command
        (`_pace`), so that it does not hold the GIL while a tick is due; the result lands in
        the diagnostics when done. (A ρ change is still checked synchronously in `_apply`.)"""
        ctrl = self.ctrl
        if ctrl.last_x is None:
            return
        worker = getattr(self, '_rho_worker', None)
        if worker is None:
            # the tick thread waits at most this long for the GIL the worker holds
            if sys.getswitchinterval() > 5e-4:
                sys.setswitchinterval(5e-4)
            self._rho_jobs = queue.Queue(maxsize=1)
            self._tick_gap = threading.Event()
            worker = self._rho_worker = threading.Thread(target=self._rho_min_worker,
                                                         name='rho_min', daemon=True)
            worker.start()
        try:
            self._rho_jobs.put_nowait((ctrl, ctrl.last_x.copy(), ctrl.Q, ctrl.r))
        except queue.Full:            # the last one is still running: skip this period
            pass

    def _pace(self):
        """The worker's wait before each solve: until the next command has gone out (at most
        PACE_WAIT s, so that a paused loop does not stall it)."""
        self._tick_gap.clear()
        self._tick_gap.wait(PACE_WAIT)

    def _rho_min_worker(self):
        """One long-lived thread (no thread per evaluation: no allocator churn)."""
        while True:
            ctrl, x, Q, r = self._rho_jobs.get()
            try:
                bound = ctrl.rho_min(x, Q, r, pace=self._pace)
                self.rho_min_value = bound.rho_min
                self.hamiltonian_rho_min = bound.hamiltonian_rho_min
            except Exception as exc:  # never let the worker die silently
                self.log_throttled('warning', 'rho_min', f'rho_min evaluation failed: {exc}',
                                   10.0)

    def diagnostic_values(self):
        values = dict(self.ctrl.diagnostics())
        age = self.clock_age_periods(self.last_estimate_ns)
        values.update({'tick_time_us': self.tick_time * 1e6, 'safe_state': self.safe,
                       'safe_entries': self.safe_entries, 'estimate_age_periods': age,
                       'superseded_estimates': self.superseded_estimates})
        level = OK
        if not self.adaptive:
            values.update({'rho': self.ctrl.rho, 'rho_min': self.rho_min_value,
                           'hamiltonian_rho_min': self.hamiltonian_rho_min})
            level = WARN if self.ctrl.infeasible_ticks else OK
        if self.safe:
            return ERROR, self._safe_message(), values
        return level, 'running', values


def main(argv=None):
    return main_for(lambda context: ControllerNode(context=context),
                    'MEMS controller node', argv)


if __name__ == '__main__':
    main()
