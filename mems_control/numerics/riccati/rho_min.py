"""The (6.80) Hamiltonian test and ρ_min, the smallest ρ for which (6.111) is solvable."""

import math
from dataclasses import dataclass
from typing import NamedTuple, Tuple

import numpy as np

from mems_control.numerics.riccati.care import hamiltonian, hinf_G, solve_hinf_care
from mems_control.numerics.riccati.inputs import validate
from mems_control.numerics.riccati.per_tick import PerTickRiccatiSolver


class HamiltonianTest(NamedTuple):
    """(6.80) check: ``ok`` iff no Hamiltonian eigenvalue on the imaginary axis."""

    ok: bool
    min_dist: float  # min |Re lambda(H)|


@dataclass
class RhoMin:
    """Result of :func:`rho_min`."""

    rho_min: float  # smallest feasible rho (full criterion), inf if none
    hamiltonian_rho_min: float  # (6.80)-only bound, <= rho_min
    bracket: Tuple[float, float]  # (infeasible lo, feasible hi)
    feasible_at_hi: bool
    evaluations: int = 0
    message: str = ""


def hamiltonian_test(A, B, Q, r, rho, L=None, tol=1e-8) -> HamiltonianTest:
    """(6.80): H = [[A, -G], [-Q, -A^T]] has no imaginary-axis eigenvalue.

    ``ok`` iff min |Re lambda(H)| > tol * max(1, ||H||_F).  Necessary, not
    sufficient, for a PSD stabilizing solution of (6.111).
    """
    A, B, Q, r, rho, L = validate(A, B, Q, r, rho, L)
    H = hamiltonian(A, hinf_G(B, r, rho, L), Q)
    ev = np.linalg.eigvals(H)
    d = float(np.min(np.abs(ev.real)))
    return HamiltonianTest(bool(d > tol * max(1.0, float(np.linalg.norm(H)))), d)


def _bisect(pred, lo, hi, rel_tol):
    """Geometric bisection: pred(lo) False, pred(hi) True -> shrink to hi/lo <= 1+rel_tol."""
    k = 0
    while hi / lo > 1.0 + rel_tol:
        mid = math.sqrt(lo * hi)
        k += 1
        if pred(mid):
            hi = mid
        else:
            lo = mid
    return lo, hi, k


def rho_min(A, B, Q, r, L=None, rho_hi=1e3, rel_tol=1e-3, tol=1e-9, rho_floor=None,
            fast=False, pace=None) -> RhoMin:
    """Smallest rho for which (6.111) has a PSD stabilizing solution.

    Bisection on the full criterion ``solve_hinf_care(...).ok``.  Feasibility
    is monotone in rho (G grows with rho in the PSD order, and the
    stabilizing solution P(rho) is non-increasing where it exists), so the
    feasible set is an interval [rho_min, inf).  The (6.80)-only bound is
    bisected in [., rho_min] and reported as ``hamiltonian_rho_min``.

    ``fast``: the bisection asks a `PerTickRiccatiSolver` (warm-started from
    the last feasible rho, no fallback; its ``ok`` is verified by the same
    criterion) and only the final bracket goes to ``solve_hinf_care``: its hi
    must be feasible and its lo infeasible there, else (or when rho_hi looks
    infeasible) the result is the plain bisection's.  Either way the bracket
    satisfies hi/lo <= 1 + rel_tol on the full criterion.

    ``pace``: called before each evaluation (the controller node's worker waits
    there for the gap after a tick).
    """
    A, B, Q, r, _, L = validate(A, B, Q, r, 1.0, L)
    evals = [0]

    def count():
        evals[0] += 1
        if pace is not None:
            pace()

    def full(rho):
        count()
        return solve_hinf_care(A, B, Q, r, rho, L, tol=tol).ok

    def ham(rho):
        count()
        return hamiltonian_test(A, B, Q, r, rho, L).ok

    solver = PerTickRiccatiSolver(tol=tol, fallback=False, trust_fast_infeasible=True,
                                  extrapolate=False) if fast else None

    def per_tick(rho):
        count()
        return solver.solve(A, B, Q, r, rho, L).ok

    pred = per_tick if fast else full

    rho_hi = float(rho_hi)
    if not pred(rho_hi):
        if fast:
            return rho_min(A, B, Q, r, L, rho_hi, rel_tol, tol, rho_floor, pace=pace)
        msg = "infeasible at rho_hi"
        if not full(math.inf):
            msg = ("infeasible even for rho = inf (LQR): (A, B) not stabilizable or "
                   "(Q, A) has imaginary-axis unobservable modes")
        return RhoMin(math.inf, math.inf, (rho_hi, math.inf), False, evals[0], msg)
    floor = float(rho_floor) if rho_floor is not None else rho_hi * 1e-12
    hi = rho_hi
    lo = hi / 2.0
    while pred(lo):
        hi = lo
        if lo <= floor:
            return RhoMin(0.0, 0.0, (0.0, hi), True, evals[0],
                          f"feasible down to rho_floor={floor:.3g}")
        lo = lo / 2.0
    lo, hi, _ = _bisect(pred, lo, hi, rel_tol)
    if fast and not (full(hi) and not full(lo)):
        return rho_min(A, B, Q, r, L, rho_hi, rel_tol, tol, rho_floor, pace=pace)
    # Hamiltonian-only bound, bracketed below the full bound
    h_hi = hi
    h_lo = h_hi / 2.0
    while ham(h_lo):
        h_hi = h_lo
        if h_lo <= floor:
            h_hi = 0.0
            break
        h_lo /= 2.0
    if h_hi > 0.0:
        _, h_hi, _ = _bisect(ham, h_lo, h_hi, rel_tol)
    return RhoMin(hi, h_hi, (lo, hi), True, evals[0], "")
