"""The H∞ Kalman filter's covariance updates (6.124)–(6.125), compiled (numba, `mems_sim.jit`).

They are the counterparts of `HInfinityKalmanFilter._time_update`'s covariance part (6.125)
and of `_measurement_update` (6.124) for the usual tick (a sample, P⁻ and N positive
definite); every other case returns ok = False and the caller takes the reference path.

Same formulas and factorizations as the numpy/LAPACK path (Φ = T4(A h)^substeps by repeated
squaring, P⁻ = Φ P Φᵀ + Q; P⁻ = L Lᵀ, N = I − θ LᵀWL + (CL)ᵀR⁻¹(CL) = G Gᵀ, P = S Sᵀ with
S = L G⁻ᵀ, K = P Cᵀ R⁻¹), in other summation orders: not bit-identical, agreement to
~1e-15 relative (test_compiled_kernels.py states the tolerances).
"""
import math

import numpy as np

from mems_sim.jit import kernel

_M = 'float64[:, ::1]'


@kernel()
def _matmul(X, Y):
    n, p = X.shape[0], Y.shape[1]
    out = np.empty((n, p))
    for i in range(n):
        for j in range(p):
            s = 0.0
            for k in range(X.shape[1]):
                s += X[i, k] * Y[k, j]
            out[i, j] = s
    return out


@kernel()
def _matmul_t(X, Y):
    """X Yᵀ."""
    n, p = X.shape[0], Y.shape[0]
    out = np.empty((n, p))
    for i in range(n):
        for j in range(p):
            s = 0.0
            for k in range(X.shape[1]):
                s += X[i, k] * Y[j, k]
            out[i, j] = s
    return out


@kernel()
def _symmetrize(P):
    """P ← ½(P + Pᵀ) in place; True if every entry is finite."""
    n = P.shape[0]
    finite = True
    for i in range(n):
        for j in range(i, n):
            v = 0.5 * (P[i, j] + P[j, i])
            P[i, j] = v
            P[j, i] = v
            if not (v - v == 0.0):
                finite = False
    return finite


@kernel()
def _cholesky_lower(M):
    """(L, ok): M = L Lᵀ from M's lower triangle (as potrf); ok False if not PD."""
    n = M.shape[0]
    L = np.zeros((n, n))
    for j in range(n):
        s = M[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        if not s > 0.0:              # also nan
            return L, False
        d = math.sqrt(s)
        L[j, j] = d
        for i in range(j + 1, n):
            s = M[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            L[i, j] = s / d
    return L, True


@kernel(f'{_M}({_M}, float64, int64)')
def rk4_transition(A, Ts, substeps):
    """Φ = T4(A h)^substeps, h = Ts/substeps, T4(Z) = I + Z + Z²/2 + Z³/6 + Z⁴/24."""
    n = A.shape[0]
    Z = A * (Ts / substeps)
    T = Z / 4.0
    for div in (3.0, 2.0, 1.0):            # Horner: I + Z (I + Z (I + Z (I + Z/4)/3)/2)
        for i in range(n):
            T[i, i] += 1.0
        T = _matmul(Z, T) / div
    for i in range(n):
        T[i, i] += 1.0
    Phi = np.eye(n)
    first = True
    k = substeps
    while True:                            # T^substeps by repeated squaring
        if k & 1:
            if first:
                Phi = T.copy()
                first = False
            else:
                Phi = _matmul(Phi, T)
        k >>= 1
        if k == 0:
            return Phi
        T = _matmul(T, T)


@kernel(f'Tuple(({_M}, boolean))({_M}, {_M}, {_M}, float64, int64)')
def covariance_time_update(A, P, Q, Ts, substeps):
    """(P⁻(k+1), finite) = (sym(Φ P Φᵀ + Q), all finite), Φ = `rk4_transition(A, Ts, ...)`."""
    Phi = rk4_transition(A, Ts, substeps)
    out = _matmul_t(_matmul(Phi, P), Phi)
    out += Q
    return out, _symmetrize(out)


@kernel(f'Tuple((float64[::1], {_M}, float64[::1], boolean))(float64[::1], {_M}, float64[:], '
        f'int64[::1], {_M}, float64, {_M})')
def measurement_update(x_prior, P_prior, y, idx, W, theta, Rinv):
    """(x̂, P, innovation, ok) of (6.124) for a sample y of the states `idx`.

    ok is False (nothing computed) when P⁻ or N is not positive definite: the caller's
    reference path then repairs P⁻ or falls back to θ = 0, and counts it.
    """
    n, m = P_prior.shape[0], idx.shape[0]
    x = x_prior.copy()
    innov = np.empty(m)
    L, ok = _cholesky_lower(P_prior)
    if not ok:
        return x, P_prior, innov, False
    N = np.zeros((n, n))
    if theta != 0.0:
        WL = _matmul(W, L)
        for i in range(n):
            for j in range(n):
                s = 0.0
                for k in range(n):
                    s += L[k, i] * WL[k, j]
                N[i, j] = -theta * s
    for i in range(n):
        N[i, i] += 1.0
    for i in range(n):                      # + (CL)ᵀ R⁻¹ (CL), CL = L[idx, :]
        for j in range(n):
            s = 0.0
            for a in range(m):
                t = 0.0
                for b in range(m):
                    t += Rinv[a, b] * L[idx[b], j]
                s += L[idx[a], i] * t
            N[i, j] += s
    G, ok = _cholesky_lower(N)
    if not ok:
        return x, P_prior, innov, False
    Gi = np.zeros((n, n))                   # G⁻¹ (lower), forward substitution
    for j in range(n):
        Gi[j, j] = 1.0 / G[j, j]
        for i in range(j + 1, n):
            s = 0.0
            for k in range(j, i):
                s += G[i, k] * Gi[k, j]
            Gi[i, j] = -s / G[i, i]
    S = _matmul_t(L, Gi)                    # S = L G⁻ᵀ
    P = _matmul_t(S, S)                     # P = S Sᵀ
    _symmetrize(P)
    for a in range(m):
        innov[a] = y[a] - x_prior[idx[a]]
    for i in range(n):                      # x̂ = x̂⁻ + P Cᵀ R⁻¹ (y − C x̂⁻)
        s = 0.0
        for a in range(m):
            t = 0.0
            for b in range(m):
                t += P[i, idx[b]] * Rinv[b, a]
            s += t * innov[a]
        x[i] = x_prior[i] + s
    return x, P, innov, True
