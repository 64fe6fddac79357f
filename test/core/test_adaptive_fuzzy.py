"""Flat-coordinate observer and adaptive neurofuzzy controller of the microactuator.

Unit tests of the numerical core (fuzzy basis, projection, P1/P2, observer convergence,
reference filter, bad inputs) and short closed-loop runs of the acceptance grid
ζ ∈ {0.1, 1, 3} × r_e ∈ {1, 3} with the chapter's form (CHAPTER, its gains unchanged), plus
r_e = 0.1 with its documented configuration (the default's whole range: test_actuator_robust).
The short runs are computed once, two processes in parallel (module fixture); the full-length
grid (3 × 30 time units) is `scripts/actuator_grid.py`.
"""
import math
import os
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pytest

from mems_control.config.actuator_cases import (CHAPTER, DEFAULTS, RE_SMALL_CONFIG,
                                                build_estimator_controller, merged_config,
                                                run_case)
from mems_control.loop.actuator_loop import linearized_closed_loop
from mems_control.numerics.controllers.adaptive_fuzzy import (AdaptiveFuzzyController, _solve_p2,
                                                              care_residual, solve_p1)
from mems_control.numerics.controllers.fuzzy import (TSFuzzyBasis, clip_to_ball, project_ball,
                                                     projected_step)
from mems_control.numerics.estimators.flatness_observer import (A_CHAIN, B_CHAIN, C_CHAIN,
                                                                ESTIMATE_NAMES, FlatnessObserver,
                                                                feedback_gain, observer_gain)
from mems_control.numerics.reference_filter import ReferenceFilter, Staircase

CTL = DEFAULTS['controller']
# the chapter's gains (poles −4, −10) for the equation tests; the default's (−3, −50) through
# `merged_config()` in the controller tests
K = feedback_gain(CHAPTER['gains']['K_poles'])
K_O = observer_gain(CHAPTER['gains']['Ko_poles'])


def _basis():
    return TSFuzzyBasis(CTL['centers'], CTL['spreads'])


# -- fuzzy approximator -------------------------------------------------------------------------
def test_fuzzy_basis_sums_to_one():
    b = _basis()
    assert b.n_rules == 27
    rng = np.random.default_rng(0)
    pts = np.vstack([rng.uniform([-0.5, -2, -2], [1.5, 2, 2], size=(200, 3)),
                     [[1e3, -1e3, 1e3], [0.0, 0.0, 0.0], [0.4, 0.5, -0.5]]])
    for z in pts:
        phi = b(z)
        assert phi.shape == (27,)
        assert np.all(np.isfinite(phi)) and np.all(phi >= 0.0)
        assert abs(phi.sum() - 1.0) < 1e-12


def test_fuzzy_basis_matches_rule_products():
    b = _basis()
    z = np.array([0.3, 0.1, -0.2])
    w = np.array([np.prod([math.exp(-0.5 * ((z[i] - b.centers[i][j]) / b.spreads[i][j]) ** 2)
                           for i, j in enumerate(idx)]) for idx in b.rule_index])
    assert np.allclose(b(z), w / w.sum(), atol=1e-15)
    with pytest.raises(ValueError):
        b([np.nan, 0.0, 0.0])


def test_projection_keeps_theta_in_ball():
    rng = np.random.default_rng(1)
    bound = 2.0
    theta = np.zeros(27)
    active = 0
    for _ in range(3000):
        theta, p = projected_step(theta, rng.normal(0.5, 3.0, 27), 0.05, bound)
        active += p
        assert np.linalg.norm(theta) <= bound * (1 + 1e-12)
    assert active > 0
    # on the boundary an outward update loses its radial part, an inward one is untouched
    th = np.array([bound, 0.0])
    d, act = project_ball(th, np.array([1.0, 1.0]), bound)
    assert act and np.allclose(d, [0.0, 1.0])
    d, act = project_ball(th, np.array([-1.0, 1.0]), bound)
    assert not act and np.allclose(d, [-1.0, 1.0])
    th2, c = clip_to_ball(np.array([3.0, 4.0]), 1.0)
    assert c and abs(np.linalg.norm(th2) - 1.0) < 1e-12


# -- Lyapunov and Riccati equations --------------------------------------------------------------
@pytest.mark.parametrize('r,rho', [(0.1, 1.0), (0.5, 2.0), (1.0, 5.0)])
def test_p1_p2_satisfy_their_equations(r, rho):
    Q1 = np.diag([1.0, 2.0, 0.5])
    P1, res1 = solve_p1(K, Q1)
    Ac = A_CHAIN - np.outer(B_CHAIN, K)
    assert np.max(np.abs(Ac.T @ P1 + P1 @ Ac + Q1)) < 1e-9 and res1 < 1e-9
    assert np.allclose(P1, P1.T) and np.min(np.linalg.eigvalsh(P1)) > 0.0
    Q2 = np.eye(3)
    P2, res2, solver = _solve_p2(K_O, Q2, r, rho)
    Ao = A_CHAIN - np.outer(K_O, C_CHAIN)
    Bm = B_CHAIN.reshape(-1, 1)
    R = Ao.T @ P2 + P2 @ Ao - (2.0 / r - 1.0 / rho ** 2) * P2 @ Bm @ Bm.T @ P2 + Q2
    assert np.max(np.abs(R)) < 1e-9
    assert care_residual(Ao, B_CHAIN, Q2, P2, r, rho) < 1e-9
    assert np.allclose(P2, P2.T) and np.min(np.linalg.eigvalsh(P2)) > 0.0
    assert solver


def test_controller_solves_p1_p2_and_refuses_bad_params():
    cfg = merged_config()
    obs, ctl = build_estimator_controller(cfg)
    # residuals relative to ‖P2‖ (≈ 7.8e3 for the default K_o poles at −50)
    tol2 = 1e-9 * max(1.0, float(np.max(np.abs(ctl.P2))))
    assert ctl.residuals['P1'] < 1e-9 and ctl.residuals['P2'] < tol2
    assert ctl.p1n == pytest.approx(ctl.P2[0, 2])
    P2_old = ctl.P2.copy()
    ctl.set_params(rho=3.0)                       # re-solved from the new parameters
    assert not np.allclose(ctl.P2, P2_old) and ctl.residuals['P2'] < tol2
    with pytest.raises(ValueError):
        ctl.set_params(r=-1.0)
    assert ctl.r == CTL['r'] and ctl.rho == 3.0    # refused: old value kept
    with pytest.raises(ValueError):
        ctl.set_params(K=[1.0, -1.0, 1.0])         # not Hurwitz


# -- reference filter ----------------------------------------------------------------------------
def test_reference_filter_exact_and_reproducible():
    sched = Staircase.uniform([0.2, 0.5, 0.7], 5.0)
    a, b = ReferenceFilter(sched, 1.3), ReferenceFilter(sched, 1.3)
    dt = 1e-3
    zs, y3 = [], []
    for k in range(15001):
        za, ya = a.advance_to(k * dt)
        if k % 7 == 0:                             # a second instance on a coarser grid
            zb, yb = b.advance_to(k * dt)
            assert np.allclose(za, zb, atol=1e-12) and abs(ya - yb) < 1e-12
        zs.append(za)
        y3.append(ya)
    zs, y3 = np.array(zs), np.array(y3)
    # derivatives are consistent: ÿ_d ≈ ∫ y_d‴, ẏ_d ≈ ∫ ÿ_d (trapezoid; y_d‴ jumps at the
    # switch times, so the two intervals ending there are left out of the first check)
    smooth = np.ones(15000, dtype=bool)
    smooth[[4999, 9999]] = False
    d3 = np.diff(zs[:, 2]) - 0.5 * dt * (y3[1:] + y3[:-1])
    assert np.max(np.abs(d3[smooth])) < 1e-6
    assert np.max(np.abs(np.diff(zs[:, 1]) - 0.5 * dt * (zs[1:, 2] + zs[:-1, 2]))) < 1e-8
    assert abs(zs[-1, 0] - 0.7) < 0.01 and np.max(zs[:, 0]) <= 0.7 + 1e-9   # no overshoot
    assert sched.level(4.9999999999) == 0.5 and sched.level(5.0) == 0.5


# -- observer ------------------------------------------------------------------------------------
def test_observer_error_converges_on_linear_chain():
    """Observe the flat chain itself, driven by the observer's nominal input.

    The input is held over each sample period: the observation error then obeys
    ẽ' ≈ (A − K_oCᵀ)ẽ (poles at −10) and must vanish; a settled reference makes the fixed
    point exact.
    """
    dt = 1e-3
    ref = ReferenceFilter(Staircase.constant(0.3), 1.0, y0=0.3)
    obs = FlatnessObserver(ref, K, K_O, z0=[0.0, 0.0, 0.0])
    shadow = ReferenceFilter(Staircase.constant(0.3), 1.0, y0=0.3)
    z = np.array([0.1, 0.2, -0.3])                  # true flat state
    err = []
    h = dt / 20
    for k in range(8001):
        t = k * dt
        obs.step(t, np.array([z[0]]), None)
        err.append(np.linalg.norm(z - obs.z_hat))
        zh = obs.z_hat.copy()
        for i in range(20):                         # true chain with the nominal input
            zd, y3 = shadow.advance_to(t + i * h)
            v = y3 - K @ (zh - zd)
            z = z + h * (A_CHAIN @ z + B_CHAIN * v)
    err = np.array(err)
    assert err[0] > 0.3
    assert err[1500] < 1e-2 * err[0]                # ~e^{-10 t} t² after t = 1.5
    assert err[4000] < 1e-5 * err[0]
    assert err[-1] < 1e-9
    assert obs.x_hat.shape == (3,) and obs.estimate_vector().shape == (len(ESTIMATE_NAMES),)


def test_observer_handles_missing_and_bad_samples():
    ref = ReferenceFilter(Staircase.constant(0.2), 1.0)
    obs = FlatnessObserver(ref, K, K_O)
    for k, y in enumerate([[0.0], None, [np.nan], [0.01], [np.inf]]):
        x = obs.step(k * 1e-3, None if y is None else np.array(y), 0.0)
        assert np.all(np.isfinite(x)) and x[2] >= 0.0
    assert obs.rejected_inputs == 2 and obs.missing_samples == 3


def test_observer_params_validated_all_or_nothing():
    obs = FlatnessObserver(ReferenceFilter(Staircase.constant(0.2), 1.0), K, K_O)
    with pytest.raises(ValueError):
        obs.set_params(K_o=[-1.0, 1.0, 1.0])
    with pytest.raises(ValueError):
        obs.set_params(K=K * 2.0, zeta_hat=-1.0)
    assert np.array_equal(obs.K, K) and np.array_equal(obs.K_o, K_O) and obs.zeta_hat == 1.0
    obs.set_params(zeta_hat=0.5)
    assert obs.zeta_hat == 0.5


# -- controller safety ---------------------------------------------------------------------------
def _fresh_controller(zeta_hat=None):
    cfg = merged_config({'controller': {'zeta_hat': zeta_hat}})
    K_ = feedback_gain(cfg['gains']['K_poles'])
    Ko_ = observer_gain(cfg['gains']['Ko_poles'])
    ref = ReferenceFilter(Staircase.uniform([0.2, 0.5], 5.0), 1.0)
    return AdaptiveFuzzyController.from_config(ref, K_, Ko_, cfg['controller'])


@pytest.mark.parametrize('est', [
    [0.3, 0.0, -0.5, 0.0, 0.0],            # q < 0
    [1.0, 0.0, 1.7, 0.0, 0.0],             # x = 1: contact
    [1.5, 2.0, 3.0, -4.0, 0.1],            # x > 1
    [0.2, 0.0, -1e6, 0.0, -1e3],           # q < 0, huge innovation
    [np.nan, 0.0, 0.5, 0.0, 0.0],
    [0.2, np.inf, 0.5, 0.0, 0.0],
    [0.2, 0.0, 0.5, 0.0, np.nan],
    [-50.0, 30.0, 0.0, 1e4, 0.0],          # far outside the fuzzy grid
])
def test_bad_estimates_give_safe_voltage(est):
    for mode in ('flat5', 'state3'):
        ctl = _fresh_controller(zeta_hat=1.0)
        for k in range(5):
            x = est if mode == 'flat5' else est[:3]
            u = ctl.compute(k * 1e-3, np.array(x, dtype=float))
            assert math.isfinite(u) and 0.0 <= u <= ctl.u_max
        d = ctl.diagnostics()
        assert all(math.isfinite(v) for v in (d['theta_f_norm'], d['theta_g_norm']))
        assert ctl.last_setpoint.shape == (3,) and np.all(np.isfinite(ctl.last_setpoint))
        if est[0] >= ctl.contact_guard and np.all(np.isfinite(est)):
            assert u == 0.0


def test_ghat_bounded_away_from_zero_under_adaptation():
    ctl = _fresh_controller()
    for k in range(3000):      # innovation pushing θ_g down hard
        ctl.compute_flat(k * 1e-3, np.array([0.2, 0.0, 0.0]), -0.5)
    assert np.min(ctl.theta_g) >= ctl.g_min - 1e-15
    assert np.linalg.norm(ctl.theta_f) <= ctl.m_theta_f * (1 + 1e-12)
    assert np.linalg.norm(ctl.theta_g) <= ctl.m_theta_g * (1 + 1e-12)
    assert ctl.diagnostics()['g_hat'] >= ctl.g_min


def test_three_vector_estimate_needs_flat_source():
    ctl = _fresh_controller()
    with pytest.raises(ValueError):
        ctl.compute(0.0, np.array([0.1, 0.0, 0.5]))


def test_controller_has_no_plant_parameters():
    import inspect
    import mems_control.numerics.controllers.adaptive_fuzzy as af
    params = inspect.signature(AdaptiveFuzzyController.__init__).parameters
    assert 'zeta' not in params and 'r_e' not in params
    assert 'mems_sim' not in inspect.getsource(af).split('"""', 2)[2]


# -- closed loop: the acceptance grid (short runs) -----------------------------------------------
SHORT_STEP = 12.0           # time units per level (full acceptance: 30, scripts/actuator_grid.py)
GRID = [(z, re_) for re_ in (1.0, 3.0) for z in (0.1, 1.0, 3.0)]
# short-run limits on the steady RMS of the last level (second half of the step): the
# acceptance limits of the full-length grid are 2e-3 (r_e = 1) and 1.5e-2 (r_e = 3)
SHORT_LIMIT = {1.0: 2e-3, 3.0: 1.5e-2}


def _short(args):
    zeta, r_e, overrides = args
    res = run_case(zeta, r_e, step_time=SHORT_STEP, overrides=overrides, base=CHAPTER)
    out = res.pop('out')
    res['finite'] = bool(np.all(np.isfinite(out['u'])) and np.all(np.isfinite(out['x_hat'])))
    res['u_min'] = float(np.min(out['u']))
    return res


@pytest.fixture(scope='module')
def short_runs():
    jobs = [(z, re_, None) for z, re_ in GRID] + [(1.0, 0.1, RE_SMALL_CONFIG)]
    with ProcessPoolExecutor(max_workers=min(2, os.cpu_count() or 1)) as ex:
        res = list(ex.map(_short, jobs))
    return {(r['zeta'], r['r_e']): r for r in res}


@pytest.mark.parametrize('zeta,r_e', GRID)
def test_grid_case_short_run(short_runs, zeta, r_e):
    r = short_runs[(zeta, r_e)]
    assert not r['contact'] and r['stop'] is None
    assert r['finite'] and r['u_min'] >= 0.0 and r['max_abs_u'] <= CTL['u_max']
    assert r['steady_rms'][-1] <= SHORT_LIMIT[r_e], r['steady_rms']
    assert all(v <= 4.0 * SHORT_LIMIT[r_e] for v in r['steady_rms']), r['steady_rms']
    assert r['max_overshoot'] <= 0.25
    assert r['rms_v_est'] < 0.05


def test_plant_contact_ends_the_run_without_a_crash():
    # released next to the fixed plate and moving towards it: contact whatever the command
    r = run_case(1.0, 1.0, overrides={'sim': {'x0': [0.97, 3.0, 0.0]}}, duration=1.0)
    assert r['contact'] and r['stop'] == 'contact' and r['ticks'] < 1000
    u = r['out']['u']
    assert np.all(np.isfinite(u)) and np.all(u == 0.0)       # command cut by the guard


def test_re_small_documented_config_no_contact(short_runs):
    r = short_runs[(1.0, 0.1)]
    assert not r['contact'] and r['finite'] and r['u_min'] >= 0.0
    assert r['steady_rms'][-1] < 5e-2


def test_linearized_loop_stable_at_the_chapter_and_re_small_ghat():
    g0 = CHAPTER['controller']['theta_g0']
    g_small = RE_SMALL_CONFIG['controller']['theta_g0']
    for zeta in (0.1, 1.0, 3.0):
        for x in (0.05, 0.2, 0.35, 0.5, 0.7, 0.9):
            for r_e in (1.0, 3.0):
                assert linearized_closed_loop(zeta, r_e, x, g0, CHAPTER).real.max() < -0.05
            assert linearized_closed_loop(zeta, 0.1, x, g_small, CHAPTER).real.max() < -0.05
    # r_e = 0.1 with the chapter's ĝ0: loop gain g/ĝ ≈ 10–18, unstable (hence RE_SMALL_CONFIG)
    assert linearized_closed_loop(1.0, 0.1, 0.5, g0, CHAPTER).real.max() > 1.0


def test_default_config_is_shared_by_the_grid():
    # one configuration for all six cases: run_case only changes the plant's (ζ, r_e)
    assert merged_config() == DEFAULTS
    with pytest.raises(ValueError):
        merged_config({'controller': {'zeta': 1.0}})
