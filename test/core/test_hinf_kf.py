"""H∞ Kalman filter (6.124)–(6.125) and the filterpy EKF.

Equivalences, hand-computed steps, the validity condition, convergence on the VdP–Duffing
MEMS, dropouts and bad inputs.
"""
import functools
import importlib.util
import subprocess
import sys

import numpy as np
import pytest
import scipy.linalg
from filterpy.kalman import KalmanFilter

from mems_control.numerics.estimators import ESTIMATORS, make_estimator
from mems_control.numerics.estimators.ekf import FilterpyEKF
from mems_control.numerics.estimators.hinf_kf import HInfinityKalmanFilter, transition_matrix
from mems_sim.integrate import rk4_integrate
from mems_sim.models.vdp_duffing import VdpDuffing
from mems_sim.simulator import PlantSimulator


class LinearModel:
    """ẋ = A x + B u with the model protocol (drift, rhs, jacobian, input_matrix)."""

    state_names = ('s1', 's2', 's3')
    default_measured = ('s1', 's3')
    n = 3

    def __init__(self):
        self.A = np.array([[0.0, 1.0, 0.0], [-2.0, -0.3, 0.5], [0.4, 0.0, -0.8]])
        self.B = np.array([[0.0], [1.0], [0.5]])

    def drift(self, x):
        return self.A @ x

    def rhs(self, t, x, u):
        return self.A @ x + self.B[:, 0] * u

    def jacobian(self, x):
        return self.A.copy()

    def input_matrix(self, t):
        return self.B.copy()

    def input_gain(self, t):
        return 1.0


def spd(rng, n, scale):
    a = rng.standard_normal((n, n))
    return scale * (a @ a.T + n * np.eye(n)) / n


def taylor4(Z):
    return np.eye(len(Z)) + Z + Z @ Z / 2 + Z @ Z @ Z / 6 + Z @ Z @ Z @ Z / 24


def rk4_linear_maps(A, B, Ts, substeps):
    """Exact discrete maps of `substeps` RK4 steps of ẋ = Ax + Bu (u held): x⁺ = Φx + Γu."""
    h = Ts / substeps
    Z = A * h
    T = taylor4(Z)
    G = h * (np.eye(len(A)) + Z / 2 + Z @ Z / 6 + Z @ Z @ Z / 24) @ B
    Phi, Gam = np.eye(len(A)), np.zeros_like(B)
    for _ in range(substeps):
        Phi, Gam = T @ Phi, T @ Gam + G
    return Phi, Gam


LIN_TS = 0.1


def linear_data(steps, seed, dropouts=()):
    """Measurements of the simulated linear plant (seeded), with some samples missing."""
    rng = np.random.default_rng(seed)
    model = LinearModel()
    x = np.array([1.0, -0.5, 0.3])
    ys, us = [], []
    for k in range(steps):
        y = x[[0, 2]] + 0.05 * rng.standard_normal(2)
        ys.append(None if k in dropouts else y)
        u = float(np.sin(0.3 * k))
        us.append(u)
        x = rk4_integrate(model.rhs, k * LIN_TS, x, u, LIN_TS, 10)[1]
        x = x + 0.01 * rng.standard_normal(3)
    return ys, us


# ---------------------------------------------------------------- θ = 0 is the Kalman filter
@pytest.mark.parametrize('cls', [HInfinityKalmanFilter, FilterpyEKF])
@pytest.mark.parametrize('substeps', [1, 4])
def test_theta0_equals_filterpy_kalman_filter_on_linear_system(cls, substeps):
    """θ = 0 reproduces filterpy's KalmanFilter driven with F, B of the RK4 map (≤ 1e-10)."""
    rng = np.random.default_rng(7)
    model = LinearModel()
    Q, R = spd(rng, 3, 1e-3), spd(rng, 2, 2.5e-3)      # R non-diagonal on purpose
    P0, x0 = spd(rng, 3, 1.0), np.array([0.2, 0.1, -0.4])
    est = cls(model, ('s1', 's3'), LIN_TS, Q, R, theta=0.0, P0=P0, x0=x0, substeps=substeps)
    Phi, Gam = rk4_linear_maps(model.A, model.B, LIN_TS, substeps)
    if substeps == 1:   # RK4 of a linear system is exactly the 4th-order Taylor series
        assert np.allclose(Phi, taylor4(model.A * LIN_TS), rtol=0, atol=1e-15)
    kf = KalmanFilter(dim_x=3, dim_z=2)
    kf.F, kf.B, kf.H = Phi, Gam, est.C
    kf.Q, kf.R, kf.P, kf.x = Q, R, P0.copy(), x0.reshape(-1, 1).copy()
    ys, us = linear_data(60, seed=3, dropouts={5, 17, 18, 40})
    u_prev = 0.0
    for k, (y, u) in enumerate(zip(ys, us)):
        x_hat = est.step(k * LIN_TS, y, u_prev)
        if k > 0:
            kf.predict(u=u_prev)
            assert np.max(np.abs(est.P_prior - kf.P)) <= 1e-10
        kf.update(y)
        assert np.max(np.abs(x_hat - kf.x[:, 0])) <= 1e-10, k
        assert np.max(np.abs(est.P - kf.P)) <= 1e-10, k
        assert np.array_equal(est.P, est.P.T)
        u_prev = u
    assert est.steps == 60 and est.updates_skipped == 4


def test_hinf_theta0_matches_filterpy_ekf_on_vdp():
    """θ = 0 H∞ KF and the filterpy EKF agree on the nonlinear model (≤ 1e-8 over 300 ticks)."""
    model, Ts = VdpDuffing(), 0.01
    sim = PlantSimulator(model, (1, 0, 0.5, 0), Ts, 10, ('x1', 'x3'), 0.01, 0.01, seed=5)
    kw = dict(Q=1e-8, R=1e-4, P0=1.0, x0=np.zeros(4))
    a = HInfinityKalmanFilter(model, ('x1', 'x3'), Ts, theta=0.0, **kw)
    b = FilterpyEKF(model, ('x1', 'x3'), Ts, **kw)
    u_prev = 0.0
    for _ in range(300):
        t, y = sim.t, sim.measure()
        xa, xb = a.step(t, y, u_prev), b.step(t, y, u_prev)
        assert np.max(np.abs(xa - xb)) <= 1e-8
        u_prev = 0.5 * np.sin(0.7 * t)
        sim.step(u_prev)
    assert np.max(np.abs(a.P - b.P)) <= 1e-12


# ---------------------------------------------------------------- θ > 0: the recursion by hand
def hand_update(xp, Pp, y, C, R, W, theta):
    """(6.124) literally."""
    n = len(xp)
    Ri = np.linalg.inv(R)
    D = np.linalg.inv(np.eye(n) - theta * W @ Pp + C.T @ Ri @ C @ Pp)
    K = Pp @ D @ C.T @ Ri
    return xp + K @ (y - C @ xp), D


def test_hand_computed_steps_theta_positive_linear():
    model = LinearModel()
    C = np.array([[1.0, 0, 0], [0, 0, 1.0]])
    Q = np.diag([1e-3, 2e-3, 5e-4])
    R = np.array([[0.01, 0.002], [0.002, 0.02]])
    W = np.diag([1.0, 2.0, 0.5])
    P0 = np.array([[0.5, 0.1, 0.0], [0.1, 0.8, 0.05], [0.0, 0.05, 0.3]])
    x0, theta = np.array([0.1, -0.2, 0.3]), 0.4
    est = HInfinityKalmanFilter(model, ('s1', 's3'), 0.1, Q, R, W=W, theta=theta, P0=P0,
                                x0=x0, substeps=1)
    y1, u, y2 = np.array([0.5, 0.1]), 0.7, np.array([0.45, 0.2])
    # k = 0: no time update, measurement update from (x0, P0)
    x1, D1 = hand_update(x0, P0, y1, C, R, W, theta)
    P1 = P0 @ D1
    assert np.allclose(est.step(0.0, y1, 0.0), x1, rtol=1e-12, atol=1e-14)
    assert np.allclose(est.P, P1, rtol=1e-12, atol=1e-14)
    assert np.max(np.abs(P1 - P1.T)) < 1e-12            # P⁻D is the (symmetric) posterior
    M = np.linalg.inv(P0) - theta * W + C.T @ np.linalg.inv(R) @ C
    assert np.allclose(P1, np.linalg.inv(M), rtol=1e-10, atol=0)      # P⁻D = M⁻¹
    # k = 1: time update (6.125) with Φ = Taylor-4 (RK4, one sub-step), then (6.124)
    Phi = taylor4(model.A * 0.1)
    Gam = 0.1 * (np.eye(3) + model.A * 0.05 + (model.A * 0.1) @ (model.A * 0.1) / 6
                 + np.linalg.matrix_power(model.A * 0.1, 3) / 24) @ model.B[:, 0]
    xp2 = Phi @ x1 + Gam * u
    Pp2 = Phi @ P0 @ D1 @ Phi.T + Q
    x2, D2 = hand_update(xp2, Pp2, y2, C, R, W, theta)
    got = est.step(0.1, y2, u)
    assert np.allclose(est.x_prior, xp2, rtol=1e-12, atol=1e-14)
    assert np.allclose(est.P_prior, Pp2, rtol=1e-12, atol=1e-14)
    assert np.allclose(got, x2, rtol=1e-12, atol=1e-14)
    assert np.allclose(est.P, Pp2 @ D2, rtol=1e-12, atol=1e-14)
    # and θ changes the answer: the same step with θ = 0 differs
    x2_kf, _ = hand_update(xp2, Pp2, y2, C, R, W, 0.0)
    assert np.max(np.abs(x2 - x2_kf)) > 1e-4


def test_hand_computed_step_theta_positive_vdp():
    """Time update on the nonlinear model: RK4 state, Φ = T4(A h)^10 at x̂(k), B only in x."""
    model, Ts = VdpDuffing(), 0.01
    C = np.array([[1.0, 0, 0, 0], [0, 0, 1.0, 0]])
    Q, R, W = 1e-6 * np.eye(4), 1e-4 * np.eye(2), np.diag([1.0, 2.0, 1.0, 0.5])
    P0, x0, theta = 0.1 * np.eye(4), np.array([0.9, 0.1, 0.4, -0.1]), 2.0
    est = HInfinityKalmanFilter(model, ('x1', 'x3'), Ts, Q, R, W=W, theta=theta, P0=P0, x0=x0)
    y1, u, y2 = np.array([1.0, 0.5]), 0.3, np.array([1.001, 0.499])
    x1, D1 = hand_update(x0, P0, y1, C, R, W, theta)
    est.step(0.0, y1, 0.0)
    A = model.jacobian(x1)
    h = Ts / 10
    Phi = np.linalg.matrix_power(taylor4(A * h), 10)
    assert np.allclose(Phi, scipy.linalg.expm(A * Ts), rtol=0, atol=1e-12)   # RK4 Φ ≈ expm
    xp2 = rk4_integrate(model.rhs, 0.0, x1, u, Ts, 10)[1]
    Pp2 = Phi @ P0 @ D1 @ Phi.T + Q
    x2, D2 = hand_update(xp2, Pp2, y2, C, R, W, theta)
    got = est.step(Ts, y2, u)
    assert np.allclose(est.x_prior, xp2, rtol=1e-12, atol=1e-14)
    assert np.allclose(est.P_prior, Pp2, rtol=1e-10, atol=1e-15)
    assert np.allclose(got, x2, rtol=1e-9, atol=1e-12)
    assert np.allclose(est.P, Pp2 @ D2, rtol=1e-9, atol=1e-15)
    assert est.theta_fallbacks == 0
    # transition='expm' uses scipy's expm
    e = HInfinityKalmanFilter(model, ('x1', 'x3'), Ts, Q, R, W=W, theta=theta, P0=P0, x0=x0,
                              transition='expm')
    e.step(0.0, y1, 0.0)
    e.step(Ts, y2, u)
    Phe = scipy.linalg.expm(A * Ts)
    assert np.allclose(e.P_prior, Phe @ P0 @ D1 @ Phe.T + Q, rtol=1e-12, atol=1e-16)
    assert np.allclose(transition_matrix(A, Ts, 1), taylor4(A * Ts), rtol=0, atol=1e-15)


# ---------------------------------------------------------------- the validity condition
def test_condition_trips_for_too_large_theta():
    """P0 = I: P0⁻¹ − θI + CᵀR⁻¹C loses definiteness on unmeasured states for θ > 1."""
    model = VdpDuffing()
    kw = dict(Q=1e-8, R=1e-4, P0=1.0, x0=np.zeros(4))
    big = HInfinityKalmanFilter(model, ('x1', 'x3'), 0.01, theta=5.0, **kw)
    ref = HInfinityKalmanFilter(model, ('x1', 'x3'), 0.01, theta=0.0, **kw)
    y = np.array([1.0, 0.5])
    xb, xr = big.step(0.0, y, 0.0), ref.step(0.0, y, 0.0)
    assert big.theta_fallbacks == 1 and big.diagnostics()['last_theta_ok'] is False
    assert np.all(np.isfinite(xb)) and np.allclose(xb, xr, rtol=0, atol=1e-15)
    assert big.theta == 5.0                               # kept; checked again every step
    # set_theta refuses θ breaking the condition at the current P⁻, and θ < 0
    est = HInfinityKalmanFilter(model, ('x1', 'x3'), 0.01, theta=0.05, **kw)
    ok, reason = est.check_theta(5.0)
    assert not ok and 'positive definite' in reason
    with pytest.raises(ValueError, match='positive definite'):
        est.set_theta(5.0)
    with pytest.raises(ValueError, match='>= 0'):
        est.set_theta(-0.1)
    with pytest.raises(ValueError):
        est.set_theta(float('nan'))
    assert est.theta == 0.05
    est.set_theta(0.5)
    assert est.theta == 0.5
    assert est.check_theta(0.999)[0] and not est.check_theta(1.001)[0]   # bound 1 at P0 = I
    with pytest.raises(ValueError):
        HInfinityKalmanFilter(model, ('x1', 'x3'), 0.01, theta=-1.0, **kw)


def test_fallback_counts_in_a_run_and_estimate_stays_finite():
    model, Ts = VdpDuffing(), 0.01
    sim = PlantSimulator(model, (1, 0, 0.5, 0), Ts, 10, ('x1', 'x3'), 0.01, 0.01, seed=2)
    est = HInfinityKalmanFilter(model, ('x1', 'x3'), Ts, Q=1e-8, R=1e-4, theta=50.0, P0=1.0)
    u_prev = 0.0
    for _ in range(200):
        t = sim.t
        assert np.all(np.isfinite(est.step(t, sim.measure(), u_prev)))
        u_prev = 0.5 * np.sin(0.7 * t)
        sim.step(u_prev)
    assert est.theta_fallbacks > 0
    assert est.diagnostics()['theta_fallbacks'] == est.theta_fallbacks


# ---------------------------------------------------------------- VdP–Duffing convergence
VDP_TS, VDP_STEPS = 0.01, 2000          # 20 time units, RK4 1e-3 → 10 sub-steps
SIGMA = 0.01


@functools.lru_cache(maxsize=None)
def vdp_record(seed=11, dropout=0.0):
    """Open-loop run, u = 0.5 sin(0.7 t): true states, samples (None if dropped), u_prev."""
    model = VdpDuffing()
    sim = PlantSimulator(model, (1.0, 0.0, 0.5, 0.0), VDP_TS, 10, ('x1', 'x3'),
                         sigma_w=SIGMA, sigma_v=SIGMA, dropout=dropout, seed=seed)
    xs, rows, u_prev = np.empty((VDP_STEPS, 4)), [], 0.0
    for k in range(VDP_STEPS):
        t = sim.t
        xs[k] = sim.x
        rows.append((t, sim.measure(), u_prev))
        u_prev = 0.5 * np.sin(0.7 * t)
        assert sim.step(u_prev) is None
    return xs, tuple(rows)


def run_vdp(est, seed=11, dropout=0.0):
    xs, rows = vdp_record(seed, dropout)
    xh = np.array([est.step(t, y, u_prev) for t, y, u_prev in rows])
    return xs, xh


def vdp_filter(method, **kw):
    params = dict(Q=(SIGMA * VDP_TS) ** 2, R=SIGMA ** 2, P0=1.0, x0=np.zeros(4), substeps=10)
    params.update(kw)
    return make_estimator(method, VdpDuffing(), ('x1', 'x3'), VDP_TS, **params)


def rms_second_half(xs, xh):
    e = (xh - xs)[VDP_STEPS // 2:]
    return np.sqrt(np.mean(e ** 2, axis=0))


@pytest.mark.parametrize('method,theta', [('hinf_kf', 0.05), ('ekf', 0.0)])
def test_vdp_duffing_converges_from_wrong_initial_estimate(method, theta):
    """RMS of x2, x4 over the second half ≤ 0.03 (measured ≈ 0.002 and 0.001)."""
    est = vdp_filter(method, theta=theta)
    xs, xh = run_vdp(est)
    rms = rms_second_half(xs, xh)
    assert np.all(np.isfinite(xh))
    assert rms[1] <= 0.03 and rms[3] <= 0.03, rms
    assert np.all(rms <= 0.03), rms
    assert np.max(np.abs(xh[100:] - xs[100:])) <= 0.03       # converged within 1 time unit
    assert est.diagnostics()['theta_fallbacks'] == 0


def test_vdp_theta_positive_is_not_a_no_op():
    ref = vdp_filter('hinf_kf', theta=0.0)
    _, x0 = run_vdp(ref)
    est = vdp_filter('hinf_kf', theta=0.05)
    _, x5 = run_vdp(est)
    assert np.max(np.abs(x5 - x0)) > 1e-2            # the transient from P0 = I differs
    assert np.max(np.abs(x5 - x0)[VDP_STEPS // 2:]) > 1e-9
    assert np.trace(est.P) > np.trace(ref.P)         # the H∞ step inflates the covariance


def test_vdp_with_dropouts_still_converges():
    est = vdp_filter('hinf_kf', theta=0.05)
    xs, xh = run_vdp(est, dropout=0.2)
    assert 300 < est.updates_skipped < 500
    assert np.all(rms_second_half(xs, xh)[[1, 3]] <= 0.03)


# ---------------------------------------------------------------- dropout and bad inputs
def test_dropout_step():
    model = VdpDuffing()
    W = np.diag([1.0, 2.0, 1.0, 3.0])
    for theta in (0.0, 0.3):
        est = HInfinityKalmanFilter(model, ('x1', 'x3'), 0.01, Q=1e-6, R=1e-4, W=W,
                                    theta=theta, P0=0.1, x0=np.array([1.0, 0, 0.5, 0]))
        est.step(0.0, np.array([1.0, 0.5]), 0.0)
        x = est.step(0.01, None, 0.2)
        assert est.updates_skipped == 1
        assert np.array_equal(x, est.x_prior)                 # no measurement: x̂ = x̂⁻
        Pp = est.P_prior
        expect = Pp if theta == 0 else np.linalg.inv(np.linalg.inv(Pp) - theta * W)
        assert np.allclose(est.P, expect, rtol=1e-10, atol=0)  # D = (I − θWP⁻)⁻¹ still applies
        if theta > 0:
            assert np.trace(est.P) > np.trace(Pp)
    # first call may be a dropout too
    est = HInfinityKalmanFilter(model, ('x1', 'x3'), 0.01, Q=1e-6, R=1e-4, P0=0.1)
    assert np.array_equal(est.step(0.0, None, 0.0), np.zeros(4))
    ekf = FilterpyEKF(model, ('x1', 'x3'), 0.01, Q=1e-6, R=1e-4, P0=0.1)
    ekf.step(0.0, np.array([1.0, 0.5]), 0.0)
    assert np.array_equal(ekf.step(0.01, None, 0.0), ekf.x_prior)
    assert ekf.updates_skipped == 1


BAD_Y = [np.array([1.0]), np.array([1.0, 0.5, 0.2]), np.array([np.nan, 0.5]),
         np.array([1.0, np.inf]), 'x', [[1.0, 2.0], [3.0, 4.0]]]


@pytest.mark.parametrize('cls', [HInfinityKalmanFilter, FilterpyEKF])
@pytest.mark.parametrize('bad', BAD_Y, ids=range(len(BAD_Y)))
def test_bad_measurement_raises_and_keeps_state(cls, bad):
    model = VdpDuffing()
    kw = dict(Q=1e-6, R=1e-4, P0=0.1)
    a = cls(model, ('x1', 'x3'), 0.01, **kw)
    b = cls(model, ('x1', 'x3'), 0.01, **kw)
    for est in (a, b):
        est.step(0.0, np.array([1.0, 0.5]), 0.0)
    before = (a.x, a.P, a.x_prior, a.P_prior, a.steps)
    with pytest.raises(ValueError):
        a.step(0.01, bad, 0.1)
    for v, w in zip(before, (a.x, a.P, a.x_prior, a.P_prior, a.steps)):
        assert np.array_equal(v, w)
    assert a.rejected_inputs == 1
    with pytest.raises(ValueError):
        a.step(0.01, np.array([1.0, 0.5]), float('nan'))     # non-finite command too
    y = np.array([1.01, 0.49])
    assert np.array_equal(a.step(0.01, y, 0.1), b.step(0.01, y, 0.1))


@pytest.mark.parametrize('cls', [HInfinityKalmanFilter, FilterpyEKF])
def test_never_returns_nan(cls):
    """An absurd (finite) sample makes the propagation overflow: the estimate stays finite."""
    est = cls(VdpDuffing(), ('x1', 'x3'), 0.01, Q=1e-6, R=1e-4, P0=1.0)
    est.step(0.0, np.array([1.0, 0.5]), 0.0)
    with np.errstate(all='ignore'):
        for k in range(1, 20):
            y = np.array([1e150, -1e150]) if k < 5 else np.array([1.0, 0.5])
            x = est.step(0.01 * k, y, 0.0)
            assert np.all(np.isfinite(x)) and np.all(np.isfinite(est.P))
    assert est.nonfinite_events > 0


# ---------------------------------------------------------------- parameters and registry
def test_matrix_setters_validate():
    est = HInfinityKalmanFilter(VdpDuffing(), ('x1', 'x3'), 0.01, Q=1e-6, R=1e-4, P0=1.0)
    Q0, R0, W0 = est.Q, est.R, est.W
    for setter, bad in [(est.set_Q, np.ones((4, 4))),                 # singular
                        (est.set_Q, -np.eye(4)), (est.set_Q, np.eye(3)),
                        (est.set_Q, np.triu(np.ones((4, 4)))),        # not symmetric
                        (est.set_R, [[1.0, 2.0], [2.0, 1.0]]),        # indefinite
                        (est.set_R, [1e-4, np.nan]), (est.set_R, 'a'),
                        (est.set_W, np.zeros((4, 4))), (est.set_W, np.eye(2))]:
        with pytest.raises(ValueError):
            setter(bad)
    assert np.array_equal(est.Q, Q0) and np.array_equal(est.R, R0) and np.array_equal(est.W, W0)
    assert not est.check_R(np.eye(3))[0] and 'must be' in est.check_Q(-1.0)[1]
    est.set_Q([1e-6, 2e-6, 1e-6, 2e-6])
    est.set_R(4e-4)
    est.set_W(2.0)
    assert np.array_equal(est.Q, np.diag([1e-6, 2e-6, 1e-6, 2e-6]))
    assert np.array_equal(est.R, 4e-4 * np.eye(2)) and np.array_equal(est.W, 2.0 * np.eye(4))
    with pytest.raises(ValueError):
        HInfinityKalmanFilter(VdpDuffing(), ('x1', 'x9'), 0.01, Q=1e-6, R=1e-4)
    with pytest.raises(ValueError):
        HInfinityKalmanFilter(VdpDuffing(), ('x1', 'x3'), 0.0, Q=1e-6, R=1e-4)
    with pytest.raises(ValueError):
        FilterpyEKF(VdpDuffing(), ('x1', 'x3'), 0.01, Q=1e-6, R=1e-4, theta=0.1)


def test_make_estimator_registry():
    model = VdpDuffing()
    a = make_estimator('hinf_kf', model, ('x1', 'x3'), 0.01, Q=1e-6, R=1e-4, theta=0.02)
    b = make_estimator('ekf', model, ('x1', 'x3'), 0.01, Q=1e-6, R=1e-4)
    assert isinstance(a, HInfinityKalmanFilter) and a.theta == 0.02
    assert isinstance(b, FilterpyEKF)
    assert {'hinf_kf', 'ekf', 'flatness_observer'} <= set(ESTIMATORS)
    with pytest.raises(ValueError, match='unknown estimator'):
        make_estimator('ukf', model, ('x1', 'x3'), 0.01)
    if importlib.util.find_spec('mems_control.numerics.estimators.flatness_observer') is not None:
        assert callable(ESTIMATORS['flatness_observer']())     # resolved lazily
    else:
        with pytest.raises(ValueError, match='not available'):
            make_estimator('flatness_observer', model, ('x1',), 0.01)
    for est in (a, b):
        d = est.diagnostics()
        assert {'steps', 'theta', 'theta_fallbacks', 'updates_skipped'} <= set(d)


def test_core_does_not_import_rclpy():
    code = ('import sys, mems_control.numerics.estimators as e, '
            'mems_control.numerics.estimators.hinf_kf, '
            'mems_control.numerics.estimators.ekf; assert "rclpy" not in sys.modules')
    subprocess.run([sys.executable, '-c', code], check=True)


def test_predict_ahead_gives_bit_identical_steps_and_is_dropped_when_stale():
    """`predict_ahead(t, u)` before `step(t, y, u)` changes nothing, bit for bit.

    Over a run with dropouts the step then does no time update of its own; a prediction for
    another t or u, or made before Q changed or a reset, is not used (the step redoes the
    time update): the same x̂, P and counters as without.
    """
    _, rows = vdp_record(seed=5, dropout=0.2)
    ref, ahead = vdp_filter('hinf_kf', theta=0.02), vdp_filter('hinf_kf', theta=0.02)
    in_step, updates_in_step = [False], []
    time_update = ahead._time_update

    def counted(t, u):
        if in_step[0]:
            updates_in_step.append(t)
        return time_update(t, u)
    ahead._time_update = counted
    rng = np.random.default_rng(3)
    Q2 = np.eye(4) * (2 * SIGMA * VDP_TS) ** 2
    used, started = 0, 0
    for k, (t, y, u_prev) in enumerate(rows):
        if k in (150, 300):          # predicted, then Q changes / the filter is reset
            ahead.predict_ahead(t, u_prev)
            for est in (ref, ahead):
                est.set_Q(Q2) if k == 150 else est.reset()
        else:
            case = rng.integers(4)
            if case == 0:
                ahead.predict_ahead(t, u_prev)             # used
                used += ahead._started       # before the first step: nothing to predict
            elif case == 1:
                ahead.predict_ahead(t + VDP_TS, u_prev)    # another sample: redone
            elif case == 2:
                ahead.predict_ahead(t, u_prev + 0.1)       # another command: redone
        started += ref._started
        in_step[0] = True
        a, b = ref.step(t, y, u_prev), ahead.step(t, y, u_prev)
        in_step[0] = False
        assert np.array_equal(a, b), k
        assert np.array_equal(ref.P, ahead.P) and np.array_equal(ref.P_prior, ahead.P_prior)
    assert ref.diagnostics() == ahead.diagnostics()
    assert used > 100 and len(updates_in_step) == started - used


def test_one_weight_check_for_filters_and_controllers():
    """`weights.weight_matrix` shapes and checks every weight the same way.

    A scalar, n diagonal entries, n² row-major entries or n×n; refused (with the reason) when
    asymmetric, not positive definite, non-finite or of another size; the H∞ controller's Q
    and the adaptive controller's Q1/Q2 go through it too.
    """
    from mems_control.numerics.controllers.adaptive_fuzzy import AdaptiveFuzzyController
    from mems_control.numerics.controllers.hinf import HInfController
    from mems_control.config.actuator_cases import DEFAULTS, make_reference
    from mems_control.numerics.estimators.flatness_observer import feedback_gain, observer_gain
    from mems_control.numerics.setpoints import FlatSetpoint, Reference
    from mems_control.numerics.weights import weight_matrix
    M = np.array([[2.0, 0.5], [0.5, 1.0]])
    for given in (M, M.ravel(), M.tolist()):
        assert np.array_equal(weight_matrix('Q', given, 2), M)
    assert np.array_equal(weight_matrix('Q', 3.0, 2), 3.0 * np.eye(2))
    assert np.array_equal(weight_matrix('Q', [1.0, 2.0], 2), np.diag([1.0, 2.0]))
    for bad, words in (([[1.0, 0.5], [0.0, 1.0]], 'symmetric'),
                       ([[1.0, 2.0], [2.0, 1.0]], 'positive definite'),
                       ([1.0, np.nan], 'finite'), ([1.0, 2.0, 3.0], '2 diagonal entries'),
                       ('abc', 'numeric')):
        with pytest.raises(ValueError, match=words):
            weight_matrix('Q', bad, 2)
    assert np.array_equal(weight_matrix('P', np.diag([1.0, 0.0]), 2, allow_psd=True),
                          np.diag([1.0, 0.0]))
    model = VdpDuffing()
    sp = FlatSetpoint(model, Reference('sines', 0.0, [0.5], [0.5], [0.0]))
    with pytest.raises(ValueError, match='Q must be symmetric'):
        HInfController(model, sp, np.triu(np.ones((4, 4))) + np.eye(4))
    assert np.array_equal(HInfController(model, sp, 2.0).Q, 2.0 * np.eye(4))   # a scalar too
    K = feedback_gain(DEFAULTS['gains']['K_poles'])
    K_o = observer_gain(DEFAULTS['gains']['Ko_poles'])
    cfg = dict(DEFAULTS['controller'], Q1=np.triu(np.ones((3, 3))) + np.eye(3))
    with pytest.raises(ValueError, match='Q1 must be symmetric'):   # was symmetrized silently
        AdaptiveFuzzyController.from_config(make_reference(DEFAULTS), K, K_o, cfg)
