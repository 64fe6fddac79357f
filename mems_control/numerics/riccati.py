"""H-infinity game Riccati solvers for the robust MEMS controller (no ROS deps).

Solves the chapter's (6.111), corrected::

    A^T P + P A + Q - P G P = 0,   G = (2/r) B B^T - (1/rho^2) L L^T,

with control law u = -(1/r) B^T P e (6.112).  A usable solution must be
symmetric PSD and *stabilizing*: A - G P Hurwitz (the stable invariant
subspace of the Hamiltonian H = [[A, -G], [-Q, -A^T]]).  The Hamiltonian
having no imaginary-axis eigenvalues is the (6.80) condition: necessary,
not sufficient (the stabilizing solution may be indefinite when rho is
below rho_min, and scipy returns such a P without complaint).

Public API: :class:`CareSolution`, :func:`hinf_G`, :func:`riccati_residual`,
:func:`hinf_gain`, :func:`solve_hinf_care`, :func:`hamiltonian_test`,
:func:`rho_min`, :class:`PerTickRiccatiSolver`.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field
from typing import NamedTuple, Optional, Tuple

import numpy as np
import scipy.linalg as sla
from scipy.linalg import lapack as _lapack

from mems_control.numerics.riccati_kernels import assemble_hamiltonian, newton_verify
from mems_sim import jit

__all__ = [
    "CareSolution",
    "HamiltonianTest",
    "RhoMin",
    "PerTickRiccatiSolver",
    "hinf_G",
    "hinf_gain",
    "riccati_residual",
    "solve_hinf_care",
    "hamiltonian_test",
    "rho_min",
]

#: PSD tolerance: min eig(P) >= -PSD_RTOL * max(1, ||P||_2).
PSD_RTOL = 1e-9
#: Stability margin: max Re eig(A - G P) < -STAB_RTOL * max(1, max |eig(A - G P)|).
STAB_RTOL = 1e-12
#: Input-validation tolerance for symmetry / PSD of Q.
Q_RTOL = 1e-10


# --------------------------------------------------------------------------
# result types
# --------------------------------------------------------------------------
@dataclass
class CareSolution:
    """Verified result of a (6.111) solve.

    ``P`` is the candidate solution (also returned when ``ok`` is False so
    the failure can be inspected; ``None`` if no candidate was produced).
    Only use ``P`` / ``K`` when ``ok`` is True.
    """

    P: Optional[np.ndarray]
    ok: bool
    psd: bool = False
    stable: bool = False
    residual: float = math.inf
    min_eig_P: float = math.nan
    max_real_closed_loop: float = math.nan  # max Re eig(A - G P)
    method: str = ""
    iterations: int = 0
    message: str = ""
    #: gain of (6.112): u = -K e, K = (1/r) B^T P
    K: Optional[np.ndarray] = None
    #: (A, B) of the call (not copied), for the lazily computed control-only loop
    _AB: Optional[tuple] = field(default=None, repr=False, compare=False)

    @property
    def A_control(self) -> Optional[np.ndarray]:
        """Control-only closed loop A - (1/r) B B^T P = A - B K (from the call's A, B)."""
        if self.K is None or self._AB is None:
            return None
        A, B = self._AB
        return A - B @ self.K

    @property
    def eig_control(self) -> Optional[np.ndarray]:
        """Eigenvalues of the control-only closed loop A - (1/r) B B^T P."""
        if self.A_control is None:
            return None
        return np.linalg.eigvals(self.A_control)

    @property
    def max_real_control(self) -> float:
        """max Re eig(A - (1/r) B B^T P) (nan if unavailable)."""
        ev = self.eig_control
        return math.nan if ev is None else float(np.max(ev.real))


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


# --------------------------------------------------------------------------
# building blocks
# --------------------------------------------------------------------------
def _as_columns(M, n: int, name: str, cols: str) -> np.ndarray:
    """`M` as an n x `cols` float matrix (a length-n vector is one column)."""
    M = np.asarray(M, dtype=float)
    if M.ndim == 1:
        M = M.reshape(-1, 1)
    if M.ndim != 2 or M.shape[0] != n or M.shape[1] < 1:
        raise ValueError(f"{name} must be n x {cols} (or length-n 1-D) with n={n}, "
                         f"got shape {M.shape}")
    return M


def _check_r_rho(r, rho) -> Tuple[float, float]:
    try:
        r = float(r)
        rho = float(rho)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"r and rho must be real scalars ({exc})") from None
    if not (math.isfinite(r) and r > 0.0):
        raise ValueError(f"r must be finite and > 0, got {r!r}")
    if math.isnan(rho) or not rho > 0.0:
        raise ValueError(f"rho must be > 0 (inf allowed for plain LQR), got {rho!r}")
    return r, rho


def _check_Q(Q, n: int) -> np.ndarray:
    Q = np.asarray(Q, dtype=float)
    if Q.shape != (n, n):
        raise ValueError(f"Q must be {n}x{n}, got shape {Q.shape}")
    if not np.all(np.isfinite(Q)):
        raise ValueError("Q contains non-finite entries")
    scale = max(1.0, float(np.max(np.abs(Q))) if Q.size else 1.0)
    if np.max(np.abs(Q - Q.T)) > Q_RTOL * scale:
        raise ValueError("Q must be symmetric")
    Q = 0.5 * (Q + Q.T)
    w = np.linalg.eigvalsh(Q)
    if w[0] < -Q_RTOL * max(1.0, float(np.max(np.abs(w)))):
        raise ValueError(f"Q must be positive semidefinite (min eig {w[0]:.3e})")
    return Q


def _validate(A, B, Q, r, rho, L):
    A = np.asarray(A, dtype=float)
    if A.ndim != 2 or A.shape[0] != A.shape[1] or A.shape[0] < 1:
        raise ValueError(f"A must be a square n x n matrix, got shape {A.shape}")
    n = A.shape[0]
    if not np.all(np.isfinite(A)):
        raise ValueError("A contains non-finite entries")
    B = _as_columns(B, n, "B", "m")
    if not np.all(np.isfinite(B)):
        raise ValueError("B contains non-finite entries")
    Q = _check_Q(Q, n)
    r, rho = _check_r_rho(r, rho)
    if L is not None:
        L = _as_columns(L, n, "L", "q")
        if not np.all(np.isfinite(L)):
            raise ValueError("L contains non-finite entries")
    return A, B, Q, r, rho, L


def hinf_G(B, r, rho, L=None) -> np.ndarray:
    """G = (2/r) B B^T - (1/rho^2) L L^T of (6.111); L = I by default, rho=inf drops L."""
    B = np.asarray(B, dtype=float)
    if B.ndim == 1:
        B = B.reshape(-1, 1)
    n = B.shape[0]
    r, rho = _check_r_rho(r, rho)
    G = (2.0 / r) * (B @ B.T)
    if math.isfinite(rho):
        if L is None:
            G[np.diag_indices(n)] -= 1.0 / rho**2
        else:
            L = _as_columns(L, n, "L", "q")
            G -= (L @ L.T) / rho**2
    return G


def hinf_gain(B, r, P) -> np.ndarray:
    """K = (1/r) B^T P, so that u = -K e (6.112)."""
    B = np.asarray(B, dtype=float)
    if B.ndim == 1:
        B = B.reshape(-1, 1)
    return (B.T @ np.asarray(P, dtype=float)) / float(r)


def riccati_residual(A, P, Q, G) -> float:
    """Relative residual of (6.111).

    ||A^T P + P A + Q - P G P||_F / (||A^T P||_F + ||P A||_F + ||Q||_F + ||P G P||_F)
    """
    A = np.asarray(A, dtype=float)
    P = np.asarray(P, dtype=float)
    Q = np.asarray(Q, dtype=float)
    G = np.asarray(G, dtype=float)
    AtP = A.T @ P
    PA = P @ A
    PGP = P @ G @ P
    res = AtP + PA + Q - PGP
    num = np.linalg.norm(res)
    den = np.linalg.norm(AtP) + np.linalg.norm(PA) + np.linalg.norm(Q) + np.linalg.norm(PGP)
    if not np.isfinite(num) or not np.isfinite(den):
        return math.inf
    return float(num / den) if den > 0 else float(num)


def _hamiltonian(A, G, Q) -> np.ndarray:
    n = A.shape[0]
    H = np.empty((2 * n, 2 * n))
    H[:n, :n] = A
    H[:n, n:] = -G
    H[n:, :n] = -Q
    H[n:, n:] = -A.T
    return H


def _verify(A, B, Q, G, r, P, tol, method, iterations=0, extra_msg="") -> CareSolution:
    """Full (robust) verification: finite, symmetric, PSD, A - G P stable, residual."""
    if P is None or not np.all(np.isfinite(P)):
        return CareSolution(P=P, ok=False, method=method, iterations=iterations,
                            message=(extra_msg + "; " if extra_msg else "") + "non-finite P")
    asym = float(np.max(np.abs(P - P.T)))
    P = 0.5 * (P + P.T)
    w = np.linalg.eigvalsh(P)
    pnorm = max(1.0, float(np.max(np.abs(w))))
    min_eig = float(w[0])
    psd = min_eig >= -PSD_RTOL * pnorm
    sym = asym <= 1e-8 * pnorm
    ev = np.linalg.eigvals(A - G @ P)
    max_re = float(np.max(ev.real))
    stable = max_re < -STAB_RTOL * max(1.0, float(np.max(np.abs(ev))))
    res = riccati_residual(A, P, Q, G)
    ok = bool(psd and stable and sym and res <= tol)
    K = (B.T @ P) / r
    msgs = []
    if not sym:
        msgs.append(f"P not symmetric (max asym {asym:.2e})")
    if not stable:
        msgs.append(f"closed loop A-GP not stable (max Re eig {max_re:.3e})")
    if not psd:
        msgs.append(f"P indefinite (min eig {min_eig:.3e}): rho below rho_min?")
    if not res <= tol:
        msgs.append(f"relative residual {res:.2e} > tol {tol:.1e}")
    if extra_msg and not ok:
        msgs.insert(0, extra_msg)
    return CareSolution(P=P, ok=ok, psd=bool(psd), stable=bool(stable), residual=res,
                        min_eig_P=min_eig, max_real_closed_loop=max_re, method=method,
                        iterations=iterations, message="; ".join(msgs), K=K, _AB=(A, B))


def _schur_P(A, G, Q, ham_rtol=1e-10):
    """Stabilizing solution from the ordered real Schur form of H: P = U21 U11^-1.

    Returns (P or None, message)."""
    n = A.shape[0]
    H = _hamiltonian(A, G, Q)
    hnorm = max(1.0, float(np.linalg.norm(H)))
    try:
        T, U, sdim = sla.schur(H, output="real", sort="lhp")
    except (np.linalg.LinAlgError, ValueError) as exc:
        return None, f"schur failed: {exc}"
    ev = np.linalg.eigvals(T)
    mind = float(np.min(np.abs(ev.real)))
    if sdim != n or mind <= ham_rtol * hnorm:
        return None, (f"Hamiltonian has eigenvalue(s) on/near the imaginary axis "
                      f"(min |Re| = {mind:.2e}, {sdim} in LHP of {2 * n}): (6.80) violated")
    U11 = U[:n, :n]
    U21 = U[n:, :n]
    try:
        P = np.linalg.solve(U11.T, U21.T).T
    except np.linalg.LinAlgError:
        return None, "U11 singular: no finite stabilizing solution"
    return 0.5 * (P + P.T), ""


def _newton_polish(A, G, Q, P, tol, max_iter=4):
    """Newton-Kleinman refinement: (A-GP)^T D + D (A-GP) = -Res(P), P <- P + D."""
    it = 0
    for it in range(1, max_iter + 1):
        if riccati_residual(A, P, Q, G) <= tol * 1e-3:
            return P, it - 1
        R = A.T @ P + P @ A + Q - P @ G @ P
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                D = sla.solve_continuous_lyapunov((A - G @ P).T, -R)
        except (np.linalg.LinAlgError, ValueError):
            return P, it - 1
        Pn = P + 0.5 * (D + D.T)
        if not np.all(np.isfinite(Pn)):
            return P, it - 1
        P = Pn
    return P, it


# --------------------------------------------------------------------------
# robust solve
# --------------------------------------------------------------------------
def solve_hinf_care(A, B, Q, r, rho, L=None, tol=1e-9) -> CareSolution:
    """Robust, verified solve of the game CARE (6.111).

    scipy.linalg.solve_continuous_are with B_aug = [B, L] and the indefinite
    R = diag(r/2 I_m, -rho^2 I_q) (rho = inf: plain LQR, R = r/2 I_m), then
    verification (PSD, A - G P stable, relative residual <= tol).  On scipy
    failure an ordered-Schur solve is tried.  Raises ValueError only for bad
    inputs; numerical failure gives ``ok=False`` with ``message``.
    """
    A, B, Q, r, rho, L = _validate(A, B, Q, r, rho, L)
    n, m = B.shape
    G = hinf_G(B, r, rho, L)
    if math.isinf(rho):
        Baug, R = B, (r / 2.0) * np.eye(m)
    else:
        Lm = np.eye(n) if L is None else L
        Baug = np.hstack([B, Lm])
        R = np.diag(np.concatenate([np.full(m, r / 2.0), np.full(Lm.shape[1], -rho**2)]))

    msgs = []
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            with np.errstate(all="ignore"):
                Ps = sla.solve_continuous_are(A, Baug, Q, R)
        sol = _verify(A, B, Q, G, r, Ps, tol, "scipy")
        if sol.ok:
            return sol
        if sol.stable and sol.psd and np.isfinite(sol.residual) and sol.residual <= 1e-4:
            Pn, k = _newton_polish(A, G, Q, sol.P, tol)
            sol2 = _verify(A, B, Q, G, r, Pn, tol, "scipy+newton", iterations=k)
            if sol2.ok:
                return sol2
        if sol.stable and sol.residual <= tol and not sol.psd:
            # the stabilizing solution is unique: conclusive infeasibility
            sol.message = "stabilizing solution is indefinite: rho below rho_min; " + sol.message
            return sol
        msgs.append("scipy: " + sol.message)
        candidate = sol
    except (np.linalg.LinAlgError, ValueError, FloatingPointError) as exc:
        msgs.append(f"scipy raised {type(exc).__name__}: {exc}")
        candidate = None

    # second opinion: ordered Schur of the Hamiltonian (+ Newton polish)
    with np.errstate(all="ignore"):
        Pc, smsg = _schur_P(A, G, Q)
        if Pc is not None:
            k = 0
            if riccati_residual(A, Pc, Q, G) > tol:
                Pc, k = _newton_polish(A, G, Q, Pc, tol)
            sol = _verify(A, B, Q, G, r, Pc, tol, "schur" if k == 0 else "schur+newton", iterations=k)
            if sol.ok:
                return sol
            msgs.append("schur: " + sol.message)
            if candidate is None:
                candidate = sol
        else:
            msgs.append(smsg)
    if candidate is None:
        return CareSolution(P=None, ok=False, method="scipy", message="; ".join(msgs))
    candidate.ok = False
    candidate.message = "; ".join(msgs)
    return candidate


# --------------------------------------------------------------------------
# (6.80) Hamiltonian test and rho_min
# --------------------------------------------------------------------------
def hamiltonian_test(A, B, Q, r, rho, L=None, tol=1e-8) -> HamiltonianTest:
    """(6.80): H = [[A, -G], [-Q, -A^T]] has no imaginary-axis eigenvalue.

    ``ok`` iff min |Re lambda(H)| > tol * max(1, ||H||_F).  Necessary, not
    sufficient, for a PSD stabilizing solution of (6.111).
    """
    A, B, Q, r, rho, L = _validate(A, B, Q, r, rho, L)
    H = _hamiltonian(A, hinf_G(B, r, rho, L), Q)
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
    A, B, Q, r, _, L = _validate(A, B, Q, r, 1.0, L)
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
            return RhoMin(0.0, 0.0, (0.0, hi), True, evals[0], f"feasible down to rho_floor={floor:.3g}")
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


# --------------------------------------------------------------------------
# fast per-tick solver
# --------------------------------------------------------------------------
def _lhp(wr, wi):
    return wr < 0.0


class PerTickRiccatiSolver:
    """Fast verified (6.111) solves for a slowly varying sequence (controller tick).

    Fast path: Newton-Kleinman warm-started from the previous ticks' P
    (linear extrapolation of the last two), each step a symmetric Kronecker
    Lyapunov solve (A-GP)^T D + D (A-GP) = Res(P), P <- P - D; cold (or when
    Newton stalls) an ordered real Schur solve of H = [[A, -G], [-Q, -A^T]].
    Every result is verified (PSD, A-GP stable, relative residual <= tol);
    otherwise :func:`solve_hinf_care` is the fallback.  If that fails too the
    result has ``ok=False`` and ``last_valid`` keeps the last ok P (the
    caller decides).

    With ``mems_sim.jit.ENABLED`` (numba) the Hamiltonian assembly and each
    Newton + verification run as one compiled call (``riccati_kernels``);
    the Schur solve and the fallback stay on LAPACK / scipy.

    Counters: ``calls``, ``fast_ok``, ``fallbacks`` (calls that needed
    solve_hinf_care), ``failures`` (calls returning ok=False).

    ``trust_fast_infeasible=True`` skips the (slow) fallback when the fast
    path has shown infeasibility: a verified stabilizing but indefinite P
    (unique, so conclusive), or Hamiltonian eigenvalues on/near the
    imaginary axis ((6.80) violated).  Q is
    validated (symmetric PSD) when a new Q object is passed, not when the
    same object is reused.  Bad shapes / r <= 0 / rho <= 0 raise ValueError;
    non-finite data give ok=False.
    """

    def __init__(self, tol: float = 1e-9, max_newton: int = 8, fallback: bool = True,
                 trust_fast_infeasible: bool = False, extrapolate: bool = True,
                 max_kron_n: int = 8):
        self.tol = float(tol)
        self.max_newton = int(max_newton)
        self.fallback = bool(fallback)
        self.trust_fast_infeasible = bool(trust_fast_infeasible)
        self.extrapolate = bool(extrapolate)
        #: Newton stops below this residual; it accepts <= tol once progress stalls
        self.newton_target = 1e-2 * self.tol
        self.max_kron_n = int(max_kron_n)
        self.calls = 0
        self.fast_ok = 0
        self.fallbacks = 0
        self.failures = 0
        self.newton_steps = 0
        self.schur_solves = 0
        self.last_valid: Optional[np.ndarray] = None
        self.last_solution: Optional[CareSolution] = None
        self._P: Optional[np.ndarray] = None  # warm start (last ok P)
        self._P_prev: Optional[np.ndarray] = None  # ok P of the tick before, if consecutive
        self._last_ok = False
        self._n: Optional[int] = None
        self._Q_src = None
        self._schur_axis = False

    # ---------------------------------------------------------------- setup
    def reset(self, clear_last_valid: bool = False) -> None:
        """Forget the warm start (and optionally ``last_valid``)."""
        self._P = None
        self._P_prev = None
        self._last_ok = False
        if clear_last_valid:
            self.last_valid = None

    def _setup(self, n: int) -> None:
        self._n = n
        nn = n * n
        iu = np.triu_indices(n)
        ns = len(iu[0])
        self._ns = ns
        self._idx_up = np.ravel_multi_index(iu, (n, n))
        # unpack: vec(D) = U x for symmetric D with upper-triangle entries x
        U = np.zeros((nn, ns))
        for k, (a, b) in enumerate(zip(*iu)):
            U[a * n + b, k] = 1.0
            U[b * n + a, k] = 1.0
        self._U = U
        self._kron = n <= self.max_kron_n
        if self._kron:
            # symmetric Kronecker form of X -> Ac^T X + X Ac is linear in Ac:
            # (T @ vec(Ac)).reshape(ns, ns) = K^T, whose .T (F-ordered) goes to dgesv
            T = np.zeros((ns, ns, nn))
            for p in range(n):
                for q in range(n):
                    E_pq = np.zeros((n, n))
                    E_pq[p, q] = 1.0
                    for u in range(ns):
                        E = U[:, u].reshape(n, n)
                        T[u, :, p * n + q] = (E_pq.T @ E + E @ E_pq).ravel()[self._idx_up]
            self._T = T.reshape(ns * ns, nn)
        # H3 = [[A, -G], [A, 0], [0, -G], [Q, A^T]] = S @ v with
        # v = [vec A, vec(-(2/r) B B^T), vec Q, 1/rho^2]: one product per call.
        w = 2 * n
        S = np.zeros((4 * n * w, 3 * nn + 1))
        for i in range(n):
            for j in range(n):
                a, bb, q = i * n + j, nn + i * n + j, 2 * nn + i * n + j
                S[i * w + j, a] = 1.0  # A
                S[i * w + n + j, bb] = 1.0  # -G
                S[(n + i) * w + j, a] = 1.0  # A
                S[(2 * n + i) * w + n + j, bb] = 1.0  # -G
                S[(3 * n + i) * w + j, q] = 1.0  # Q
                S[(3 * n + i) * w + n + j, j * n + i] = 1.0  # A^T
            S[i * w + n + i, 3 * nn] = 1.0  # + I / rho^2
            S[(2 * n + i) * w + n + i, 3 * nn] = 1.0
        self._S = S
        self._S_bb = S[:, nn:2 * nn].copy()  # scaled by -2/r when r changes
        self._r_c = None
        self._H3 = np.empty((4 * n, w))
        self._H3f = self._H3.reshape(-1)
        self._H_mG = self._H3[:n, n:]
        self._H_mG2 = self._H3[2 * n:3 * n, n:]
        self._Hh = np.empty((w, w), order="F")  # Hamiltonian for the Schur path
        self._X = np.zeros((w, n))  # [I; P]
        self._X[:n] = np.eye(n)
        self._Pv = self._X[n:]
        self._Y = np.empty((4 * n, n))  # [A - GP; A; -GP; Q + A^T P]
        Y4 = self._Y.reshape(4, n, n)
        self._Ac, self._Yq, self._Y012 = Y4[0], Y4[3], Y4[:3]
        self._Wb = np.empty((4, n, n))  # [P Ac, P A, -P G P, Res(P)]
        self._W012 = self._Wb[:3]
        self._W0, self._W3 = self._Wb[0], self._Wb[3]
        self._Wf = self._Wb.reshape(4, nn)[1:]
        self._W3f = self._Wb.reshape(4, nn)[3]
        self._den = 0.0  # denominator of the last exact residual
        self._cvec = np.zeros(1)
        self._I = np.eye(n)
        self._rho_c = math.inf
        self._lw_geev = 4 * n
        self._P = None
        self._P_prev = None
        self._last_ok = False
        self._Q_src = None

    # ------------------------------------------------------------ internals
    def _eval(self, qn):
        """Relative residual of (6.111) at P = X[n:], on buffers (4 numpy calls).

        Y = H3 [I; P];  W = P Y[:3] = [P Ac, P A, -P G P];  Res = P Ac + Q + A^T P.
        """
        np.dot(self._H3, self._X, out=self._Y)
        np.matmul(self._Pv, self._Y012, out=self._W012)
        np.add(self._W0, self._Yq, out=self._W3)
        (s_pa, _, _), (_, s_pgp, _), (_, _, s_r) = np.dot(self._Wf, self._Wf.T).tolist()
        den = 2.0 * math.sqrt(s_pa) + qn + math.sqrt(s_pgp)
        res = math.sqrt(s_r) / den if den > 0.0 else math.sqrt(s_r)
        if res < math.inf:
            self._den = den
            return res
        return math.inf  # nan -> inf

    def _lyap_step(self) -> bool:
        """P <- P - D, Ac^T D + D Ac = Res(P), Ac = A - G P (Newton-Kleinman)."""
        n = self._n
        Ac = self._Ac
        if self._kron:
            ns = self._ns
            Kt = np.dot(self._T, Ac.reshape(-1)).reshape(ns, ns)
            _, _, x, info = _lapack.dgesv(Kt.T, self._W3.take(self._idx_up),
                                          overwrite_a=1, overwrite_b=1)
            if info != 0:
                return False
            D = np.dot(self._U, x).reshape(n, n)
        else:
            try:
                D = sla.solve_continuous_lyapunov(Ac.T, self._W3)
            except (np.linalg.LinAlgError, ValueError):
                return False
            D = 0.5 * (D + D.T)
        np.subtract(self._Pv, D, out=self._Pv)
        return True

    def _eval_light(self):
        """||Res(P)||_F and Ac at P = X[n:] (no denominator products)."""
        np.dot(self._H3, self._X, out=self._Y)
        np.dot(self._Pv, self._Ac, out=self._W0)
        np.add(self._W0, self._Yq, out=self._W3)
        r2 = float(np.dot(self._W3f, self._W3f))
        return math.sqrt(r2) if r2 < math.inf else math.inf

    def _newton(self, qn, warm=False):
        """Newton-Kleinman from P = X[n:]; returns (converged, res, steps).

        Warm: the first residual uses the previous tick's denominator (an
        estimate, only to decide whether to step); acceptance is always on
        the exact relative residual.
        """
        tol = self.tol
        if warm and self._den > 0.0:
            rn = self._eval_light()
            if rn == math.inf:
                return False, rn, 0
            res = rn / self._den
            if res <= 0.5 * self.newton_target:
                res = self._eval(qn)
        else:
            res = self._eval(qn)
        if res == math.inf:
            return False, res, 0
        res0 = res
        prev = math.inf
        k = 0
        while res > self.newton_target:
            if res <= tol and res > 0.1 * prev:  # stalled at rounding level
                break
            if k >= self.max_newton or res > 1e6 * max(res0, tol):
                return False, res, k
            if not self._lyap_step():
                return False, res, k
            k += 1
            prev = res
            res = self._eval(qn)
            if res == math.inf:
                return False, res, k
        return res <= tol, res, k

    def _schur(self):
        """Ordered real Schur of H = [[A, -G], [-Q, -A^T]]: P = U21 U11^-1 (or None)."""
        n = self._n
        self.schur_solves += 1
        H3, H = self._H3, self._Hh
        H[:n] = H3[:n]
        np.negative(H3[3 * n:], out=H[n:])
        self._schur_axis = False
        _, sdim, wr, wi, vs, _, info = _lapack.dgees(_lhp, H, compute_v=1, sort_t=1, overwrite_a=1)
        if info != 0:
            return None
        if sdim != n or float(np.min(np.abs(wr))) <= 1e-10 * max(1.0, float(np.abs(H3).max())):
            self._schur_axis = info == 0  # (6.80) violated: no stabilizing solution
            return None
        _, _, X, info = _lapack.dgesv(vs[:n, :n].T, vs[n:, :n].T)
        if info != 0:
            return None
        return 0.5 * (X + X.T)  # X = P^T

    def _fast_verify(self, A, B, r, res, method, iters) -> CareSolution:
        """PSD (eigvalsh P), A - G P stable (eigvals), residual: on the buffers."""
        P = self._Pv.copy()
        w, _, info = _lapack.dsyev(self._Pv.T, compute_v=0, overwrite_a=1)  # destroys X[n:]
        wl = w.tolist()
        min_eig = wl[0]
        psd = info == 0 and min_eig >= -PSD_RTOL * max(1.0, abs(min_eig), abs(wl[-1]))
        wr, _, _, _, info = _lapack.dgeev(self._Ac.T, compute_vl=0, compute_vr=0,
                                          lwork=self._lw_geev, overwrite_a=1)  # destroys Y
        wrl = wr.tolist()
        max_re = max(wrl) if info == 0 else math.nan
        stable = max_re < -STAB_RTOL * max(1.0, max(map(abs, wrl)))
        K = np.dot(B.T, P)
        K *= 1.0 / r
        return self._verified(A, B, P, K, psd, stable, res, min_eig, max_re, method, iters)

    def _verified(self, A, B, P, K, psd, stable, res, min_eig, max_re, method, iters):
        """The CareSolution of a verified candidate (ok iff PSD, stable, residual <= tol)."""
        ok = bool(psd and stable and res <= self.tol)
        msg = ""
        if not ok:
            parts = []
            if not stable:
                parts.append(f"closed loop A-GP not stable (max Re eig {max_re:.3e})")
            if not psd:
                parts.append(f"P indefinite (min eig {min_eig:.3e}): rho below rho_min?")
            if not res <= self.tol:
                parts.append(f"relative residual {res:.2e} > tol")
            msg = "; ".join(parts)
        return CareSolution(P, ok, bool(psd), bool(stable), res, min_eig, max_re, method,
                            iters, msg, K, (A, B))

    def _refine(self, qn, A, B, r, warm):
        """Newton-Kleinman from P = X[n:] and, if it converged, the verification.

        Returns (CareSolution or None when Newton did not converge, Newton steps). With
        `mems_sim.jit.ENABLED` (and the Kronecker form) one compiled call does both
        (`riccati_kernels.newton_verify`); else `_newton` and `_fast_verify`.
        """
        if jit.ENABLED and self._kron:
            if not B.flags.writeable:          # the kernel's signature takes writeable arrays
                B = B.copy()
            conv, res, k, den, P, K, psd, stable, min_eig, max_re = newton_verify(
                self._H3, self._Pv, warm, self._den, qn, self.tol, self.newton_target,
                self.max_newton, PSD_RTOL, STAB_RTOL, B, float(r))
            self._den = den
            if not conv:
                return None, k
            method = "newton" if warm else ("schur" if k == 0 else "schur+newton")
            return self._verified(A, B, P, K, psd, stable, res, min_eig, max_re, method, k), k
        conv, res, k = self._newton(qn, warm=warm)
        if not conv:
            return None, k
        method = "newton" if warm else ("schur" if k == 0 else "schur+newton")
        return self._fast_verify(A, B, r, res, method, k), k

    def _done(self, sol: CareSolution) -> CareSolution:
        if sol.ok:
            self._P_prev = self._P if self._last_ok else None
            self._P = sol.P
            self._last_ok = True
            self.last_valid = sol.P
        else:
            self.failures += 1
            self._last_ok = False
        self.last_solution = sol
        return sol

    # ---------------------------------------------------------------- solve
    def solve(self, A, B, Q, r, rho, L=None) -> CareSolution:
        """Verified solve of (6.111) for this tick; see the class docstring."""
        self.calls += 1
        A = np.asarray(A, dtype=float)
        if A.ndim != 2 or A.shape[0] != A.shape[1] or A.shape[0] < 1:
            raise ValueError(f"A must be square n x n, got shape {A.shape}")
        n = A.shape[0]
        if n != self._n:
            self._setup(n)
        B = np.asarray(B, dtype=float)
        if B.ndim == 1 and B.shape[0] == n:
            B = B.reshape(n, 1)
        if B.ndim != 2 or B.shape[0] != n:
            raise ValueError(f"B must be {n} x m or length-{n} 1-D, got shape {B.shape}")
        if not (0.0 < r < math.inf) or not rho > 0.0:
            raise ValueError(f"need finite r > 0 and rho > 0 (got r={r!r}, rho={rho!r})")
        if Q is not self._Q_src:
            _check_Q(Q, n)
            self._Q_src = Q
        Q = np.asarray(Q, dtype=float)
        if rho != self._rho_c:
            self._rho_c = rho
            self._cvec[0] = 0.0 if rho == math.inf else 1.0 / (rho * rho)
        if L is not None:
            L = _as_columns(L, n, "L", "q")

        # H3 = [[A, -G], [A, 0], [0, -G], [Q, A^T]],  G = (2/r) B B^T - (1/rho^2) L L^T
        if (jit.ENABLED and self._kron and L is None and A.flags.writeable
                and B.flags.writeable and Q.flags.writeable):
            finite, qn = assemble_hamiltonian(A, B, Q, float(r), self._cvec[0], self._H3)
            if not finite:
                return self._done(CareSolution(P=None, ok=False, method="per-tick",
                                               message="non-finite (or overflowing) input A, B, Q or L"))
            return self._fast_path(A, B, Q, r, rho, L, qn)
        if r != self._r_c:
            self._r_c = r
            nn = n * n
            np.multiply(self._S_bb, -2.0 / r, out=self._S[:, nn:2 * nn])
        v = np.concatenate((A.reshape(-1), np.dot(B, B.T).reshape(-1), Q.reshape(-1), self._cvec))
        if not (math.isfinite(float(np.dot(v, v))) and (L is None or np.all(np.isfinite(L)))):
            return self._done(CareSolution(P=None, ok=False, method="per-tick",
                                           message="non-finite (or overflowing) input A, B, Q or L"))
        np.dot(self._S, v, out=self._H3f)
        if L is not None:
            if rho != math.inf:  # replace the default I/rho^2 by L L^T/rho^2
                LL = (np.dot(L, L.T) - self._I) * (1.0 / (rho * rho))
                self._H_mG += LL
                self._H_mG2 += LL
        qn = math.sqrt(float(np.vdot(Q, Q)))
        return self._fast_path(A, B, Q, r, rho, L, qn)

    def _fast_path(self, A, B, Q, r, rho, L, qn) -> CareSolution:
        """From H3: warm (extrapolated) Newton, then ordered Schur + Newton, then fallback."""
        sol = None
        Pv = self._Pv
        if self._P is not None:
            if self.extrapolate and self._P_prev is not None:
                np.multiply(self._P, 2.0, out=Pv)
                Pv -= self._P_prev
            else:
                np.copyto(Pv, self._P)
            sol, k = self._refine(qn, A, B, r, warm=True)
            self.newton_steps += k
            if sol is not None and sol.ok:
                self.fast_ok += 1
                return self._done(sol)
        Ps = self._schur()
        if Ps is not None:
            np.copyto(Pv, Ps)
            refined, k = self._refine(qn, A, B, r, warm=False)
            self.newton_steps += k
            if refined is not None:
                sol = refined
                if sol.ok:
                    self.fast_ok += 1
                    return self._done(sol)
        if self.trust_fast_infeasible:
            if sol is not None and sol.stable and sol.residual <= self.tol and not sol.psd:
                sol.message = "stabilizing solution is indefinite: rho below rho_min; " + sol.message
                return self._done(sol)
            if Ps is None and self._schur_axis:
                return self._done(CareSolution(
                    P=None, ok=False, method="schur",
                    message="Hamiltonian has eigenvalue(s) on/near the imaginary axis: (6.80) violated"))
        if not self.fallback:
            if sol is None:
                sol = CareSolution(P=None, ok=False, method="per-tick",
                                   message="fast path did not converge")
            return self._done(sol)

        # ---- robust fallback
        self.fallbacks += 1
        try:
            sol = solve_hinf_care(A, B, Q, r, rho, L, tol=self.tol)
        except ValueError as exc:
            sol = CareSolution(P=None, ok=False, method="fallback",
                               message=f"fallback rejected input: {exc}")
        sol.method = "fallback:" + sol.method
        return self._done(sol)
