"""ROS-free closed loop of the microactuator: plant → FlatnessObserver → AdaptiveFuzzyController.

`DEFAULTS` is the default configuration (one configuration for the whole acceptance grid
ζ ∈ {0.1, 1, 3} × r_e ∈ {1, 3}; the node layer and config/microactuator.yaml mirror it):

* `sim`        — plant simulator settings of the scenario (not seen by observer/controller);
* `reference`  — staircase levels, step time, filter bandwidth ω and start y0, shared by the
                 estimator and the controller (each builds its own ReferenceFilter from it);
* `gains`      — poles of K (A − BKᵀ) and K_o (A − K_oCᵀ), shared by estimator and controller;
* `observer`   — FlatnessObserver options (nominal ζ̂ for reporting q̂);
* `controller` — AdaptiveFuzzyController keyword arguments.

`RE_SMALL_CONFIG` holds the documented overrides for r_e = 0.1 (fast electrical dynamics:
the true input gain g = (4/(9 r_e)) q is ≈ 10× the default initial ĝ, see its comment).

`SCENARIOS` mirrors the chapter's five simulation tests (section 6.2.7 shows five tracking
tests without giving the setpoints): staircases below and past the pull-in point x = 1/3, a
descending staircase and one close to contact (0.9).

`run_case(zeta, r_e, ...)` returns per-step steady RMS tracking error (second half of each
step), overshoot, max |u|, contact flag and the RMS estimation error of v (and q).
"""
import copy
import time

import numpy as np

from mems_control.loop.closed_loop import run_loop
from mems_control.numerics.controllers.adaptive_fuzzy import AdaptiveFuzzyController
from mems_control.numerics.estimators.flatness_observer import (FlatnessObserver, feedback_gain,
                                                      observer_gain)
from mems_control.numerics.reference_filter import ReferenceFilter, Staircase
from mems_sim.models.microactuator import Microactuator, MicroactuatorParams
from mems_sim.simulator import PlantSimulator

# How the defaults were derived (`linearized_closed_loop` is the tool): linearize the whole
# loop — plant (6.25) at an equilibrium x_eq, observer (6.43), −Kᵀê, u_a and f̂ as an
# integrator of ẽ1 with gain γ_f|p_1n|‖φ‖² — with ĝ frozen. The loop gain g/ĝ is the critical
# quantity: too small and the unstable beyond-pull-in plant (∂(f + g u)/∂y > 0 for x > 1/3) and
# the plant's own damping leave a slow integral mode (the chapter-like K, K_o poles at −2, −5
# give a slowest eigenvalue ≈ −0.02 at ĝ = 0.5, ζ = 3, r_e = 3, x = 0.5: slow oscillations, steady
# RMS up to 2.7e-2); too large and a fast oscillation appears (ζ = 0.1, r_e = 1, x = 0.7), the
# command then chatters between 0 and its peak. Over ζ ∈ {0.1, 1, 3}, r_e ∈ {1, 3},
# x_eq ∈ [0.05, 0.9], K poles at −4, K_o poles at −10 and γ_f = 2000 give the widest window,
# ĝ ∈ [0.33, 1.4] stable, best near ĝ = 0.35–0.5 (slowest eigenvalue ≈ −0.25 over the grid's
# operating points); ĝ0 = 0.35. r = 0.1, ρ = 1, γ_g = 200, the fuzzy partition and g_min =
# 0.02 are the prototype's values.
DEFAULTS = {
    'sim': {'dt': 1e-3, 'substeps': 2, 'sigma_v': 1e-4, 'sigma_w': 0.0, 'dropout': 0.0,
            'seed': 7, 'x0': [0.0, 0.0, 0.0]},
    'reference': {'levels': [0.2, 0.5, 0.7], 'step_time': 30.0, 'bandwidth': 1.0,
                  'y0': 0.0},
    'gains': {'K_poles': [-4.0, -4.0, -4.0], 'Ko_poles': [-10.0, -10.0, -10.0]},
    'observer': {'zeta_hat': 1.0},
    'controller': {
        'r': 0.1, 'rho': 1.0, 'Q1': 1.0, 'Q2': 1.0,
        'centers': [[0.0, 0.4, 0.8], [-0.5, 0.0, 0.5], [-0.5, 0.0, 0.5]],
        'spreads': [0.3, 0.4, 0.4],
        'gamma_f': 2000.0, 'gamma_g': 200.0, 'theta_f0': 0.0, 'theta_g0': 0.35,
        'm_theta_f': 50.0, 'm_theta_g': 50.0, 'g_min': 0.02,
        'u_max': 3.0, 'contact_guard': 0.95,
        'use_ub': False, 'literal_signs': False, 'freeze_on_saturation': True,
        'zeta_hat': None, 'max_adapt_dt': 0.1, 'solve_each_tick': False,
    },
}

# r_e = 0.1: the true input gain g = (4/(9 r_e)) q ≈ 4.4 q ≈ 3.4–6.4 on the staircase is ~10×
# the default ĝ0 = 0.35, so the loop gain g/ĝ ≈ 10–18 is far past the fast-oscillation limit
# (linearized eigenvalues up to +9). The linearized loop is stable over ζ ∈ {0.1, 1, 3},
# x_eq ∈ [0.05, 0.9] for ĝ ∈ [2.9, 4.7] (slowest eigenvalue −0.12 at ĝ = 3): ĝ0 = 3. Nothing
# else changes. With the default ĝ0 the loop does not reach contact but chatters at u_max
# (steady RMS 0.5–2.5e-2 on 12-unit steps).
RE_SMALL_CONFIG = {'controller': {'theta_g0': 3.0}}

SCENARIOS = {
    'test1_below_pullin': [0.1, 0.2, 0.3],
    'test2_past_pullin': [0.2, 0.5, 0.7],
    'test3_descending': [0.7, 0.5, 0.2],
    'test4_wide': [0.3, 0.6, 0.4, 0.8],
    'test5_near_contact': [0.5, 0.7, 0.9],
}


def merged_config(overrides=None, base=None):
    """Deep copy of `base` (DEFAULTS) with nested `overrides` applied (unknown keys refused)."""
    cfg = copy.deepcopy(DEFAULTS if base is None else base)
    for group, values in (overrides or {}).items():
        if group not in cfg:
            raise ValueError(f'unknown configuration group {group!r}; known: {sorted(cfg)}')
        for key, val in values.items():
            if key not in cfg[group]:
                raise ValueError(f'unknown key {group}.{key}; known: {sorted(cfg[group])}')
            cfg[group][key] = copy.deepcopy(val)
    return cfg


def make_reference(cfg):
    ref = cfg['reference']
    return ReferenceFilter(Staircase.uniform(ref['levels'], ref['step_time']),
                           bandwidth=ref['bandwidth'], y0=ref['y0'])


def build_estimator_controller(cfg):
    """(FlatnessObserver, AdaptiveFuzzyController) from one configuration; each owns its own
    reference filter, both use the same K and K_o. The controller is attached to the observer
    (in-process flat estimate)."""
    K = feedback_gain(cfg['gains']['K_poles'])
    K_o = observer_gain(cfg['gains']['Ko_poles'])
    obs = FlatnessObserver(make_reference(cfg), K, K_o, **cfg['observer'])
    ctl = AdaptiveFuzzyController.from_config(make_reference(cfg), K, K_o, cfg['controller'])
    ctl.attach(obs)
    return obs, ctl


def build_case(zeta, r_e, cfg):
    model = Microactuator(MicroactuatorParams(zeta=zeta, r_e=r_e))
    s = cfg['sim']
    sim = PlantSimulator(model, s['x0'], s['dt'], substeps=s['substeps'], measured=('x',),
                         sigma_w=s['sigma_w'], sigma_v=s['sigma_v'],
                         dropout=s['dropout'], seed=s['seed'])
    obs, ctl = build_estimator_controller(cfg)
    return sim, obs, ctl


def step_metrics(out, levels, step_time, y0=0.0):
    """Per-step metrics: steady RMS of x − y_d over the second half of each step, relative
    overshoot max(sign(Δ)(x − level))/|Δ| (≥ 0) over the step, absolute overshoot."""
    t, x, xd = out['t'], out['x'][:, 0], out['x_d'][:, 0]
    steps = []
    prev = y0
    for i, lev in enumerate(levels):
        t0, t1 = i * step_time, (i + 1) * step_time
        m_all = (t >= t0 - 1e-9) & (t < t1 - 1e-9)
        m_ss = (t >= t0 + 0.5 * step_time - 1e-9) & (t < t1 - 1e-9)
        delta = lev - prev
        sgn = 1.0 if delta >= 0.0 else -1.0
        rec = {'level': float(lev), 'complete': bool(m_ss.any() and t[-1] >= t1 - 2e-3)}
        if m_ss.any():
            e = x[m_ss] - xd[m_ss]
            rec['steady_rms'] = float(np.sqrt(np.mean(e * e)))
        else:
            rec['steady_rms'] = float('nan')
        if m_all.any() and abs(delta) > 0.0:
            exc = max(0.0, float(np.max(sgn * (x[m_all] - lev))))
            rec['overshoot_abs'] = exc
            rec['overshoot'] = exc / abs(delta)
        else:
            rec['overshoot_abs'] = rec['overshoot'] = 0.0
        steps.append(rec)
        prev = lev
    return steps


def run_case(zeta, r_e, levels=None, step_time=None, overrides=None, duration=None):
    """Run one (ζ, r_e) case over a staircase; returns a metrics dict (see module docstring).

    `levels`/`step_time` default to DEFAULTS['reference']; `overrides` is a nested dict as in
    `merged_config`; `duration` defaults to len(levels)·step_time.
    """
    cfg = merged_config(overrides)
    if levels is not None:
        cfg['reference']['levels'] = list(levels)
    if step_time is not None:
        cfg['reference']['step_time'] = float(step_time)
    levels = cfg['reference']['levels']
    step_time = cfg['reference']['step_time']
    if duration is None:
        duration = len(levels) * step_time
    sim, obs, ctl = build_case(zeta, r_e, cfg)
    steps = int(round(duration / cfg['sim']['dt']))
    wall = time.perf_counter()
    out = run_loop(sim, obs, ctl, steps)
    wall = time.perf_counter() - wall
    x, xh = out['x'], out['x_hat']
    ev = x[:, 1] - xh[:, 1]
    eq = x[:, 2] - xh[:, 2]
    half = out['t'] >= 0.5 * step_time          # after the first step's transient
    steady = (out['t'] % step_time) >= 0.5 * step_time     # second halves of the steps
    per_step = step_metrics(out, levels, step_time, cfg['reference']['y0'])
    return {
        'zeta': zeta, 'r_e': r_e, 'levels': list(levels), 'step_time': step_time,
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


def linearized_closed_loop(zeta, r_e, x_eq, g_hat, cfg=None):
    """Eigenvalues of the whole loop linearized at the equilibrium x_eq with ĝ frozen at g_hat.

    A design tool, not part of the controller (it uses the plant's ζ and r_e). States: flat
    plant state δz (3), observer ẑ − z_d (3), f̂ (1); z_d constant. The plant is
    δy‴ = a·δz + g0 δu with a = ∂f/∂z + u0 ∂g/∂z of (6.26)–(6.27) at (x_eq, 0, 0) and the
    static voltage u0; the controller u = (1/ĝ)(−f̂ − Kᵀê − (1/r)|p_1n| ẽ1) and
    f̂' = γ_f |p_1n| ‖φ(x_eq, 0, 0)‖² ẽ1 (the f-law projected on the local φ).
    """
    from mems_control.numerics.controllers.adaptive_fuzzy import _solve_p2
    from mems_control.numerics.weights import weight_matrix
    from mems_control.numerics.controllers.fuzzy import TSFuzzyBasis
    from mems_control.numerics.estimators.flatness_observer import A_CHAIN, B_CHAIN, C_CHAIN

    cfg = merged_config() if cfg is None else cfg
    c = cfg['controller']
    K = feedback_gain(cfg['gains']['K_poles'])
    K_o = observer_gain(cfg['gains']['Ko_poles'])
    P2, _, _ = _solve_p2(K_o, weight_matrix('Q2', c['Q2'], 3), c['r'], c['rho'])
    w = abs(P2[0, 2])
    phi = TSFuzzyBasis(c['centers'], c['spreads'])(np.array([x_eq, 0.0, 0.0]))
    k_i = c['gamma_f'] * w * float(phi @ phi)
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
    M[6, 0], M[6, 3] = k_i, -k_i
    return np.linalg.eigvals(M)
