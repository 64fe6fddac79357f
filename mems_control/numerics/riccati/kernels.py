"""Newton–Kleinman refinement of the per-tick (6.111) solve and its verification, compiled.

The numba counterpart of `PerTickRiccatiSolver._newton` followed by `_fast_verify`, the
same decisions on the same quantities: from P₀, Newton–Kleinman steps
(A − GP)ᵀ D + D (A − GP) = Res(P), P ← P − D, Res(P) = AᵀP + PA + Q − PGP, each Lyapunov
equation solved in its symmetric Kronecker form (n(n+1)/2 unknowns, Gaussian elimination
with partial pivoting); the relative residual ‖Res‖_F / (2‖PA‖_F + ‖Q‖_F + ‖PGP‖_F); then
P ≥ 0 (eigvalsh), A − GP stable (`small_eig.eig_real`) and the gain K = (1/r) BᵀP (6.112).
It reads A, −G and Q from the solver's buffer H3 = [[A, −G], [A, 0], [0, −G], [Q, Aᵀ]].
Not bit-identical to the LAPACK path (other summation orders): P agrees to ~1e-15 relative
for the same number of steps (test_compiled_kernels.py states the tolerances).
"""
import math

import numpy as np

from mems_control.numerics.riccati.small_eig import eig_real
from mems_sim.jit import kernel

_M = 'float64[:, ::1]'
_SIG = (f'Tuple((boolean, float64, int64, float64, {_M}, {_M}, boolean, boolean, float64, '
        f'float64))({_M}, {_M}, boolean, float64, float64, float64, float64, int64, float64, '
        f'float64, float64[:, :], float64)')


@kernel(f'Tuple((boolean, float64))(float64[:, :], float64[:, :], float64[:, :], float64, '
        f'float64, {_M})')
def assemble_hamiltonian(A, B, Q, r, cinv, H3):
    """H3 = [[A, −G], [A, 0], [0, −G], [Q, Aᵀ]] in place, G = (2/r) BBᵀ − cinv I (L = I).

    Returns (finite, ‖Q‖_F): finite is False when A, BBᵀ, Q or cinv is not finite or their
    sum of squares overflows (the reference's test on its input vector), H3 then unusable.
    """
    n = A.shape[0]
    c = -2.0 / r
    ss = cinv * cinv
    qq = 0.0
    for i in range(n):
        for j in range(n):
            a = A[i, j]
            q = Q[i, j]
            bb = 0.0
            for k in range(B.shape[1]):
                bb += B[i, k] * B[j, k]
            ss += a * a + bb * bb + q * q
            qq += q * q
            g = c * bb
            if i == j:
                g += cinv
            H3[i, j] = a
            H3[i, n + j] = g
            H3[n + i, j] = a
            H3[n + i, n + j] = 0.0
            H3[2 * n + i, j] = 0.0
            H3[2 * n + i, n + j] = g
            H3[3 * n + i, j] = q
            H3[3 * n + i, n + j] = A[j, i]
    return ss - ss == 0.0, math.sqrt(qq)


@kernel()
def _evaluate(A, mG, Q, P, Ac, Res, qn, exact):
    """Ac = A − GP and Res(P) in place; returns (‖Res‖_F, den).

    den = 2‖PA‖_F + ‖Q‖_F + ‖PGP‖_F when `exact` (else 0).
    """
    n = P.shape[0]
    GP = np.zeros((n, n))            # −G P
    for i in range(n):
        for j in range(n):
            s = 0.0
            for k in range(n):
                s += mG[i, k] * P[k, j]
            GP[i, j] = s
            Ac[i, j] = A[i, j] + s
    s_r = 0.0
    s_pa = 0.0
    s_pgp = 0.0
    for i in range(n):
        for j in range(n):
            pac = 0.0
            atp = 0.0
            pa = 0.0
            pgp = 0.0
            for k in range(n):
                pac += P[i, k] * Ac[k, j]
                atp += A[k, i] * P[k, j]
                pa += P[i, k] * A[k, j]
                pgp += P[i, k] * GP[k, j]
            v = pac + (Q[i, j] + atp)
            Res[i, j] = v
            s_r += v * v
            s_pa += pa * pa
            s_pgp += pgp * pgp
    den = 2.0 * math.sqrt(s_pa) + qn + math.sqrt(s_pgp) if exact else 0.0
    return math.sqrt(s_r), den


@kernel()
def _lyapunov_step(Ac, Res, P):
    """P ← P − D with Acᵀ D + D Ac = Res, D symmetric (Kronecker form); False if singular."""
    n = P.shape[0]
    ns = n * (n + 1) // 2
    ia = np.empty(ns, dtype=np.int64)
    ib = np.empty(ns, dtype=np.int64)
    u = 0
    for a in range(n):
        for b in range(a, n):
            ia[u] = a
            ib[u] = b
            u += 1
    M = np.zeros((ns, ns))
    x = np.empty(ns)
    for u in range(ns):
        a, b = ia[u], ib[u]
        x[u] = Res[a, b]
        for v in range(ns):
            c, d = ia[v], ib[v]
            m = 0.0
            if b == d:
                m += Ac[c, a]
            if a == c:
                m += Ac[d, b]
            if c != d:
                if b == c:
                    m += Ac[d, a]
                if a == d:
                    m += Ac[c, b]
            M[u, v] = m
    for j in range(ns):                         # LU with partial pivoting (as dgesv)
        piv = j
        big = abs(M[j, j])
        for i in range(j + 1, ns):
            if abs(M[i, j]) > big:
                big = abs(M[i, j])
                piv = i
        if M[piv, j] == 0.0:
            return False
        if piv != j:
            for k in range(ns):
                M[j, k], M[piv, k] = M[piv, k], M[j, k]
            x[j], x[piv] = x[piv], x[j]
        for i in range(j + 1, ns):
            f = M[i, j] / M[j, j]
            if f != 0.0:
                for k in range(j + 1, ns):
                    M[i, k] -= f * M[j, k]
                x[i] -= f * x[j]
    for j in range(ns - 1, -1, -1):
        s = x[j]
        for k in range(j + 1, ns):
            s -= M[j, k] * x[k]
        x[j] = s / M[j, j]
    for v in range(ns):
        c, d = ia[v], ib[v]
        P[c, d] -= x[v]
        if c != d:
            P[d, c] -= x[v]
    return True


@kernel(_SIG)
def newton_verify(H3, P0, warm, den_prev, qn, tol, target, max_newton, psd_rtol, stab_rtol,
                  B, r):
    """Newton–Kleinman from P0, then the verification of the result.

    Returns (converged, res, steps, den, P, K, psd, stable, min_eig P, max Re eig(A − GP)):
    `warm` first estimates the residual with the previous tick's denominator `den_prev`
    (only to decide whether to step; acceptance is on the exact residual), and `den` is the
    denominator of the last exact residual (else `den_prev`). The verification fields are
    meaningful only when converged.
    """
    n = P0.shape[0]
    A = H3[:n, :n]
    mG = H3[:n, n:]
    Q = H3[3 * n:, :n]
    P = P0.copy()
    Ac = np.empty((n, n))
    Res = np.empty((n, n))
    K = np.zeros((B.shape[1], n))
    inf = math.inf
    den = den_prev
    if warm and den_prev > 0.0:
        rn, _ = _evaluate(A, mG, Q, P, Ac, Res, qn, False)
        if not rn < inf:
            return False, inf, 0, den, P, K, False, False, math.nan, math.nan
        res = rn / den_prev
        if res <= 0.5 * target:
            rn, d = _evaluate(A, mG, Q, P, Ac, Res, qn, True)
            res = rn / d if d > 0.0 else rn
            if res < inf:
                den = d
    else:
        rn, d = _evaluate(A, mG, Q, P, Ac, Res, qn, True)
        res = rn / d if d > 0.0 else rn
        if res < inf:
            den = d
    if not res < inf:
        return False, inf, 0, den, P, K, False, False, math.nan, math.nan
    res0 = res
    prev = inf
    k = 0
    while res > target:
        if res <= tol and res > 0.1 * prev:        # stalled at rounding level
            break
        if k >= max_newton or res > 1e6 * max(res0, tol):
            return False, res, k, den, P, K, False, False, math.nan, math.nan
        if not _lyapunov_step(Ac, Res, P):
            return False, res, k, den, P, K, False, False, math.nan, math.nan
        k += 1
        prev = res
        rn, d = _evaluate(A, mG, Q, P, Ac, Res, qn, True)
        res = rn / d if d > 0.0 else rn
        if not res < inf:
            return False, inf, k, den, P, K, False, False, math.nan, math.nan
        den = d
    if not res <= tol:
        return False, res, k, den, P, K, False, False, math.nan, math.nan
    # verification: P >= 0, A - G P stable, gain
    w = np.linalg.eigvalsh(P)
    min_eig = w[0]
    psd = min_eig >= -psd_rtol * max(1.0, abs(min_eig), abs(w[n - 1]))
    wr, _, ok = eig_real(Ac)
    max_re = math.nan
    stable = False
    if ok:
        max_re = wr[0]
        big = abs(wr[0])
        for i in range(1, n):
            max_re = max(max_re, wr[i])
            big = max(big, abs(wr[i]))
        stable = max_re < -stab_rtol * max(1.0, big)
    inv_r = 1.0 / r
    for i in range(B.shape[1]):
        for j in range(n):
            s = 0.0
            for k2 in range(n):
                s += B[k2, i] * P[k2, j]
            K[i, j] = s * inv_r
    return True, res, k, den, P, K, psd, stable, min_eig, max_re
