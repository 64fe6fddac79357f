"""ROS-free closed loop of the microactuator: plant → FlatnessObserver → AdaptiveFuzzyController.

`run_staircase` runs built objects over a staircase and returns per-step steady RMS tracking
error (second half of each step), overshoot, max |u|, contact flag and the RMS estimation
error of v (and q); `linearized_closed_loop` is the design tool of the default gains. The
configuration (defaults, the acceptance grid's cases) is `mems_control.config.actuator_cases`.
"""
import time

import numpy as np

from mems_control.loop.closed_loop import run_loop
from mems_control.loop.metrics import staircase_from_values
from mems_control.loop.metrics import step_metrics as metrics_step_metrics
from mems_control.numerics.controllers.adaptive_fuzzy import _solve_p2
from mems_control.numerics.controllers.fuzzy import TSFuzzyBasis
from mems_control.numerics.estimators.flatness_observer import (A_CHAIN, B_CHAIN, C_CHAIN,
                                                                feedback_gain, observer_gain)
from mems_control.numerics.weights import weight_matrix
from mems_sim.models.microactuator import Microactuator


def step_metrics(out, levels, step_time, y0=0.0):
    """Return the per-step metrics of a run over a uniform staircase (`metrics.step_metrics`).

    Steady RMS of x − y_d over the second half of each step, relative overshoot
    max(sign(Δ)(x − level))/|Δ| (≥ 0) over the step, absolute overshoot.
    """
    spec = staircase_from_values({'staircase.levels': list(levels),
                                  'staircase.step_time': step_time, 'staircase.y0': y0})
    if spec is None:        # a single level: one step over [0, step_time)
        spec = {'times': [0.0], 'levels': [float(levels[0])], 'end': float(step_time),
                'y0': float(y0)}
    return metrics_step_metrics(out['t'], out['x'][:, 0], out['x_d'][:, 0], spec)


def run_staircase(sim, obs, ctl, steps, levels, step_time, y0=0.0):
    """Run `steps` ticks of the loop over the staircase `levels` (each held `step_time`).

    Returns the metrics dict described in the module docstring, the arrays as `out`.
    """
    wall = time.perf_counter()
    out = run_loop(sim, obs, ctl, steps)
    wall = time.perf_counter() - wall
    x, xh = out['x'], out['x_hat']
    ev = x[:, 1] - xh[:, 1]
    eq = x[:, 2] - xh[:, 2]
    half = out['t'] >= 0.5 * step_time          # after the first step's transient
    steady = (out['t'] % step_time) >= 0.5 * step_time     # second halves of the steps
    per_step = step_metrics(out, levels, step_time, y0)
    return {
        'levels': list(levels), 'step_time': step_time,
        'contact': out['stop'] == 'contact', 'stop': out['stop'],
        'ticks': int(len(out['t'])),
        'steps': per_step,
        'steady_rms': [s['steady_rms'] for s in per_step],
        'overshoot': [s['overshoot'] for s in per_step],
        'max_overshoot': max(s['overshoot'] for s in per_step),
        'max_abs_u': float(np.nanmax(np.abs(out['u']))),
        'rms_v_est': float(np.sqrt(np.mean(ev * ev))),
        'rms_v_est_after_first_half': float(np.sqrt(np.mean(ev[half] ** 2))) if half.any()
        else float('nan'),
        'rms_v_est_steady': float(np.sqrt(np.mean(ev[steady] ** 2))) if steady.any()
        else float('nan'),
        'rms_q_est': float(np.sqrt(np.mean(eq * eq))),
        'rms_q_est_steady': float(np.sqrt(np.mean(eq[steady] ** 2))) if steady.any()
        else float('nan'),
        'controller': ctl.diagnostics(),
        'wall_time': wall,
        'out': out,
    }


def linearized_closed_loop(zeta, r_e, x_eq, g_hat, cfg):
    """Eigenvalues of the whole loop linearized at the equilibrium x_eq with ĝ frozen at g_hat.

    A design tool, not part of the controller (it uses the plant's ζ and r_e). States: flat
    plant state δz (3), observer ẑ − z_d (3), f̂ (1); z_d constant. The plant is
    δy‴ = a·δz + g0 δu with a = ∂f/∂z + u0 ∂g/∂z of (6.26)–(6.27) at (x_eq, 0, 0) and the
    static voltage u0; the controller u = (1/ĝ)(−f̂ − Kᵀê − (1/r)|p_1n| ẽ1) and
    f̂' = γ_f |p_1n| ‖φ‖² ẽ1 + γ_t ‖φ‖² e_y − σ_f f̂, φ = φ(x_eq, 0, 0) (the f-law projected
    on the local φ; ‖φ‖² → 1 with `normalized_laws`; the static feed-forward is constant there
    and drops out); `cfg` is a configuration as `config.actuator_cases.DEFAULTS`.
    """
    c = cfg['controller']
    K = feedback_gain(cfg['gains']['K_poles'])
    K_o = observer_gain(cfg['gains']['Ko_poles'])
    P2, _, _ = _solve_p2(K_o, weight_matrix('Q2', c['Q2'], 3), c['r'], c['rho'])
    w = abs(P2[0, 2])
    phi = TSFuzzyBasis(c['centers'], c['spreads'])(np.array([x_eq, 0.0, 0.0]))
    spread = 1.0 if c.get('normalized_laws') else float(phi @ phi)
    k_i = c['gamma_f'] * w * spread
    k_t = c.get('gamma_t', 0.0) * spread
    s = x_eq
    u0 = Microactuator.static_voltage(x_eq)
    df = np.array([-(2.0 / r_e) * ((1.0 - x_eq) - s),
                   -1.0 - (2.0 / r_e) * (1.0 - x_eq) * 2.0 * zeta,
                   -2.0 * zeta - (2.0 / r_e) * (1.0 - x_eq)])
    g0 = 4.0 / (9.0 * r_e) * np.sqrt(3.0 * s)
    dg = 4.0 / (9.0 * r_e) * 0.5 * np.sqrt(3.0 / s) * np.array([1.0, 2.0 * zeta, 1.0])
    a = df + u0 * dg
    k_a = w / c['r']
    ucoef = np.zeros(7)
    ucoef[3:6] = -K / g_hat
    ucoef[6] = -1.0 / g_hat
    ucoef[0] -= k_a / g_hat
    ucoef[3] += k_a / g_hat
    M = np.zeros((7, 7))
    M[0:3, 0:3] = A_CHAIN
    M[2, 0:3] += a
    M[2, :] += g0 * ucoef
    M[3:6, 3:6] = A_CHAIN - np.outer(B_CHAIN, K) - np.outer(K_o, C_CHAIN)
    M[3:6, 0] += K_o
    M[6, 0], M[6, 3], M[6, 6] = k_i + k_t, -k_i, -c.get('sigma_f', 0.0)
    return np.linalg.eigvals(M)
