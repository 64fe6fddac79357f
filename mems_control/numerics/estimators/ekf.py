"""Extended Kalman filter on filterpy's ExtendedKalmanFilter: the θ = 0 case of (6.124)–(6.125).

Same constructor and ``step(t, y, u_prev) -> x̂`` protocol as `HInfinityKalmanFilter`
(method ``ekf`` of the estimator node). filterpy's `predict_x` is overridden to propagate the
nonlinear model with RK4 over Ts (u held), F = Φ = T4(A h)^substeps at the posterior (see
hinf_kf), HJacobian = C and Hx = C x; filterpy's Joseph-form update gives P. A missing
sample (y None) skips the update (posterior = prior). `theta` and `W` are accepted for a
common signature; θ must be 0 (use 'hinf_kf' for θ > 0).
"""
import numpy as np
from filterpy.kalman import ExtendedKalmanFilter

from mems_control.numerics.estimators.hinf_kf import _FilterBase, propagate
from mems_control.numerics.weights import weight_matrix


class _RK4EKF(ExtendedKalmanFilter):
    """filterpy EKF whose state prediction is the nonlinear RK4 propagation."""

    def __init__(self, owner):
        super().__init__(dim_x=owner.n, dim_z=owner.m)
        self._owner = owner
        self.t0 = 0.0
        self.propagation_ok = True

    def predict_x(self, u=0):
        o = self._owner
        x_new, ok = propagate(o.model, self.t0, self.x[:, 0], float(u), o.Ts, o.substeps)
        self.propagation_ok = ok
        self.x = x_new.reshape(-1, 1)


class FilterpyEKF(_FilterBase):
    """EKF (θ = 0 of (6.124)–(6.125)) built on filterpy; estimator protocol."""

    method = 'ekf'

    def __init__(self, model, measured, Ts, Q, R, W=None, theta=0.0, P0=None, x0=None,
                 substeps=10, transition='rk4'):
        super().__init__(model, measured, Ts, Q, R, P0, x0, substeps, transition)
        if W is not None:
            weight_matrix('W', W, self.n)
        if theta != 0.0:
            raise ValueError(f"the EKF is the theta = 0 filter, got theta={theta}; "
                             "use method 'hinf_kf' for theta > 0")
        self.theta = 0.0
        self.theta_fallbacks = 0
        self._H = self.C
        self.kf = _RK4EKF(self)
        self.kf.Q = self._Q.copy()
        self.kf.R = self._R.copy()
        self.reset()

    def reset(self, x0=None, P0=None):
        """Back to the prior (x0, P0); the next step does no time update."""
        self._reset_prior(x0, P0)
        self.kf.x = self._x0.reshape(-1, 1).copy()
        self.kf.P = self._P0.copy()

    @property
    def x(self):
        return self.kf.x[:, 0].copy()

    @property
    def P(self):
        return self.kf.P.copy()

    def set_Q(self, Q):
        self._Q = weight_matrix('Q', Q, self.n)
        self.kf.Q = self._Q.copy()

    def set_R(self, R):
        self._R = weight_matrix('R', R, self.m)
        self.kf.R = self._R.copy()

    def check_theta(self, theta):
        if theta == 0.0:
            return True, ''
        return False, 'the EKF has no theta (it is the theta = 0 filter); use hinf_kf'

    def set_theta(self, theta):
        ok, reason = self.check_theta(theta)
        if not ok:
            raise ValueError(reason)

    def _hjac(self, x):
        return self._H

    def _hx(self, x):
        return x[self.C_index]

    def step(self, t, y, u_prev):
        """Predict over [t − Ts, t] with u_prev (not on the first call), update with y."""
        t, y, u = self._check_inputs(t, y, u_prev)
        kf = self.kf
        x_post, P_post = kf.x.copy(), kf.P.copy()
        if self._started:
            kf.F = self._phi(x_post[:, 0])
            kf.t0 = t - self.Ts
            kf.predict(u=u)
            kf.P = 0.5 * (kf.P + kf.P.T)
            if not kf.propagation_ok or not np.all(np.isfinite(kf.P)):
                self.nonfinite_events += 1
                if not np.all(np.isfinite(kf.x)):
                    kf.x = x_post.copy()
                if not np.all(np.isfinite(kf.P)):
                    kf.P = P_post + self._Q
        x_prior, P_prior = kf.x.copy(), kf.P.copy()
        if y is None:
            self.updates_skipped += 1
        else:
            kf.update(y.reshape(-1, 1), self._hjac, self._hx)
            kf.P = 0.5 * (kf.P + kf.P.T)
            if not (np.all(np.isfinite(kf.x)) and np.all(np.isfinite(kf.P))):
                self.nonfinite_events += 1
                kf.x, kf.P = x_prior.copy(), P_prior.copy()
        self._x_prior, self._P_prior = x_prior[:, 0], P_prior
        self._started = True
        self.steps += 1
        return kf.x[:, 0].copy()

    def diagnostics(self):
        return {
            'method': self.method,
            'steps': self.steps,
            'theta': 0.0,
            'theta_fallbacks': 0,
            'updates_skipped': self.updates_skipped,
            'nonfinite_events': self.nonfinite_events,
            'rejected_inputs': self.rejected_inputs,
            'trace_P': float(np.trace(self.kf.P)),
            'innovation_norm': float(np.linalg.norm(self.kf.y)),
        }
