"""Tests for mems_control.numerics.riccati: CARE (6.111), (6.80), rho_min, per-tick solver.

Tolerances: residual <= 1e-9 (relative, as riccati_residual); agreement with
scipy <= 1e-8 relative (Frobenius); per-tick vs robust <= 1e-9 relative.
All randomness is seeded.
"""

import math

import numpy as np
import pytest
import scipy.linalg as sla

from mems_control.numerics.riccati.care import (
    CareSolution,
    hinf_G,
    hinf_gain,
    riccati_residual,
    solve_hinf_care,
)
from mems_control.numerics.riccati.per_tick import PerTickRiccatiSolver
from mems_control.numerics.riccati.rho_min import hamiltonian_test, rho_min

TOL = 1e-9


def rel(X, Y):
    return float(np.linalg.norm(X - Y) / max(np.linalg.norm(Y), 1e-300))


def random_case(rng, n=4, m=1):
    A = rng.standard_normal((n, n))
    B = rng.standard_normal((n, m))
    M = rng.standard_normal((n, n))
    Q = M.T @ M + np.eye(n)
    r = float(rng.uniform(0.01, 1.0))
    return A, B, Q, r


@pytest.fixture(scope="module")
def random_cases():
    """20 random stabilizable cases with rho = 1.5 rho_min (full criterion).

    Draws with rho_min > 50 (nearly uncontrollable (A, B): ||P|| ~ 1e5, where
    two correct solvers legitimately differ by ~cond * 1e-16) are skipped.
    """
    rng = np.random.default_rng(20240611)
    cases = []
    while len(cases) < 20:
        A, B, Q, r = random_case(rng, m=1 + len(cases) % 2)
        rm = rho_min(A, B, Q, r, rel_tol=1e-2)
        assert rm.feasible_at_hi  # random (A, B) is controllable
        if rm.rho_min > 50:
            continue
        rho = 1.5 * rm.rho_min if rm.rho_min > 0 else 1.0
        cases.append((A, B, Q, r, rho))
    return cases


# --------------------------------------------------------------------------
# VdP-Duffing Jacobian family
# --------------------------------------------------------------------------
G1, G2, OM, KC, DL = 0.5, 0.3, 1.1, 0.8, 0.8


def vdp_jacobian(x):
    x1, x2, x3, _ = x
    return np.array([
        [0.0, 1.0, 0.0, 0.0],
        [-2 * G1 * x1 * x2 - OM ** 2 - KC, -G1 * (x1 ** 2 - 1), KC, 0.0],
        [0.0, 0.0, 0.0, 1.0],
        [KC, 0.0, -3 * DL * x3 ** 2 - KC, -G2],
    ])


# --------------------------------------------------------------------------
# building blocks
# --------------------------------------------------------------------------
def test_hinf_G_and_gain():
    B = np.array([1.0, 2.0, 0.0])
    G = hinf_G(B, 0.5, 2.0)
    expected = 4.0 * np.outer(B, B) - 0.25 * np.eye(3)
    np.testing.assert_allclose(G, expected, rtol=0, atol=1e-15)
    L = np.array([[1.0], [0.0], [1.0]])
    np.testing.assert_allclose(hinf_G(B, 0.5, 2.0, L), 4.0 * np.outer(B, B) - 0.25 * L @ L.T,
                               atol=1e-15)
    np.testing.assert_allclose(hinf_G(B, 0.5, math.inf), 4.0 * np.outer(B, B), atol=1e-15)
    P = np.diag([1.0, 2.0, 3.0])
    np.testing.assert_allclose(hinf_gain(B, 0.5, P), [[2.0, 8.0, 0.0]])


def test_residual_scalar_closed_form():
    # 2 a p + q - g p^2 = 0, stabilizing root p = (a + sqrt(a^2 + g q)) / g
    a, q, r, rho = 1.0, 2.0, 0.5, 1.0
    g = 2 / r - 1 / rho ** 2
    p = (a + math.sqrt(a * a + g * q)) / g
    assert riccati_residual([[a]], [[p]], [[q]], [[g]]) < 1e-15
    assert riccati_residual([[a]], [[1.01 * p]], [[q]], [[g]]) > 1e-3
    sol = solve_hinf_care([[a]], [1.0], [[q]], r, rho)
    assert sol.ok and abs(sol.P[0, 0] - p) <= 1e-12 * p
    assert sol.max_real_closed_loop == pytest.approx(-math.sqrt(a * a + g * q), rel=1e-12)
    # control-only loop a - (1/r) b^2 p, and the gain (6.112)
    assert sol.K[0, 0] == pytest.approx(p / r, rel=1e-12)
    assert sol.eig_control[0].real == pytest.approx(a - p / r, rel=1e-12)


# --------------------------------------------------------------------------
# robust solve
# --------------------------------------------------------------------------
def test_random_cases_residual(random_cases):
    for A, B, Q, r, rho in random_cases:
        sol = solve_hinf_care(A, B, Q, r, rho)
        assert sol.ok, sol.message
        assert sol.psd and sol.stable and sol.max_real_closed_loop < 0 and sol.min_eig_P >= 0
        # independent residual check with G rebuilt by hand
        G = (2 / r) * B @ B.T - np.eye(4) / rho ** 2
        assert riccati_residual(A, sol.P, Q, G) <= TOL
        assert sol.residual <= TOL
        np.testing.assert_array_equal(sol.P, sol.P.T)
        assert sol.eig_control.shape == (4,)


def test_agreement_with_scipy(random_cases):
    """Robust solve and the per-tick (Schur/Newton) path both match scipy."""
    for A, B, Q, r, rho in random_cases:
        m = B.shape[1]
        R = np.diag([r / 2] * m + [-rho ** 2] * 4)
        Ps = sla.solve_continuous_are(A, np.hstack([B, np.eye(4)]), Q, R)
        assert np.linalg.eigvalsh(Ps)[0] > 0  # scipy's P is valid here
        sol = solve_hinf_care(A, B, Q, r, rho)
        assert rel(sol.P, Ps) <= 1e-8
        fast = PerTickRiccatiSolver().solve(A, B, Q, r, rho)  # cold: ordered Schur (+Newton)
        assert fast.ok and fast.method.startswith("schur")
        assert rel(fast.P, Ps) <= 1e-8


def test_lqr_case_against_scipy():
    rng = np.random.default_rng(7)
    A, B, Q, r = random_case(rng, m=2)
    Ps = sla.solve_continuous_are(A, B, Q, (r / 2) * np.eye(2))
    sol = solve_hinf_care(A, B, Q, r, math.inf)
    assert sol.ok and rel(sol.P, Ps) <= 1e-8
    assert rel(PerTickRiccatiSolver().solve(A, B, Q, r, math.inf).P, Ps) <= 1e-8
    # very large rho approaches LQR
    assert rel(solve_hinf_care(A, B, Q, r, 1e6).P, Ps) <= 1e-6


def test_custom_L_and_multi_input():
    rng = np.random.default_rng(11)
    A, B, Q, r = random_case(rng, n=3, m=2)
    L = rng.standard_normal((3, 2))
    rho = 5.0 * rho_min(A, B, Q, r, L=L, rel_tol=1e-2).rho_min
    sol = solve_hinf_care(A, B, Q, r, rho, L=L)
    assert sol.ok
    G = (2 / r) * B @ B.T - L @ L.T / rho ** 2
    assert riccati_residual(A, sol.P, Q, G) <= TOL
    fast = PerTickRiccatiSolver().solve(A, B, Q, r, rho, L=L)
    assert fast.ok and rel(fast.P, sol.P) <= 1e-9


def test_indefinite_scalar_detected():
    """a=1, b=1, q=1, r=1: g = 2 - 1/rho^2 < 0 for rho < 1/sqrt(2).

    The stabilizing root is then negative.
    """
    a, q, r, rho = 1.0, 1.0, 1.0, 0.65
    g = 2 / r - 1 / rho ** 2
    assert g < 0 and a * a + g * q > 0
    p_stab = (a + math.sqrt(a * a + g * q)) / g
    assert p_stab < 0
    # scipy silently returns this indefinite stabilizing P
    Ps = sla.solve_continuous_are([[a]], [[1.0, 1.0]], [[q]], np.diag([r / 2, -rho ** 2]))
    assert Ps[0, 0] == pytest.approx(p_stab, rel=1e-10)
    sol = solve_hinf_care([[a]], [1.0], [[q]], r, rho)
    assert not sol.ok and not sol.psd and sol.stable
    assert sol.min_eig_P == pytest.approx(p_stab, rel=1e-10)
    assert "indefinite" in sol.message
    # (6.80) holds here: necessary, not sufficient
    assert hamiltonian_test([[a]], [1.0], [[q]], r, rho).ok


def test_indefinite_4x4_found_below_rho_min():
    """Seeded 4x4 system, hamiltonian bound ~3.0 < rho_min ~11.7.

    For rho between the two scipy returns a stabilizing, small-residual but indefinite P; we
    must flag it.
    """
    rng = np.random.default_rng(4)
    A, B, Q, r = random_case(rng)
    rm = rho_min(A, B, Q, r).rho_min
    found = 0
    for rho in rm * np.linspace(0.3, 0.99, 60):
        R = np.diag([r / 2] + [-rho ** 2] * 4)
        try:
            Ps = sla.solve_continuous_are(A, np.hstack([B, np.eye(4)]), Q, R)
        except np.linalg.LinAlgError:
            continue
        G = hinf_G(B, r, rho)
        stab = np.max(np.linalg.eigvals(A - G @ Ps).real) < 0
        if stab and riccati_residual(A, Ps, Q, G) < 1e-10 and np.linalg.eigvalsh(Ps)[0] < -1e-6:
            found += 1
            sol = solve_hinf_care(A, B, Q, r, rho)
            assert not sol.ok and not sol.psd and sol.stable, sol.message
            assert sol.min_eig_P < 0
    assert found >= 10


def test_imaginary_axis_no_raise():
    """Hamiltonian eigenvalues on the imaginary axis for rho = 0.5, a = b = q = r = 1.

    (6.80) fails.
    """
    ht = hamiltonian_test([[1.0]], [1.0], [[1.0]], 1.0, 0.5)
    assert not ht.ok and ht.min_dist < 1e-12
    sol = solve_hinf_care([[1.0]], [1.0], [[1.0]], 1.0, 0.5)  # scipy returns garbage ~1e16
    assert isinstance(sol, CareSolution) and not sol.ok and sol.message


def test_unstabilizable_not_ok():
    A = np.diag([1.0, -1.0])
    B = np.array([0.0, 1.0])
    sol = solve_hinf_care(A, B, np.eye(2), 0.1, math.inf)
    assert not sol.ok and sol.message


@pytest.mark.parametrize("bad", [
    dict(A=np.ones((3, 4))),
    dict(B=np.ones(3)),
    dict(Q=np.array([[1.0, 2.0], [0.0, 1.0]])),  # not symmetric
    dict(Q=np.diag([1.0, -1.0])),  # not PSD
    dict(r=0.0),
    dict(r=-1.0),
    dict(rho=0.0),
    dict(rho=float("nan")),
    dict(A=np.array([[np.nan, 0.0], [0.0, 1.0]])),
    dict(L=np.ones((3, 1))),
])
def test_input_validation(bad):
    args = dict(A=np.eye(2), B=np.ones(2), Q=np.eye(2), r=1.0, rho=2.0, L=None)
    args.update(bad)
    with pytest.raises(ValueError):
        solve_hinf_care(**args)


# --------------------------------------------------------------------------
# rho_min
# --------------------------------------------------------------------------
def test_rho_min_scalar_unstable_closed_form():
    a, q, r = 1.0, 1.0, 0.5
    res = rho_min([[a]], [1.0], [[q]], r, rel_tol=1e-4)
    assert res.feasible_at_hi
    assert res.rho_min == pytest.approx(math.sqrt(r / 2), rel=2e-4)
    lo, hi = res.bracket
    assert lo <= math.sqrt(r / 2) <= hi * (1 + 1e-12)
    # (6.80)-only bound: a^2 + g q > 0 <=> rho > 1/sqrt(2/r + a^2/q)
    assert res.hamiltonian_rho_min == pytest.approx(1 / math.sqrt(2 / r + a * a / q), rel=2e-4)
    assert res.hamiltonian_rho_min <= res.rho_min


def test_rho_min_scalar_stable_equals_hamiltonian_bound():
    a, q, r = -1.0, 1.0, 0.5
    res = rho_min([[a]], [1.0], [[q]], r, rel_tol=1e-4)
    closed = 1 / math.sqrt(2 / r + a * a / q)  # below sqrt(r/2): stable plant
    assert res.rho_min == pytest.approx(closed, rel=2e-4)
    assert res.hamiltonian_rho_min == pytest.approx(closed, rel=2e-4)


def test_rho_min_brackets_true_bound_4x4():
    rng = np.random.default_rng(5)
    for _ in range(3):
        A, B, Q, r = random_case(rng)
        res = rho_min(A, B, Q, r, rel_tol=1e-3)
        assert res.feasible_at_hi and 0 < res.rho_min < math.inf
        assert solve_hinf_care(A, B, Q, r, 1.01 * res.rho_min).ok
        assert not solve_hinf_care(A, B, Q, r, 0.99 * res.rho_min).ok
        assert res.hamiltonian_rho_min <= res.rho_min
        lo, hi = res.bracket
        assert lo < hi and hi / lo <= 1 + 1e-3 + 1e-12 and hi == res.rho_min


def test_rho_min_infeasible():
    res = rho_min(np.diag([1.0, -1.0]), [0.0, 1.0], np.eye(2), 0.5)
    assert res.rho_min == math.inf and not res.feasible_at_hi


def test_fast_rho_min_equals_the_scipy_bisection():
    """fast=True gives the plain bisection's bound, with a bracket that scipy confirms.

    fast=True bisects on the per-tick solver and checks the final bracket with scipy; the
    bound agrees to its tolerance on random 4x4 cases and on the MEMS model's Jacobians, lo
    infeasible and hi feasible.
    """
    from mems_sim.models import make_model
    rng = np.random.default_rng(11)
    cases = [random_case(rng) for _ in range(6)]
    model = make_model('vdp_duffing')
    B = model.input_matrix(0.0) / model.input_gain(0.0)
    cases += [(model.jacobian(0.8 * rng.standard_normal(4)), B, np.eye(4), 0.01)
              for _ in range(6)]
    for A, B, Q, r in cases:
        ref = rho_min(A, B, Q, r, rel_tol=1e-3)
        fast = rho_min(A, B, Q, r, rel_tol=1e-3, fast=True)
        assert fast.feasible_at_hi == ref.feasible_at_hi
        assert fast.rho_min == pytest.approx(ref.rho_min, rel=1e-3)
        assert fast.hamiltonian_rho_min == pytest.approx(ref.hamiltonian_rho_min, rel=1e-3)
        lo, hi = fast.bracket
        assert hi / lo <= 1 + 1e-3 + 1e-12 and hi == fast.rho_min
        assert solve_hinf_care(A, B, Q, r, hi).ok and not solve_hinf_care(A, B, Q, r, lo).ok


@pytest.mark.parametrize('wrong_factor', [0.5, 2.0, math.inf])
def test_fast_rho_min_falls_back_when_scipy_refutes_the_fast_bracket(monkeypatch,
                                                                     wrong_factor):
    """A per-tick solver that misplaces the bound: the plain bisection's result.

    Too low, too high, never feasible: the final scipy check refutes its bracket.
    """
    import types

    import mems_control.numerics.riccati.rho_min as rho_min_module
    A, B, Q, r = random_case(np.random.default_rng(5))
    ref = rho_min(A, B, Q, r)
    wrong = wrong_factor * ref.rho_min

    class Misplaced:
        def __init__(self, **kwargs):
            pass

        def solve(self, A, B, Q, r, rho, L=None):
            return types.SimpleNamespace(ok=rho > wrong)
    monkeypatch.setattr(rho_min_module, 'PerTickRiccatiSolver', Misplaced)
    fast = rho_min(A, B, Q, r, fast=True)
    assert (fast.rho_min, fast.hamiltonian_rho_min, fast.bracket) == (
        ref.rho_min, ref.hamiltonian_rho_min, ref.bracket)


def test_rho_min_pace_is_called_before_every_evaluation():
    A, B, Q, r = random_case(np.random.default_rng(7))
    calls = []
    paced = rho_min(A, B, Q, r, fast=True, pace=lambda: calls.append(1))
    plain = rho_min(A, B, Q, r, fast=True)
    assert len(calls) == paced.evaluations == plain.evaluations > 10
    assert (paced.rho_min, paced.bracket) == (plain.rho_min, plain.bracket)


def test_fast_rho_min_infeasible_and_scalar_cases_match_the_reference():
    infeasible = rho_min(np.diag([1.0, -1.0]), [0.0, 1.0], np.eye(2), 0.5, fast=True)
    assert infeasible.rho_min == math.inf and not infeasible.feasible_at_hi
    for a in (1.0, -1.0):
        ref = rho_min([[a]], [1.0], [[1.0]], 0.5, rel_tol=1e-4)
        fast = rho_min([[a]], [1.0], [[1.0]], 0.5, rel_tol=1e-4, fast=True)
        assert fast.rho_min == pytest.approx(ref.rho_min, rel=1e-4)


# --------------------------------------------------------------------------
# per-tick solver
# --------------------------------------------------------------------------
def test_pertick_slowly_varying_sequence():
    rng = np.random.default_rng(42)
    A0, B, Q, r = random_case(rng)
    E = rng.standard_normal((4, 4))
    rho = 2.0 * rho_min(A0, B, Q, r, rel_tol=1e-2).rho_min
    solver = PerTickRiccatiSolver()
    N = 150
    for t in range(N):
        A = A0 + 0.01 * t * E / N  # slowly varying
        fast = solver.solve(A, B, Q, r, rho)
        ref = solve_hinf_care(A, B, Q, r, rho)
        assert ref.ok and fast.ok, (t, fast.message)
        assert rel(fast.P, ref.P) <= 1e-9
        assert fast.residual <= TOL
        assert riccati_residual(A, fast.P, Q, hinf_G(B, r, rho)) <= TOL
    assert solver.calls == N and solver.failures == 0 and solver.fallbacks == 0
    assert solver.fast_ok == N
    assert solver.schur_solves == 1  # only the cold start
    assert solver.newton_steps <= 2 * N


def test_pertick_faster_sequence_A0_plus_001tE():
    """A(t) = A0 + 0.01 t E, t = 0..99 (larger steps): still fast path, agreement <= 1e-9."""
    rng = np.random.default_rng(8)
    A0, B, Q, r = random_case(rng)
    E = rng.standard_normal((4, 4)) / 4
    rho = 2.0 * max(rho_min(A0 + s * E, B, Q, r, rel_tol=1e-2).rho_min for s in (0.0, 0.5, 1.0))
    solver = PerTickRiccatiSolver()
    for t in range(100):
        A = A0 + 0.01 * t * E
        fast = solver.solve(A, B, Q, r, rho)
        ref = solve_hinf_care(A, B, Q, r, rho)
        assert ref.ok and fast.ok
        assert rel(fast.P, ref.P) <= 1e-9
    assert solver.fast_ok >= 95 and solver.failures == 0


def test_pertick_infeasible_B_to_zero_keeps_last_valid():
    A = np.array([[0.5, 1.0, 0.0, 0.0], [-1.0, 0.3, 0.2, 0.0],
                  [0.0, 0.0, 0.0, 1.0], [0.3, 0.0, -1.0, -0.2]])
    assert np.max(np.linalg.eigvals(A).real) > 0  # unstable: B = 0 admits no stabilizing P
    B0 = np.array([0.0, 1.0, 0.0, 1.0])
    Q, r, rho = np.eye(4), 0.1, 10.0
    solver = PerTickRiccatiSolver()
    last_ok_P = None
    seen_fail = False
    for c in np.linspace(1.0, 0.0, 101):
        sol = solver.solve(A, c * B0, Q, r, rho)  # must never raise
        if sol.ok:
            last_ok_P = sol.P
            assert sol.psd and sol.stable and sol.residual <= TOL
        else:
            seen_fail = True
            assert sol.message
            assert solver.last_valid is last_ok_P  # retained for the caller
    assert seen_fail and last_ok_P is not None
    assert not solver.solve(A, 0 * B0, Q, r, rho).ok
    assert solver.failures >= 1 and solver.fallbacks >= 1
    assert solver.calls == solver.fast_ok + solver.fallbacks
    # the robust solver agrees that c = 0 is infeasible
    assert not solve_hinf_care(A, 0 * B0, Q, r, rho).ok


def test_pertick_recovers_after_infeasible():
    solver = PerTickRiccatiSolver()
    A = np.array([[1.0]])
    assert not solver.solve(A, [1.0], [[1.0]], 1.0, 0.65).ok  # indefinite
    sol = solver.solve(A, [1.0], [[1.0]], 1.0, 1.0)
    assert sol.ok and sol.P[0, 0] == pytest.approx(1 + math.sqrt(2), rel=1e-12)


def test_pertick_non_finite_input_no_raise():
    solver = PerTickRiccatiSolver()
    assert solver.solve(np.eye(2) * -1, [1.0, 0.0], np.eye(2), 1.0, 2.0).ok
    P_ok = solver.last_valid
    for bad in (np.array([[np.nan, 0.0], [0.0, -1.0]]), np.array([[np.inf, 0.0], [0.0, -1.0]])):
        sol = solver.solve(bad, [1.0, 0.0], np.eye(2), 1.0, 2.0)
        assert not sol.ok and "non-finite" in sol.message
    assert solver.last_valid is P_ok
    with pytest.raises(ValueError):
        solver.solve(np.eye(2), [1.0, 0.0], np.eye(2), -1.0, 2.0)


def test_pertick_reset_forgets_warm_start():
    rng = np.random.default_rng(1)
    A, B, Q, r = random_case(rng)
    rho = 3.0 * rho_min(A, B, Q, r, rel_tol=1e-2).rho_min
    s = PerTickRiccatiSolver()
    assert s.solve(A, B, Q, r, rho).method.startswith("schur")
    assert s.solve(A, B, Q, r, rho).method == "newton"
    s.reset()
    assert s.solve(A, B, Q, r, rho).method.startswith("schur")
    assert s.last_valid is not None


def test_vdp_duffing_family():
    """VdP-Duffing Jacobians at random states, B = e4, Q = I, r = 0.01, rho = 6."""
    rng = np.random.default_rng(2024)
    B, Q, r, rho = np.array([0.0, 0.0, 0.0, 1.0]), np.eye(4), 0.01, 6.0
    solver = PerTickRiccatiSolver()
    n_ok = 0
    for _ in range(40):
        A = vdp_jacobian(rng.uniform(-1.5, 1.5, 4))
        ref = solve_hinf_care(A, B, Q, r, rho)
        fast = solver.solve(A, B, Q, r, rho)  # big jumps between states: Schur/fallback paths too
        assert fast.ok == ref.ok, (fast.message, ref.message)
        if ref.ok:
            n_ok += 1
            assert rel(fast.P, ref.P) <= 1e-9
            assert fast.residual <= TOL and fast.psd and fast.stable
        else:  # infeasible at rho = 6 must mean rho_min >= 6 (up to bisection tolerance)
            assert rho_min(A, B, Q, r, rel_tol=1e-2).rho_min >= 6.0 / 1.01
    assert n_ok >= 30


def test_vdp_duffing_cos_input_to_zero_reports_infeasible():
    """B = [0,0,0,cos(nu tau)] with cos -> 0 at x1 ~ 0 (A unstable): infeasible, never raises."""
    A = vdp_jacobian([0.05, 0.1, 0.2, 0.0])
    assert np.max(np.linalg.eigvals(A).real) > 0
    Q, r, rho, nu = np.eye(4), 0.01, 6.0, 50.0
    solver = PerTickRiccatiSolver()
    taus = np.linspace(0.0, math.pi / (2 * nu), 200)  # cos(nu tau): 1 -> 0
    oks = []
    for tau in taus:
        sol = solver.solve(A, np.array([0.0, 0.0, 0.0, math.cos(nu * tau)]), Q, r, rho)
        oks.append(sol.ok)
        if not sol.ok:
            assert sol.message
    assert oks[0] and not oks[-1]
    first_fail = oks.index(False)
    assert not any(oks[first_fail:])  # monotone: once infeasible, stays infeasible as cos -> 0
    assert solver.last_valid is not None
    zero = solve_hinf_care(A, np.zeros(4), Q, r, rho)
    assert not zero.ok
    # trusting a verified-indefinite fast result gives the same verdicts with fewer fallbacks
    trusting = PerTickRiccatiSolver(trust_fast_infeasible=True)
    oks2 = [trusting.solve(A, np.array([0.0, 0.0, 0.0, math.cos(nu * t)]), Q, r, rho).ok
            for t in taus]
    assert oks2 == oks
    assert trusting.fallbacks <= solver.fallbacks


def test_pertick_slow_drift_stays_on_the_fast_path():
    """A slowly drifting VdP sequence: the fast path every tick, in agreement with scipy.

    Speed is the benchmark's business (scripts/bench_riccati.py, mems bench).
    """
    rng = np.random.default_rng(9)
    B, Q, r, rho = np.array([[0.0], [0.0], [0.0], [1.0]]), np.eye(4), 0.01, 6.0
    x0 = np.array([1.0, 0.5, 0.3, -0.2])
    d = rng.standard_normal(4) * 1e-3
    As = [vdp_jacobian(x0 + k * d) for k in range(300)]
    Baug, R = np.hstack([B, np.eye(4)]), np.diag([r / 2] + [-rho ** 2] * 4)
    solver = PerTickRiccatiSolver()
    for A in As:
        sol = solver.solve(A, B, Q, r, rho)
        assert sol.ok
        assert rel(sol.P, sla.solve_continuous_are(A, Baug, Q, R)) <= 1e-8
    assert solver.fast_ok == len(As) and solver.fallbacks == 0
