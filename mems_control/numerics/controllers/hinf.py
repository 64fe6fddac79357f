"""Nonlinear H-infinity tracking control of the Van der Pol–Duffing MEMS (6.96–6.112).

At every tick the model is linearized at the current estimate and the last applied input,
(x*, u*) = (x̂(t), u(t − Ts)) (6.96–6.97): A = ∂f/∂x at x̂ (6.87), B = g(τ) (6.88). The
Riccati equation (6.111) AᵀP + PA + Q − P((2/r)BBᵀ − (1/ρ²)LLᵀ)P = 0 (L = I) is solved and
the feedback u = −(1/r)BᵀP(x̂ − x_d) (6.112) applied. (6.102–6.103 write the same equation
with other constants; (6.111) is used throughout.)

Beyond the chapter (each a parameter):
- flatness feed-forward u_d from (6.127): the chapter's law has none, and without it a moving
  reference leaves a large error, since e = 0 is not an equilibrium of (6.95) otherwise;
- in carrier mode B = [0,0,0,cos ντ]ᵀ vanishes twice a period, where (6.111) has no
  stabilizing solution (A is unstable): the last valid P is kept, the tick counted infeasible,
  and the feed-forward u_d/cos(ντ) is gated to zero where |cos ντ| < `ff_gate`;
- saturation at ±`u_max`, then the slew-rate limit |u_k − u_{k−1}| ≤ `slew_rate`·Ts
  (`command_guard.SlewRateLimit`; 0, the default, is off);
- method 'lqr' is the same law with ρ = ∞ (no disturbance term), the baseline;
- `estimated`: names of extra entries of the estimate (model parameters, model-error forces,
  `numerics.estimators.augmented`) taken into the model at every tick: its linearization, the
  flat setpoint (6.126) and the feed-forward (6.127) are then those of the estimated model.
"""
import math
import time

import numpy as np

from mems_control.numerics.controllers.command_guard import SlewRateLimit
from mems_control.numerics.estimators.augmented import check_extra, model_of_estimate
from mems_control.numerics.riccati.per_tick import PerTickRiccatiSolver
from mems_control.numerics.riccati.rho_min import rho_min
from mems_control.numerics.weights import weight_matrix

METHODS = ('hinf', 'lqr')


class HInfController:
    """Per-tick linearization + Riccati solve + (6.112) feedback (+ optional feed-forward)."""

    def __init__(self, model, setpoint, Q=None, r=0.01, rho=6.0, method='hinf',
                 feedforward=True, u_max=50.0, ff_gate=0.2, solver=None, slew_rate=0.0,
                 estimated=()):
        self.model = model
        self.estimated = check_extra(model, estimated)
        self.setpoint = setpoint
        # trust_fast_infeasible: an infeasibility the fast path proved is not re-checked by
        # scipy (same verdicts, ~0.4 ms instead of ~2.3 ms on the carrier zeros).
        self.solver = solver or PerTickRiccatiSolver(trust_fast_infeasible=True)
        self.method = None
        self.set_method(method)
        self.Q = weight_matrix('Q', np.ones(model.n) if Q is None else Q, model.n)
        self.r = self._positive('r', r)
        self.rho = self._positive('rho', rho)
        self.feedforward = bool(feedforward)
        self.u_max = self._positive('u_max', u_max)
        self.ff_gate = float(ff_gate)
        self.slew = SlewRateLimit(slew_rate)
        self.reset()
        self.last_setpoint = np.zeros(model.n)
        self.last_solution = None
        self.ticks = 0
        self.infeasible_ticks = 0
        self.saturated_ticks = 0
        self.solve_time = 0.0

    def reset(self):
        """Go back to the initial state (a restarted plant).

        No last valid P, no warm start, no previous command; counters and parameters are kept.
        """
        self.P = None                 # last valid Riccati solution
        self.last_model = self.model  # the model of the last tick (the estimated one)
        self.u_prev = 0.0
        self.last_x = None
        self.solver.reset(clear_last_valid=True)
        self.slew.reset()

    @staticmethod
    def _positive(name, value):
        v = float(value)
        if not (math.isfinite(v) and v > 0.0):
            raise ValueError(f'{name} must be a finite number > 0, got {value!r}')
        return v

    def set_method(self, method):
        if method not in METHODS:
            raise ValueError(f'method must be one of {METHODS}, got {method!r}')
        self.method = method

    @property
    def effective_rho(self):
        return math.inf if self.method == 'lqr' else self.rho

    def rho_min(self, x_hat=None, Q=None, r=None, pace=None):
        """ρ_min at an operating point (default: the last tick's estimate), by bisection.

        B is taken at the carrier's peak (|cos ντ| = 1): between the zeros of the carrier that
        is the bound a ρ must clear to be feasible at all. Bisected with the per-tick solver,
        the final bracket verified with scipy (`riccati.rho_min.rho_min` with `fast=True`);
        `pace` is called before each solve.
        """
        if x_hat is None:
            x_hat = self.last_x if self.last_x is not None else np.zeros(self.model.n)
        A = (self.last_model if self.estimated else self.model).jacobian(x_hat)
        B = self.model.input_matrix(0.0) / self.model.input_gain(0.0)
        return rho_min(A, B, self.Q if Q is None else Q, self.r if r is None else r,
                       fast=True, pace=pace)

    def prepare(self, t):
        """Do the setpoint's work for time t ahead (`FlatSetpoint.prepare`)."""
        self.setpoint.prepare(t, nominal=not self.estimated)

    def compute(self, t, x_hat):
        """Command u at time t from the estimate x̂ (6.112), saturated."""
        x_hat = np.asarray(x_hat, dtype=float)
        model = self.model
        if self.estimated:
            n = model.n
            model, d2, d4 = model_of_estimate(model, self.estimated, x_hat[n:])
            x_hat = x_hat[:n]
            x_d, ff = self.setpoint.at(t, model, d2, d4)
        else:
            x_d, ff = self.setpoint.at(t)
        self.last_setpoint = x_d
        self.last_model = model
        A = model.jacobian(x_hat)
        B = model.input_matrix(t)
        self.last_x = x_hat
        t0 = time.perf_counter()
        sol = self.solver.solve(A, B, self.Q, self.r, self.effective_rho)
        self.solve_time = time.perf_counter() - t0
        self.last_solution = sol
        self.ticks += 1
        if sol.ok:
            self.P = sol.P
        else:
            self.infeasible_ticks += 1
        u = 0.0
        if self.P is not None:
            u = -float(B[:, 0] @ self.P @ (x_hat - x_d)) / self.r
        if self.feedforward:
            b = model.input_gain(t)
            if abs(b) >= self.ff_gate:
                u += ff / b
        if not math.isfinite(u):
            u = self.u_prev       # never emit a non-finite command
        if abs(u) > self.u_max:
            self.saturated_ticks += 1
            u = math.copysign(self.u_max, u)
        u = self.slew.limit(t, u, -self.u_max, self.u_max)
        self.u_prev = u
        return u

    def external_command(self, t, u):
        """Apply a command the law did not compute (the node's safe state); return it limited.

        It goes through the same saturation and slew limit and is recorded as the last applied. The
        Riccati warm start is dropped: the next solve starts cold at wherever the estimate is by
        then.
        """
        u = self.slew.limit(t, min(max(float(u), -self.u_max), self.u_max), -self.u_max,
                            self.u_max)
        self.u_prev = u
        self.solver.reset()
        return u

    def diagnostics(self):
        sol = self.last_solution
        return {
            'method': self.method,
            'ticks': self.ticks,
            'infeasible_ticks': self.infeasible_ticks,
            'saturated_ticks': self.saturated_ticks,
            'slew_limited': self.slew.limited,
            'solve_time_us': self.solve_time * 1e6,
            'residual': float('nan') if sol is None else sol.residual,
            'solver': '' if sol is None else sol.method,
            'fallbacks': getattr(self.solver, 'fallbacks', 0),
        }
