"""Fast verified solves of (6.111) for the controller's slowly varying sequence of problems."""

import math
from typing import Optional

import numpy as np
import scipy.linalg as sla
from scipy.linalg import lapack as _lapack

from mems_control.numerics.riccati.care import (PSD_RTOL, STAB_RTOL, CareSolution,
                                                solve_hinf_care)
from mems_control.numerics.riccati.inputs import as_columns, check_Q, check_r_rho, check_square
from mems_control.numerics.riccati.kernels import assemble_hamiltonian, newton_verify
from mems_sim import jit

_NON_FINITE = "non-finite (or overflowing) input A, B, Q or L"


def _lhp(wr, wi):
    """Select the eigenvalues in the open left half-plane (for dgees)."""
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
    Newton + verification run as one compiled call (``kernels``);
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
        """Return the CareSolution of a verified candidate (ok iff PSD, stable, res <= tol)."""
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
        (`kernels.newton_verify`); else `_newton` and `_fast_verify`.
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
        """Solve (6.111) for this tick, verified; see the class docstring."""
        self.calls += 1
        A = check_square(A)
        n = A.shape[0]
        if n != self._n:
            self._setup(n)
        B = as_columns(B, n, "B", "m")
        r, rho = check_r_rho(r, rho)
        if Q is not self._Q_src:
            check_Q(Q, n)
            self._Q_src = Q
        Q = np.asarray(Q, dtype=float)
        if rho != self._rho_c:
            self._rho_c = rho
            self._cvec[0] = 0.0 if rho == math.inf else 1.0 / (rho * rho)
        if L is not None:
            L = as_columns(L, n, "L", "q")

        # H3 = [[A, -G], [A, 0], [0, -G], [Q, A^T]],  G = (2/r) B B^T - (1/rho^2) L L^T
        if (jit.ENABLED and self._kron and L is None and A.flags.writeable
                and B.flags.writeable and Q.flags.writeable):
            finite, qn = assemble_hamiltonian(A, B, Q, float(r), self._cvec[0], self._H3)
            if not finite:
                return self._done(CareSolution(P=None, ok=False, method="per-tick",
                                               message=_NON_FINITE))
            return self._fast_path(A, B, Q, r, rho, L, qn)
        if r != self._r_c:
            self._r_c = r
            nn = n * n
            np.multiply(self._S_bb, -2.0 / r, out=self._S[:, nn:2 * nn])
        v = np.concatenate((A.reshape(-1), np.dot(B, B.T).reshape(-1), Q.reshape(-1), self._cvec))
        if not (math.isfinite(float(np.dot(v, v))) and (L is None or np.all(np.isfinite(L)))):
            return self._done(CareSolution(P=None, ok=False, method="per-tick",
                                           message=_NON_FINITE))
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
                sol.message = ("stabilizing solution is indefinite: rho below rho_min; "
                               + sol.message)
                return self._done(sol)
            if Ps is None and self._schur_axis:
                return self._done(CareSolution(
                    P=None, ok=False, method="schur",
                    message="Hamiltonian has eigenvalue(s) on/near the imaginary axis: "
                    "(6.80) violated"))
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
