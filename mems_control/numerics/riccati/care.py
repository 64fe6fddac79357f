"""Verified solve of the H∞ game Riccati equation (6.111).

The equation, corrected::

    A^T P + P A + Q - P G P = 0,   G = (2/r) B B^T - (1/rho^2) L L^T,

with control law u = -(1/r) B^T P e (6.112).  A usable solution must be
symmetric PSD and *stabilizing*: A - G P Hurwitz (the stable invariant
subspace of the Hamiltonian H = [[A, -G], [-Q, -A^T]]).  The Hamiltonian
having no imaginary-axis eigenvalues is the (6.80) condition: necessary,
not sufficient (the stabilizing solution may be indefinite when rho is
below rho_min, and scipy returns such a P without complaint).
"""

import math
import warnings
from dataclasses import dataclass, field
from typing import Optional

import numpy as np
import scipy.linalg as sla

from mems_control.numerics.riccati.inputs import as_columns, check_r_rho, validate

#: PSD tolerance: min eig(P) >= -PSD_RTOL * max(1, ||P||_2).
PSD_RTOL = 1e-9
#: Stability margin: max Re eig(A - G P) < -STAB_RTOL * max(1, max |eig(A - G P)|).
STAB_RTOL = 1e-12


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
        """Largest real part of eig(A - (1/r) B B^T P) (nan if unavailable)."""
        ev = self.eig_control
        return math.nan if ev is None else float(np.max(ev.real))


def hinf_G(B, r, rho, L=None) -> np.ndarray:
    """G = (2/r) B B^T - (1/rho^2) L L^T of (6.111); L = I by default, rho=inf drops L."""
    B = np.asarray(B, dtype=float)
    if B.ndim == 1:
        B = B.reshape(-1, 1)
    n = B.shape[0]
    r, rho = check_r_rho(r, rho)
    G = (2.0 / r) * (B @ B.T)
    if math.isfinite(rho):
        if L is None:
            G[np.diag_indices(n)] -= 1.0 / rho**2
        else:
            L = as_columns(L, n, "L", "q")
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


def hamiltonian(A, G, Q) -> np.ndarray:
    """H = [[A, -G], [-Q, -A^T]], the Hamiltonian of (6.111)."""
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

    Returns (P or None, message).
    """
    n = A.shape[0]
    H = hamiltonian(A, G, Q)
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


def solve_hinf_care(A, B, Q, r, rho, L=None, tol=1e-9) -> CareSolution:
    """Robust, verified solve of the game CARE (6.111).

    scipy.linalg.solve_continuous_are with B_aug = [B, L] and the indefinite
    R = diag(r/2 I_m, -rho^2 I_q) (rho = inf: plain LQR, R = r/2 I_m), then
    verification (PSD, A - G P stable, relative residual <= tol).  On scipy
    failure an ordered-Schur solve is tried.  Raises ValueError only for bad
    inputs; numerical failure gives ``ok=False`` with ``message``.
    """
    A, B, Q, r, rho, L = validate(A, B, Q, r, rho, L)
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
            sol = _verify(A, B, Q, G, r, Pc, tol, "schur" if k == 0 else "schur+newton",
                          iterations=k)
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
