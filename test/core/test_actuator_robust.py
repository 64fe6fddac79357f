"""The microactuator's default configuration over ζ, r_e ∈ [0.1, 3], and its new equations.

Equations against independent references: the static feed-forward u_s (the plant model's own
right-hand side at rest), the normalized laws and the leak σ_f (ḟ̂ from a finite difference of
f̂ over one adaptation step, the leak alone as a geometric decay), the conditional integration
at u = 0, the linearized loop's tracking term (a finite-difference Jacobian of the closed
loop's linear model) and its leak (a cofactor of the characteristic polynomial), the staircase
summary of metrics.json (a signal built with known figures). Then short closed-loop runs at
the grid's corners with the one default configuration and the slowest case's start from rest
at full length (module fixture, two processes).
"""
import os
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pytest

from mems_control.config.actuator_cases import CHAPTER, DEFAULTS, merged_config, run_case
from mems_control.loop.actuator_loop import linearized_closed_loop
from mems_control.loop.metrics import staircase_summary, step_metrics
from mems_control.numerics.controllers.adaptive_fuzzy import (AdaptiveFuzzyController,
                                                              static_voltage)
from mems_control.numerics.estimators.flatness_observer import feedback_gain, observer_gain
from mems_control.numerics.reference_filter import ReferenceFilter, Staircase
from mems_sim.models.microactuator import Microactuator, MicroactuatorParams


def _controller(**over):
    cfg = merged_config({'controller': over})
    K = feedback_gain(cfg['gains']['K_poles'])
    K_o = observer_gain(cfg['gains']['Ko_poles'])
    ref = ReferenceFilter(Staircase.uniform([0.3, 0.5], 5.0), 0.5, y0=0.3)
    return AdaptiveFuzzyController.from_config(ref, K, K_o, cfg['controller'])


@pytest.mark.parametrize('zeta,r_e', [(0.1, 0.1), (1.0, 1.0), (3.0, 3.0)])
@pytest.mark.parametrize('y', [0.05, 0.2, 1.0 / 3.0, 0.5, 0.7, 0.9])
def test_static_voltage_holds_the_plant_at_rest(zeta, r_e, y):
    # the plant's own ẋ = f(x) + g u at x = (y, 0, sqrt(3y)) vanishes with u = u_s(y)
    model = Microactuator(MicroactuatorParams(zeta=zeta, r_e=r_e))
    xdot = model.rhs(0.0, np.array([y, 0.0, np.sqrt(3.0 * y)]), static_voltage(y))
    assert np.max(np.abs(xdot)) < 1e-12
    assert static_voltage(1.0 / 3.0) == pytest.approx(1.0, abs=1e-12)   # pull-in, (6.4)


def test_normalized_laws_give_the_designed_fhat_rate():
    # ḟ̂ = θ̇_fᵀφ over one Euler step equals γ_f|p_1n|ẽ1 + γ_t e_y at a frozen φ
    ctl = _controller()
    z, e1, dt = np.array([0.305, 0.0, 0.0]), 2e-4, 1e-3
    ctl.compute_flat(1.0, z, e1)
    assert 0.0 < ctl.last_u < ctl.u_max                 # not clipped: both terms act
    y_d = ctl.last_flat_setpoint[0]
    f0 = float(ctl.theta_f @ ctl.basis(z))
    ctl.compute_flat(1.0 + dt, z, e1)
    rate = (float(ctl.theta_f @ ctl.basis(z)) - f0) / dt
    expected = ctl.gamma_f * abs(ctl.p1n) * e1 + ctl.gamma_t * (z[0] + e1 - y_d)
    assert rate == pytest.approx(expected, rel=1e-9)
    # without normalization the same step is scaled by ‖φ‖² (the chapter's law)
    plain = _controller(normalized_laws=False)
    plain.compute_flat(1.0, z, e1)
    plain.compute_flat(1.0 + dt, z, e1)
    phi = plain.basis(z)
    assert float(plain.theta_f @ phi) / dt == pytest.approx(expected * float(phi @ phi),
                                                            rel=1e-9)


def test_leak_gives_the_designed_fhat_rate():
    # σ-modification: ḟ̂ = γ_f|p_1n|ẽ1 + γ_t e_y − σ_f f̂ over one Euler step, f̂ ≠ 0
    ctl = _controller(theta_f0=0.3, sigma_f=0.3)
    z, e1, dt = np.array([0.305, 0.0, 0.0]), 2e-4, 1e-3
    ctl.compute_flat(1.0, z, e1)
    assert 0.0 < ctl.last_u < ctl.u_max
    y_d = ctl.last_flat_setpoint[0]
    f0 = float(ctl.theta_f @ ctl.basis(z))
    assert f0 == pytest.approx(0.3, rel=1e-12)                  # Σφ = 1
    ctl.compute_flat(1.0 + dt, z, e1)
    rate = (float(ctl.theta_f @ ctl.basis(z)) - f0) / dt
    expected = (ctl.gamma_f * abs(ctl.p1n) * e1 + ctl.gamma_t * (z[0] + e1 - y_d)
                - 0.3 * f0)
    assert rate == pytest.approx(expected, rel=1e-9)
    # alone (no ẽ1, no tracking term) the leak is a geometric decay (1 − σΔt)^n
    leak = _controller(theta_f0=0.3, sigma_f=0.3, gamma_f=0.0, gamma_t=0.0)
    for k in range(11):
        leak.compute_flat(1.0 + k * dt, z, e1)
    assert float(leak.theta_f @ leak.basis(z)) == pytest.approx(0.3 * (1.0 - 0.3 * dt) ** 10,
                                                                rel=1e-12)


def test_tracking_term_dropped_while_clipped_at_zero():
    # far above the reference: u_raw < 0, e_y > 0 would push u further down; only ẽ1 acts
    ctl = _controller()
    z = np.array([0.8, 0.0, 0.0])
    ctl.compute_flat(1.0, z, 0.0)
    assert ctl.last_u == 0.0 and ctl.diagnostics()['u_raw'] < 0.0
    before = ctl.theta_f.copy()
    ctl.compute_flat(1.001, z, 0.0)
    assert np.array_equal(ctl.theta_f, before)
    free = _controller(freeze_on_saturation=False)
    free.compute_flat(1.0, z, 0.0)
    free.compute_flat(1.001, z, 0.0)
    assert float(free.theta_f @ free.basis(z)) > 0.0          # integral action unclipped


def test_chapter_form_is_the_chapter_law():
    # the comparison configuration switches every addition off
    c = CHAPTER['controller']
    assert c['gamma_t'] == 0.0 and not c['normalized_laws'] and not c['static_feedforward']
    assert c['gamma_g'] > 0.0 and DEFAULTS['controller']['gamma_g'] == 0.0


def test_linearized_tracking_term_matches_finite_differences():
    # the f̂ row of the linear model: ∂ḟ̂/∂δy = k_i + k_t, ∂ḟ̂/∂ê1 = −k_i (k_t = γ_t)
    lam = {}
    for gt in (0.0, 4.0, 4.0 + 1e-4):
        cfg = merged_config({'controller': {'gamma_t': gt}})
        lam[gt] = linearized_closed_loop(1.0, 1.0, 0.5, 1.05, cfg)
    # the characteristic polynomial is affine in k_t: a central check by its derivative
    p0, p1, p2 = (np.real(np.poly(lam[k])) for k in (0.0, 4.0, 4.0 + 1e-4))
    slope_fd = (p2 - p1) / 1e-4
    slope = (p1 - p0) / 4.0
    assert np.allclose(slope_fd, slope, rtol=1e-4, atol=1e-6 * np.max(np.abs(slope)))
    assert np.max(np.abs(slope)) > 0.0


def test_linearized_leak_is_the_fhat_cofactor():
    # the leak sits on f̂'s diagonal only: det(sI − M) is affine in σ_f with slope the
    # determinant of the loop without f̂, i.e. the loop with γ_f = γ_t = 0 minus its zero mode
    def char(**over):
        cfg = merged_config({'controller': over})
        return np.real(np.poly(linearized_closed_loop(3.0, 3.0, 0.2, 1.05, cfg)))
    slope = (char(sigma_f=0.3) - char(sigma_f=0.0)) / 0.3
    lam = linearized_closed_loop(3.0, 3.0, 0.2, 1.05, merged_config(
        {'controller': {'gamma_f': 0.0, 'gamma_t': 0.0, 'sigma_f': 0.0}}))
    lam = np.delete(lam, np.argmin(np.abs(lam)))
    minor = np.concatenate([[0.0], np.real(np.poly(lam))])
    assert np.allclose(slope, minor, rtol=1e-7, atol=1e-9 * np.max(np.abs(minor)))


def test_default_loop_is_stable_over_the_grid():
    # the design claim of docs/models.md 2.5: every eigenvalue ≤ −0.17 over the grid
    cfg = merged_config()
    grid = (0.1, 0.3, 1.0, 2.0, 3.0)
    g_hat = cfg['controller']['theta_g0']                        # ĝ fixed (γ_g = 0)
    assert cfg['controller']['gamma_g'] == 0.0
    worst = max(float(np.max(linearized_closed_loop(z, r, x, g_hat, cfg).real))
                for z in grid for r in grid for x in (0.2, 0.35, 0.5, 0.7))
    assert worst <= -0.17


def test_staircase_summary_figures():
    t = np.arange(0.0, 20.0, 0.5)
    spec = {'times': [0.0, 10.0], 'levels': [0.2, 0.5], 'end': 20.0, 'y0': 0.0,
            'command_range': [0.0, 3.0]}
    y_d = np.where(t < 10.0, 0.2, 0.5)
    y = y_d + np.where((t >= 5.0) & (t < 10.0), 0.01, 0.0) + np.where(t == 11.0, 0.03, 0.0)
    u = np.full(t.size, 1.0)
    u[(t == 6.0) | (t == 16.0)] = 3.0
    u[t == 17.0] = 0.0
    x = np.column_stack([y, np.zeros(t.size)])
    x_hat = x + np.column_stack([np.zeros(t.size), np.full(t.size, 0.002)])
    steps = step_metrics(t, y, y_d, spec)
    s = staircase_summary(t, x, x_hat, u, ['x', 'v'], steps, spec)
    assert s['worst_steady_rms'] == pytest.approx(0.01, rel=1e-12)       # step 1, e = 0.01
    assert s['worst_overshoot'] == pytest.approx(0.1, rel=1e-9)          # 0.03 / 0.3
    assert s['steady_limit_fraction'] == pytest.approx(3.0 / 20.0)       # 3 of 20 ticks
    assert s['steady_estimation_rms']['x'] == 0.0
    assert s['steady_estimation_rms']['v'] == pytest.approx(0.002, rel=1e-12)


# -- closed loop at the grid's corners (short staircase) -----------------------------------------
CORNERS = [(0.1, 0.1), (3.0, 0.1), (0.1, 3.0), (3.0, 3.0), (1.0, 1.0)]
LEVELS, STEP = [0.2, 0.5, 0.7], 20.0      # full acceptance: 30 per level (`mems sweep`)
SLOWEST = (3.0, 3.0, [0.2], 30.0)         # the slowest case's start from rest, acceptance length


def _corner(args):
    zeta, r_e, levels, step = args
    res = run_case(zeta, r_e, levels=levels, step_time=step)
    out = res.pop('out')
    t, u = out['t'], out['u']
    steady = (t % step) >= 0.5 * step
    res['limit_fraction'] = float(np.mean((u[steady] <= 0.0) | (u[steady] >= 3.0)))
    res['finite'] = bool(np.all(np.isfinite(u)) and np.all(np.isfinite(out['x_hat'])))
    return res


@pytest.fixture(scope='module')
def corners():
    jobs = [SLOWEST] + [(z, r, LEVELS, STEP) for z, r in CORNERS]
    with ProcessPoolExecutor(max_workers=min(2, os.cpu_count() or 1)) as ex:
        res = list(ex.map(_corner, jobs))
    return {'slowest': res[0], **{(r['zeta'], r['r_e']): r for r in res[1:]}}


# Measured (step 20, σ_f = 0.3): every step's overshoot ≤ 0.2 %, the last step's steady RMS
# ≤ 1.9e-3, every step's ≤ 6.2e-3 (ζ = 3, r_e = 3, first step; 1.8e-2 before the leak), the
# steady ticks at a limit ≤ 0.4 %, v estimate ≤ 1.6e-3, q estimate ≤ 0.056. The bounds below
# leave 25–30 % on the RMS; the overshoot bound is a fifth of the acceptance bound (5 %).
OVERSHOOT_LIMIT = 0.01
SHORT_LIMIT = 2.5e-3
FIRST_LIMIT = 8e-3


@pytest.mark.parametrize('zeta,r_e', CORNERS)
def test_default_configuration_at_the_corners(corners, zeta, r_e):
    r = corners[(zeta, r_e)]
    assert not r['contact'] and r['stop'] is None and r['finite']
    assert r['limit_fraction'] <= 0.01                    # bound 2 % of the steady ticks
    assert max(r['overshoot']) <= OVERSHOOT_LIMIT, r['overshoot']
    assert r['steady_rms'][-1] <= SHORT_LIMIT, r['steady_rms']
    assert max(r['steady_rms']) <= FIRST_LIMIT, r['steady_rms']
    assert r['rms_v_est_steady'] < 2e-3 and r['rms_q_est_steady'] < 0.07


def test_slowest_start_from_rest_meets_the_bounds(corners):
    # ζ = 3, r_e = 3, 0 → 0.2 over 30 time units: 8.7 % and 3.0e-3 without the leak; measured
    # 0.4 % and 1.67e-3 with σ_f = 0.3, against the acceptance bounds 5 % and 2e-3
    r = corners['slowest']
    assert not r['contact'] and r['finite']
    assert r['overshoot'][0] <= 0.02, r['overshoot']
    assert r['steady_rms'][0] <= 2e-3, r['steady_rms']
    assert r['limit_fraction'] <= 0.02
