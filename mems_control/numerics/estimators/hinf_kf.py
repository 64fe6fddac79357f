"""Discrete-time H-infinity Kalman filter on the per-tick linearization (6.124)–(6.125).

Measurement update (6.124) and time update (6.125)::

    D(k)     = [I − θ W P⁻(k) + Cᵀ R⁻¹ C P⁻(k)]⁻¹
    K(k)     = P⁻(k) D(k) Cᵀ R⁻¹
    x̂(k)     = x̂⁻(k) + K(k) [y(k) − C x̂⁻(k)]
    x̂⁻(k+1)  = RK4 of the nonlinear model over Ts from x̂(k), u(k) held
    P⁻(k+1)  = Φ(k) P⁻(k) D(k) Φ(k)ᵀ + Q

valid while M(k) = P⁻(k)⁻¹ − θ W + Cᵀ R⁻¹ C is positive definite. Since D = (M P⁻)⁻¹, the
posterior covariance is P(k) = P⁻ D = M⁻¹ and K = P Cᵀ R⁻¹. With P⁻ = L Lᵀ (Cholesky) the
congruent matrix N = Lᵀ M L = I − θ LᵀWL + (CL)ᵀR⁻¹(CL) is positive definite iff M is, so a
Cholesky factor of N is both the validity test and the update (P = L N⁻¹ Lᵀ): no inverse of
P⁻, and P is symmetric positive definite by construction. θ = 0 is the Kalman filter.

Φ(k): the transition of A = ∂f/∂x at x̂(k) over Ts. Default ``transition='rk4'`` uses
Φ = T4(A h)^substeps, h = Ts/substeps, T4(Z) = I + Z + Z²/2 + Z³/6 + Z⁴/24: the exact map
of the RK4 propagation for a linear(ized) system, so P propagates with the same discrete map
as x̂ (for a linear model θ = 0 is then exactly the discrete KF of what is simulated). It
differs from expm(A Ts) by O((‖A‖h)⁵) per sub-step (≈1e-13 for the VdP–Duffing MEMS) and costs
a few 4×4 products; ``transition='expm'`` is available. B(t) enters the state propagation only.

Missing sample (y is None): the measurement carries no information (the R → ∞ limit of
(6.124)): x̂ = x̂⁻ and D = (I − θ W P⁻)⁻¹, i.e. P = (P⁻⁻¹ − θW)⁻¹ — the H∞ inflation is kept,
so the worst-case recursion is not interrupted by a dropout; θ = 0 gives P = P⁻. When that
inverse does not exist the step is done with θ = 0 (P = P⁻) and counted as a θ fallback.

With `mems_sim.jit.ENABLED` (numba) the covariance time update and the usual measurement
update run as compiled kernels (`hinf_kf_kernels`, same formulas); the rest, and every
repair or fallback, stays on this numpy/LAPACK path, which is also the reference.

No rclpy here: plain numpy/scipy, driven by the estimator node or by scripts and tests.
"""

import math

import numpy as np
import scipy.linalg
from scipy.linalg.lapack import dpotrf, dtrtri

from mems_control.numerics.estimators.hinf_kf_kernels import (
    covariance_time_update, measurement_update)
from mems_control.numerics.weights import weight_matrix
from mems_sim import jit
from mems_sim.models.params import check_finite as check_scalar  # the one number check
from mems_sim.integrate import integrate_period
from mems_sim.simulator import measured_indices

TRANSITIONS = ('rk4', 'expm')


# ----------------------------------------------------------------------------- helpers
def selection(model, measured):
    """Return (indices, C) for the measured state names; C is the m×n selection matrix."""
    measured, idx = measured_indices(model, measured)
    idx = np.array(idx)
    C = np.zeros((len(idx), len(model.state_names)))
    C[np.arange(len(idx)), idx] = 1.0
    return measured, idx, C


def transition_matrix(A, Ts, substeps, method='rk4'):
    """Φ over Ts for ẋ = A x: T4(A h)^substeps (RK4-consistent) or expm(A Ts)."""
    if method == 'expm':
        return scipy.linalg.expm(A * Ts)
    Z = A * (Ts / substeps)
    eye = _eye(A.shape[0])
    T = eye + Z @ (eye + Z @ (eye + Z @ (eye + Z / 4.0) / 3.0) / 2.0)
    Phi = None
    while True:                      # T^substeps by repeated squaring
        if substeps & 1:
            Phi = T if Phi is None else Phi @ T
        substeps >>= 1
        if not substeps:
            return Phi
        T = T @ T


_EYES = {}


def _eye(n):
    """Return a cached, read-only identity (the hot path builds no new one each step)."""
    eye = _EYES.get(n)
    if eye is None:
        eye = _EYES[n] = np.eye(n)
        eye.flags.writeable = False
    return eye


def cholesky_lower(M):
    """Lower Cholesky factor of M (LAPACK potrf), or None if M is not positive definite."""
    L, info = dpotrf(M, lower=1)
    return L if info == 0 else None


def propagate(model, t0, x, u, Ts, substeps):
    """x̂⁻(k+1): RK4 of the nonlinear model from (t0, x), u held over Ts. Returns (x, ok)."""
    _, x_new, reason = integrate_period(model, t0, x, u, Ts, substeps)
    return x_new, reason is None


def check_y(y, m):
    """Return y as a finite float vector of size m, or raise ValueError."""
    if type(y) is np.ndarray and y.shape == (m,) and y.dtype == np.float64:
        # what the nodes pass (the reader's array): checked as floats, ~6x cheaper
        if all(map(math.isfinite, y.tolist())):
            return y
        raise ValueError(f'measurement must be finite, got {y.tolist()}')
    try:
        a = np.asarray(y, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise ValueError(f'measurement must be numeric, got {y!r}') from None
    if a.size != m:
        raise ValueError(f'measurement must have {m} values, got {a.size}')
    if not np.isfinite(a).all():
        raise ValueError(f'measurement must be finite, got {a.tolist()}')
    return a


class _FilterBase:
    """Constructor checks, Q/R/P0/x0 handling and counters shared by both filters."""

    method = None

    def __init__(self, model, measured, Ts, Q, R, P0=None, x0=None, substeps=10,
                 transition='rk4'):
        self.model = model
        self.n = n = int(model.n)
        self.measured, self.C_index, self.C = selection(model, measured)
        self.m = len(self.C_index)
        self.Ts = check_scalar('Ts', Ts)
        if not self.Ts > 0.0:
            raise ValueError(f'Ts must be > 0, got {Ts}')
        if int(substeps) != substeps or int(substeps) < 1:
            raise ValueError(f'substeps must be an integer >= 1, got {substeps}')
        self.substeps = int(substeps)
        if transition not in TRANSITIONS:
            raise ValueError(f'transition must be one of {TRANSITIONS}, got {transition!r}')
        self.transition = transition
        self._Q = weight_matrix('Q', Q, n)
        self._R = weight_matrix('R', R, self.m)
        self._P0 = weight_matrix('P0', np.eye(n) if P0 is None else P0, n)
        self._x0 = self._check_x('x0', np.zeros(n) if x0 is None else x0)
        self.steps = 0
        self.updates_skipped = 0
        self.nonfinite_events = 0
        self.rejected_inputs = 0

    def _check_x(self, name, x):
        a = np.asarray(x, dtype=float).reshape(-1)
        if a.shape != (self.n,) or not np.all(np.isfinite(a)):
            raise ValueError(f'{name} must be {self.n} finite values '
                             f'{tuple(self.model.state_names)}')
        return a.copy()

    def _check_inputs(self, t, y, u_prev):
        try:
            t = check_scalar('t', t)
            u = check_scalar('u_prev', u_prev)
            y = None if y is None else check_y(y, self.m)
        except ValueError:
            self.rejected_inputs += 1
            raise
        return t, y, u

    def _phi(self, x):
        return transition_matrix(self.model.jacobian(x), self.Ts, self.substeps, self.transition)

    @property
    def Q(self):
        return self._Q.copy()

    @property
    def R(self):
        return self._R.copy()

    @property
    def x_prior(self):
        return self._x_prior.copy()

    @property
    def P_prior(self):
        return self._P_prior.copy()

    def _reset_prior(self, x0, P0):
        """Take a new (x0, P0) if given; the prior is back at (x0, P0)."""
        if x0 is not None:
            self._x0 = self._check_x('x0', x0)
        if P0 is not None:
            self._P0 = weight_matrix('P0', P0, self.n)
        self._x_prior, self._P_prior = self._x0.copy(), self._P0.copy()
        self._started = False

    @staticmethod
    def _ok(name, value, size):
        """(ok, reason) of `weights.weight_matrix`: size×size symmetric positive definite."""
        try:
            weight_matrix(name, value, size)
        except ValueError as e:
            return False, str(e)
        return True, ''

    def check_Q(self, Q):
        """(ok, reason) for a new process covariance Q (n×n SPD)."""
        return self._ok('Q', Q, self.n)

    def check_R(self, R):
        """(ok, reason) for a new measurement covariance R (m×m SPD)."""
        return self._ok('R', R, self.m)


# ----------------------------------------------------------------------------- H∞ KF
class HInfinityKalmanFilter(_FilterBase):
    """H∞ Kalman filter (6.124)–(6.125); estimator protocol ``step(t, y, u_prev) -> x̂``."""

    method = 'hinf_kf'

    def __init__(self, model, measured, Ts, Q, R, W=None, theta=0.0, P0=None, x0=None,
                 substeps=10, transition='rk4'):
        super().__init__(model, measured, Ts, Q, R, P0, x0, substeps, transition)
        self._W = weight_matrix('W', np.eye(self.n) if W is None else W, self.n)
        self._set_R_cache()
        self.theta_fallbacks = 0
        self.covariance_repairs = 0
        self._theta = 0.0
        self.reset()
        # Only θ ≥ 0 here: a θ that breaks the condition at P0 is handled per step (fallback,
        # counted); `set_theta` at runtime also refuses a θ that breaks it at the current P⁻.
        theta = check_scalar('theta', theta)
        if theta < 0.0:
            raise ValueError(f'theta must be >= 0, got {theta}')
        self._theta = theta

    # -- state
    def reset(self, x0=None, P0=None):
        """Back to the prior (x0, P0); the next step does no time update. Counters kept."""
        self._reset_prior(x0, P0)
        self._x = self._x0.copy()
        self._P = self._P0.copy()
        self.last_innovation = np.zeros(self.m)
        self.last_theta_ok = True
        self._ahead = None            # the next step's prior, by `predict_ahead`

    @property
    def x(self):
        """Posterior x̂(k)."""
        return self._x.copy()

    @property
    def P(self):
        """Posterior covariance P⁻(k) D(k) = M(k)⁻¹."""
        return self._P.copy()

    @property
    def theta(self):
        return self._theta

    @property
    def W(self):
        return self._W.copy()

    def _set_R_cache(self):
        self._Rinv = np.linalg.inv(self._R)
        self._Rinv = 0.5 * (self._Rinv + self._Rinv.T)

    # -- parameters (refuse with a reason, keep the old value)
    def _condition_factor(self, theta, P_prior, with_measurement=True, count=False):
        """Cholesky of N = I − θ LᵀWL [+ (CL)ᵀR⁻¹(CL)] with P⁻ = LLᵀ, or None if not PD."""
        L = self._chol_prior(P_prior, count)
        N = _eye(self.n)
        if theta != 0.0:
            N = N - theta * (L.T @ self._W @ L)
        if with_measurement:
            CL = L[self.C_index, :]
            N = N + CL.T @ self._Rinv @ CL
        return L, cholesky_lower(N)

    def check_theta(self, theta):
        """(ok, reason): θ ≥ 0, finite, and P⁻⁻¹ − θW + CᵀR⁻¹C > 0 at the current P⁻."""
        try:
            theta = check_scalar('theta', theta)
        except ValueError as e:
            return False, str(e)
        if theta < 0.0:
            return False, f'theta must be >= 0, got {theta}'
        _, G = self._condition_factor(theta, self._P_prior)
        if G is None:
            return False, (f'theta={theta} breaks the H-infinity condition: '
                           'P_prior^-1 - theta*W + C^T R^-1 C is not positive definite')
        return True, ''

    def set_theta(self, theta):
        ok, reason = self.check_theta(theta)
        if not ok:
            raise ValueError(reason)
        self._theta = float(theta)

    def set_Q(self, Q):
        self._Q = weight_matrix('Q', Q, self.n)

    def set_R(self, R):
        self._R = weight_matrix('R', R, self.m)
        self._set_R_cache()

    def check_W(self, W):
        """(ok, reason) for a new weight W (n×n SPD)."""
        return self._ok('W', W, self.n)

    def set_W(self, W):
        self._W = weight_matrix('W', W, self.n)

    # -- recursion
    def _chol_prior(self, P_prior, count=False):
        L = cholesky_lower(P_prior)
        if L is not None:
            return L
        # P⁻ lost definiteness numerically: clamp its eigenvalues and count it.
        if count:
            self.covariance_repairs += 1
        w, V = np.linalg.eigh(0.5 * (P_prior + P_prior.T))
        w = np.maximum(w, 1e-12 * max(1.0, float(np.max(np.abs(w)))))
        return np.linalg.cholesky((V * w) @ V.T)

    def _time_update(self, t, u):
        """Do the time update (6.125) from the stored posterior over [t − Ts, t] with u held.

        The covariance by `hinf_kf_kernels.covariance_time_update` when compiled kernels are
        enabled.
        """
        x, P = self._x, self._P
        x_new, ok = propagate(self.model, t - self.Ts, x, u, self.Ts, self.substeps)
        if jit.ENABLED and self.transition == 'rk4':
            P_new, finite = covariance_time_update(self.model.jacobian(x), P, self._Q,
                                                   self.Ts, self.substeps)
        else:
            Phi = self._phi(x)
            P_new = Phi @ P @ Phi.T + self._Q
            P_new = 0.5 * (P_new + P_new.T)
            finite = np.isfinite(P_new).all()
        if not ok or not finite:
            self.nonfinite_events += 1
            if not np.isfinite(x_new).all():
                x_new = x.copy()
            if not np.isfinite(P_new).all():
                P_new = P + self._Q
        return x_new, P_new

    def _measurement_update(self, x_prior, P_prior, y):
        """(6.124) via N = Lᵀ M L; θ = 0 when the condition fails. Returns (x, P)."""
        theta = self._theta
        if jit.ENABLED and y is not None:
            x, P, innov, ok = measurement_update(x_prior, P_prior, y, self.C_index, self._W,
                                                 theta, self._Rinv)
            if ok:
                self.last_theta_ok = True
                self.last_innovation = innov
                return x, P
        if y is None and theta == 0.0:
            self.last_theta_ok = True
            return x_prior.copy(), P_prior.copy()
        L, G = self._condition_factor(theta, P_prior, y is not None, count=True)
        self.last_theta_ok = G is not None
        if G is None:
            self.theta_fallbacks += 1
            if y is None:
                return x_prior.copy(), P_prior.copy()
            L, G = self._condition_factor(0.0, P_prior, True)
        S = L @ dtrtri(G, lower=1)[0].T      # P = L N⁻¹ Lᵀ = S Sᵀ, S = L G⁻ᵀ
        P = S @ S.T
        P = 0.5 * (P + P.T)
        if y is None:
            return x_prior.copy(), P
        innov = y - x_prior[self.C_index]
        self.last_innovation = innov
        K = P[:, self.C_index] @ self._Rinv  # K = P⁻ D Cᵀ R⁻¹ = P Cᵀ R⁻¹
        return x_prior + K @ innov, P

    def predict_ahead(self, t, u_prev):
        """Do now the time update (6.125) of the next `step(t, ·, u_prev)`.

        A real-time node calls it once the command is known, so that when the measurement comes
        only the measurement update is left. `step` takes it if nothing changed in between (the
        same t and u_prev, posterior, Q, model, Ts, substeps), else it is redone there; the
        result is the same either way, bit for bit.
        """
        t, u = check_scalar('t', t), check_scalar('u_prev', u_prev)
        if not self._started:
            return
        events = self.nonfinite_events
        x_prior, P_prior = self._time_update(t, u)
        self._ahead = (t, u, self._x, self._P, self._Q, self.model, self.Ts, self.substeps,
                       x_prior, P_prior, self.nonfinite_events - events)
        self.nonfinite_events = events         # counted when `step` takes it

    def _prior_ahead(self, t, u):
        """Return the prior `predict_ahead` made for (t, u) if still valid, else None."""
        ahead, self._ahead = self._ahead, None
        if ahead is None:
            return None
        at, au, x, P, Q, model, Ts, substeps, x_prior, P_prior, events = ahead
        if (at == t and au == u and x is self._x and P is self._P and Q is self._Q
                and model is self.model and Ts == self.Ts and substeps == self.substeps):
            self.nonfinite_events += events
            return x_prior, P_prior
        return None

    def step(self, t, y, u_prev):
        """Do one tick: time update (6.125) with u_prev, then measurement update (6.124) with y.

        y None: a missing sample. Returns a copy of x̂(k). ValueError on a bad y, the state kept.
        """
        t, y, u = self._check_inputs(t, y, u_prev)
        if self._started:
            x_prior, P_prior = self._prior_ahead(t, u) or self._time_update(t, u)
        else:
            x_prior, P_prior = self._x0.copy(), self._P0.copy()
        if y is None:
            self.updates_skipped += 1
        x, P = self._measurement_update(x_prior, P_prior, y)
        # a sum is finite only if every term is (an overflowing sum of finite terms is taken
        # as non-finite too: the prior is kept, as for a NaN); ~1/3 of two isfinite().all()
        if not (math.isfinite(x.sum()) and math.isfinite(P.sum())):
            self.nonfinite_events += 1
            x, P = x_prior.copy(), P_prior.copy()
        self._x_prior, self._P_prior = x_prior, P_prior
        self._x, self._P = x, P
        self._started = True
        self.steps += 1
        return x.copy()

    def diagnostics(self):
        """Counters and health figures for /diagnostics; the extra states' estimates."""
        extra = getattr(self.model, 'extra', ())     # an `augmented.AugmentedModel`'s
        values = self._x[self.n - len(extra):].tolist() if extra else []
        return {
            **{f'estimate_{name}': v for name, v in zip(extra, values)},
            'method': self.method,
            'steps': self.steps,
            'theta': self._theta,
            'theta_fallbacks': self.theta_fallbacks,
            'last_theta_ok': self.last_theta_ok,
            'updates_skipped': self.updates_skipped,
            'nonfinite_events': self.nonfinite_events,
            'covariance_repairs': self.covariance_repairs,
            'rejected_inputs': self.rejected_inputs,
            'trace_P': float(np.trace(self._P)),
            'innovation_norm': float(np.linalg.norm(self.last_innovation)),
        }
