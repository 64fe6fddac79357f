"""The numba-compiled kernels against their reference paths, seeded inputs.

Tolerances, stated:
* RK4 period kernels (`mems_sim.models.equations`): bit-identical compiled vs plain Python.
* `small_eig.eig_real` vs LAPACK dgeev: largest real part and largest |Re| within
  1e-12·max(1, ‖A‖_max·n).
* Riccati (`riccati.kernels`): the assembled H3 bit-identical to the reference's S·v for one
  input; Newton–Kleinman + verification from the same start: the same verdicts and step
  count, P and K within 1e-12 relative (Frobenius).
* H∞ KF (`hinf_kf_kernels`): Φ and P⁻ within 1e-12 relative of the numpy path; x̂ and P of
  the measurement update within 1e-15·cond(N)·cond(P⁻) relative (~5 eps times the
  conditioning; the random draws reach cond ~1e3–1e4, the loop's filter far less).
* Closed loop (40 time units of vdp_duffing): x, x̂, u within 1e-12 relative (max over the
  run, relative to the largest value), the same solver and filter counters, metrics within
  1e-12 relative.
Skipped where numba is not importable (the plain path is then the only one).
"""
import math
import os
import subprocess
import sys

import numpy as np
import pytest

from mems_sim import jit

pytestmark = pytest.mark.skipif(not jit.AVAILABLE, reason='numba not importable here')

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def rel(a, b):
    return float(np.linalg.norm(np.asarray(a) - np.asarray(b))
                 / max(np.linalg.norm(np.asarray(b)), 1e-300))


def spd(rng, n, scale=1.0):
    M = rng.standard_normal((n, n))
    return scale * (M @ M.T + 0.1 * np.eye(n))


# ----------------------------------------------------------------------------- RK4
def test_vdp_duffing_rk4_kernel_bit_identical_to_plain_python():
    from mems_sim.models.equations import vdp_duffing_rk4 as k
    rng = np.random.default_rng(11)
    overflow = 0
    for i in range(3000):
        x = rng.uniform(-3, 3, 4) * (1e40 if i % 97 == 0 else 1.0)
        d = rng.normal(0, 0.3, 4)
        c = (-0.5, 1.21, float(rng.uniform(0.2, 1.5)), -0.3, float(rng.uniform(0.1, 2.0)),
             bool(i % 3 == 0), 0.7)
        args = (float(rng.uniform(0, 50)), x, float(rng.uniform(-40, 40)),
                float(rng.choice([0.01, 0.003, 0.2])), int(rng.integers(1, 12)), d, bool(i % 2),
                c, False)
        try:
            ref = k.py_func(*args)
        except OverflowError:           # Python's float ** raises where the kernel gives inf
            overflow += 1
            assert k(*args)[1] is False
            continue
        got = k(*args)
        assert got[1] == ref[1]
        if ref[1]:
            assert got == ref, (args, got, ref)       # floats compared exactly
    assert overflow > 0, 'the sample must include overflowing states'


def test_microactuator_rk4_kernel_bit_identical_to_plain_python():
    from mems_sim.models.equations import microactuator_rk4 as k
    rng = np.random.default_rng(12)
    stopped = 0
    for i in range(3000):
        x = np.array([rng.uniform(0.2, 0.99), rng.uniform(-1, 3), rng.uniform(0, 2.5)])
        args = (float(rng.uniform(0, 10)), x, float(rng.uniform(0, 4)),
                float(rng.choice([0.01, 0.2])), int(rng.integers(1, 12)), rng.normal(0, 0.1, 3),
                bool(i % 2), (float(-2.0 * rng.uniform(0, 3)), float(rng.uniform(0.1, 3))),
                bool(i % 3))
        ref, got = k.py_func(*args), k(*args)
        assert got == ref, (args, got, ref)
        stopped += not ref[1]
    assert stopped > 10, 'the sample must include contact events'


# ----------------------------------------------------------------------------- eig
def test_eig_real_matches_lapack_on_random_matrices():
    from mems_control.numerics.riccati.small_eig import eig_real
    rng = np.random.default_rng(13)
    complex_pairs = 0
    for i in range(4000):
        n = int(rng.integers(1, 9))
        A = rng.standard_normal((n, n)) * 10.0 ** rng.uniform(-3, 3)
        if i % 5 == 0:
            A = np.triu(A)
        wr, wi, ok = eig_real(A)
        assert ok
        ref = np.linalg.eigvals(A)
        scale = max(1.0, float(np.abs(A).max()) * n)
        assert abs(wr.max() - ref.real.max()) <= 1e-12 * scale
        assert abs(np.abs(wr).max() - np.abs(ref.real).max()) <= 1e-12 * scale
        assert abs(np.sort(wi) - np.sort(ref.imag)).max() <= 1e-12 * scale
        complex_pairs += bool(np.any(wi != 0))
    assert complex_pairs > 1000


# ----------------------------------------------------------------------------- Riccati
def vdp_problem(rng):
    from mems_sim.models import VdpDuffing
    jacobian = VdpDuffing().jacobian
    return jacobian(rng.uniform(-1.5, 1.5, 4)), np.array([[0.0], [0.0], [0.0], [1.0]])


def test_assemble_hamiltonian_equals_the_reference_buffer():
    from mems_control.numerics.riccati.per_tick import PerTickRiccatiSolver
    from mems_control.numerics.riccati.kernels import assemble_hamiltonian
    rng = np.random.default_rng(14)
    for _ in range(200):
        A, B = vdp_problem(rng)
        Q = spd(rng, 4)
        r, rho = float(rng.uniform(0.005, 1.0)), float(rng.uniform(1.0, 20.0))
        with jit.reference_path():
            s = PerTickRiccatiSolver()
            s.solve(A, B, Q, r, rho)
        H3 = np.empty_like(s._H3)
        finite, qn = assemble_hamiltonian(A, B, Q, r, 1.0 / (rho * rho), H3)
        assert finite and np.array_equal(H3, s._H3)
        assert qn == pytest.approx(math.sqrt(float(np.vdot(Q, Q))), rel=1e-15)
    A[1, 1] = math.inf
    assert not assemble_hamiltonian(A, B, Q, 0.1, 0.0, H3)[0]
    A[1, 1] = 1e200                              # overflowing sum of squares: non-finite too
    assert not assemble_hamiltonian(A, B, Q, 0.1, 0.0, H3)[0]


def test_newton_verify_equals_newton_and_fast_verify():
    from mems_control.numerics.riccati.care import PSD_RTOL, STAB_RTOL
    from mems_control.numerics.riccati.kernels import newton_verify
    from mems_control.numerics.riccati.per_tick import PerTickRiccatiSolver
    rng = np.random.default_rng(15)
    verdicts = set()
    for i in range(300):
        A, B = vdp_problem(rng)
        Q, r = np.eye(4), 0.01
        rho = float(rng.choice([6.0, 2.0, 1.2, 0.6]))     # low rho: indefinite / failing
        with jit.reference_path():
            s = PerTickRiccatiSolver(fallback=False)
            s.solve(A, B, Q, r, rho)
            P_start = s._P if s._P is not None else np.eye(4)
            P0 = P_start + 1e-3 * (i % 4) * spd(rng, 4) / 4.0
            warm = bool(i % 2)
            s._den = 50.0 if warm else 0.0
            den0 = s._den
            qn = 2.0
            np.copyto(s._Pv, P0)
            conv, res, k = s._newton(qn, warm=warm)
            ref = s._fast_verify(A, B, r, res, 'x', k) if conv else None
        got = newton_verify(s._H3, np.ascontiguousarray(P0), warm, den0, qn, s.tol,
                            s.newton_target, s.max_newton, PSD_RTOL, STAB_RTOL, B, r)
        assert got[0] == conv and got[2] == k
        if not conv:
            verdicts.add('no convergence')
            continue
        _, res_c, _, _, P, K, psd, stable, min_eig, max_re = got
        assert (psd, stable) == (ref.psd, ref.stable)
        verdicts.add((psd, stable))
        assert rel(P, ref.P) <= 1e-12 and rel(K, ref.K) <= 1e-12
        assert abs(res_c - res) <= 1e-12 * max(res, 1e-300) or abs(res_c - res) <= 1e-15
        assert min_eig == pytest.approx(ref.min_eig_P, rel=1e-9, abs=1e-12)
        assert max_re == pytest.approx(ref.max_real_closed_loop, rel=1e-9, abs=1e-12)
    assert (True, True) in verdicts and len(verdicts) >= 2, verdicts


def test_per_tick_solver_sequence_same_on_both_paths():
    from mems_control.numerics.riccati.per_tick import PerTickRiccatiSolver
    from mems_sim.models import VdpDuffing
    jacobian = VdpDuffing().jacobian
    x = np.array([1.0, 0.5, 0.3, -0.2])
    runs = []
    for use_reference in (False, True):
        with jit.reference_path(use_reference):
            s = PerTickRiccatiSolver()
            sols = []
            for k in range(400):
                A = jacobian(x + 0.4 * math.sin(0.05 * k) * np.ones(4))
                B = np.array([[0.0], [0.0], [0.0], [math.cos(0.03 * k)]])   # crosses zero
                sols.append(s.solve(A, B, np.eye(4), 0.01, 6.0))
            runs.append((sols, (s.fast_ok, s.fallbacks, s.failures, s.newton_steps,
                                s.schur_solves)))
    (fast, cf), (ref, cr) = runs
    assert cf == cr
    assert cr[2] > 0 and cr[0] > 300, cr             # infeasible ticks near B = 0 included
    for a, b in zip(fast, ref):
        assert (a.ok, a.method, a.psd, a.stable, a.iterations) == (b.ok, b.method, b.psd,
                                                                   b.stable, b.iterations)
        if b.P is not None:
            assert rel(a.P, b.P) <= 1e-12


# ----------------------------------------------------------------------------- H-inf KF
def test_rk4_transition_and_covariance_update_match_numpy():
    from mems_control.numerics.estimators.hinf_kf import transition_matrix
    from mems_control.numerics.estimators.hinf_kf_kernels import (covariance_time_update,
                                                                  rk4_transition)
    rng = np.random.default_rng(17)
    for i in range(300):
        n = int(rng.integers(1, 7))
        A = rng.standard_normal((n, n)) * 3.0
        Ts, sub = float(rng.choice([0.01, 0.1])), int(rng.integers(1, 13))
        Phi = transition_matrix(A, Ts, sub)
        assert rel(rk4_transition(A, Ts, sub), Phi) <= 1e-12
        P, Q = spd(rng, n), spd(rng, n, 1e-3)
        ref = Phi @ P @ Phi.T + Q
        ref = 0.5 * (ref + ref.T)
        got, finite = covariance_time_update(A, P, Q, Ts, sub)
        assert finite and rel(got, ref) <= 1e-12 and np.array_equal(got, got.T)
    P[0, 0] = math.nan
    assert not covariance_time_update(A, P, Q, Ts, sub)[1]


def make_filter(theta, C=('x1', 'x3')):
    from mems_control.numerics.estimators.hinf_kf import HInfinityKalmanFilter
    from mems_sim.models import make_model
    return HInfinityKalmanFilter(make_model('vdp_duffing'), C, 0.01, 1e-4 * np.eye(4),
                                 1e-3 * np.eye(len(C)), theta=theta)


@pytest.mark.parametrize('theta', [0.0, 0.05, 1.0])
def test_measurement_update_matches_the_reference(theta):
    from mems_control.numerics.estimators.hinf_kf_kernels import measurement_update
    rng = np.random.default_rng(18)
    f = make_filter(theta)
    refused = 0
    for _ in range(300):
        P_prior = spd(rng, 4, float(rng.choice([1e-4, 1e-2, 1.0])))
        x_prior, y = rng.standard_normal(4), rng.standard_normal(2)
        f.theta_fallbacks = 0
        with jit.reference_path():
            x_ref, P_ref = f._measurement_update(x_prior, P_prior, y)
        x, P, innov, ok = measurement_update(x_prior, P_prior, y, f.C_index, f._W, theta,
                                             f._Rinv)
        if f.theta_fallbacks:                      # the reference fell back to θ = 0
            assert not ok
            refused += 1
            continue
        assert ok
        L = np.linalg.cholesky(P_prior)
        CL = L[f.C_index]
        N = np.eye(4) - theta * L.T @ f._W @ L + CL.T @ f._Rinv @ CL
        tol = 1e-15 * np.linalg.cond(N) * np.linalg.cond(P_prior)    # ~5 eps · conditioning
        assert rel(x, x_ref) <= tol and rel(P, P_ref) <= tol and np.array_equal(P, P.T)
        assert np.array_equal(innov, y - x_prior[f.C_index])
    assert (refused > 0) == (theta == 1.0)
    bad = -np.eye(4)                               # P⁻ not positive definite: refused
    assert not measurement_update(x_prior, bad, y, f.C_index, f._W, theta, f._Rinv)[3]


# ----------------------------------------------------------------------------- loop
def test_closed_loop_on_both_paths_agrees_with_the_same_counters():
    from mems_control.tools.bench.problems import build_core
    from mems_control.loop.closed_loop import run_loop
    from mems_control.loop.metrics import run_metrics
    outs, counters = [], []
    for use_reference in (False, True):
        with jit.reference_path(use_reference):
            _, (sim, est, ctrl, steps) = build_core(duration=40.0)
            outs.append(run_loop(sim, est, ctrl, steps))
            s = ctrl.solver
            counters.append((s.fast_ok, s.fallbacks, s.failures, s.newton_steps,
                             s.schur_solves, ctrl.infeasible_ticks, est.theta_fallbacks,
                             est.covariance_repairs, est.nonfinite_events))
    assert counters[0] == counters[1]
    fast, ref = outs
    assert len(fast['t']) == len(ref['t']) == 4000
    # x_d too: the setpoint is that of the estimated model (the estimate's parameters)
    for key in ('x', 'x_hat', 'u', 'x_d'):
        err = np.max(np.abs(fast[key] - ref[key])) / np.max(np.abs(ref[key]))
        assert err <= 1e-12, (key, err)
    names = ('x1', 'x2', 'x3', 'x4')
    mf, mr = (run_metrics(names, o['t'], o['x'], o['x_hat'], o['x_d'], o['u']) for o in outs)
    for group in ('rms_tracking_error', 'rms_estimation_error'):
        for nm in names:
            assert mf[group][nm] == pytest.approx(mr[group][nm], rel=1e-12)
    assert mf['max_abs_voltage'] == pytest.approx(mr['max_abs_voltage'], rel=1e-12)


def test_mems_numba_0_selects_the_plain_path():
    code = ('import mems_sim.jit as j, mems_sim.models.equations as k, sys; '
            'print(j.AVAILABLE, j.ENABLED, "numba" in sys.modules, '
            'k.vdp_duffing_rk4 is k.vdp_duffing_rk4.py_func)')
    env = dict(os.environ, MEMS_NUMBA='0', PYTHONPATH=ROOT)
    out = subprocess.run([sys.executable, '-c', code], env=env, capture_output=True, text=True,
                         timeout=60, check=True).stdout.split()
    assert out == ['False', 'False', 'False', 'True']
