"""Input checks shared by the (6.111) solvers: shapes, finiteness, r > 0, ρ > 0, Q ≥ 0."""

import math
from typing import Tuple

import numpy as np

#: Tolerance of the symmetry and PSD checks of Q.
Q_RTOL = 1e-10


def check_square(A) -> np.ndarray:
    """Return `A` as a square n x n float matrix, n >= 1."""
    A = np.asarray(A, dtype=float)
    shape = A.shape
    if len(shape) != 2 or shape[0] != shape[1] or shape[0] < 1:
        raise ValueError(f"A must be a square n x n matrix, got shape {A.shape}")
    return A


def as_columns(M, n: int, name: str, cols: str) -> np.ndarray:
    """Return `M` as an n x `cols` float matrix (a length-n vector is one column)."""
    M = np.asarray(M, dtype=float)
    if M.ndim == 1:
        M = M.reshape(-1, 1)
    shape = M.shape
    if len(shape) != 2 or shape[0] != n or shape[1] < 1:
        raise ValueError(f"{name} must be n x {cols} (or length-n 1-D) with n={n}, "
                         f"got shape {M.shape}")
    return M


def check_r_rho(r, rho) -> Tuple[float, float]:
    """Return (r, ρ) as floats: r finite and > 0, ρ > 0 (ρ = inf allowed: plain LQR)."""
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


def check_Q(Q, n: int) -> np.ndarray:
    """Return `Q` as a symmetric positive semidefinite n x n float matrix."""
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


def validate(A, B, Q, r, rho, L):
    """Check and convert (A, B, Q, r, ρ, L): finite, shapes agreeing, r > 0, ρ > 0, Q ≥ 0."""
    A = check_square(A)
    n = A.shape[0]
    if not np.all(np.isfinite(A)):
        raise ValueError("A contains non-finite entries")
    B = as_columns(B, n, "B", "m")
    if not np.all(np.isfinite(B)):
        raise ValueError("B contains non-finite entries")
    Q = check_Q(Q, n)
    r, rho = check_r_rho(r, rho)
    if L is not None:
        L = as_columns(L, n, "L", "q")
        if not np.all(np.isfinite(L)):
            raise ValueError("L contains non-finite entries")
    return A, B, Q, r, rho, L
