"""The Van der Pol–Duffing model with extra estimated states: its parameters, model-error forces.

For joint state–parameter or state–disturbance estimation the H∞ Kalman filter (6.124)–(6.125)
runs on z = (x, p), where each entry of p is one of

* a model parameter of θ = (γ1, Ω², k, γ2, δ) (`mems_sim.models.vdp_duffing.PARAMETER_NAMES`),
  constant: ṗ = 0, and x' = f(x; θ) + g u (6.82) with the estimated θ;
* a lumped model-error force on a force row, `d2` on x2', `d4` on x4', as a random walk:
  ḋ = 0 in the model, its process noise (the filter's Q) lets it move.

The Jacobian of the augmented drift is

    ∂(f, 0)/∂z = [ ∂f/∂x(x; θ)   ∂f/∂p ]        ∂f/∂θ = `VdpDuffing.parameter_jacobian`,
                 [ 0             0     ]        ∂f/∂d2 = e2, ∂f/∂d4 = e4

and the RK4 propagation of z over a period is the model's own RK4 kernel with θ's
coefficients and the constant force (0, d2, 0, d4), p carried unchanged. The controller
takes the same entries of the estimate into its model (`model_of_estimate`).
"""
import numpy as np

from mems_sim.jit import pick
from mems_sim.models.vdp_duffing import PARAMETER_NAMES

DISTURBANCE_ROWS = {'d2': 1, 'd4': 3}
EXTRA_NAMES = PARAMETER_NAMES + tuple(DISTURBANCE_ROWS)
# θ → the coefficients c = (−γ1, Ω², k, −γ2, δ, carrier, ν) of the model's equations
_C_SIGN = (-1.0, 1.0, 1.0, -1.0, 1.0)


def is_force(name):
    """Return True for a model-error force (d2, d4), False for a model parameter."""
    return name in DISTURBANCE_ROWS


def check_extra(model, extra):
    """Return `extra` as a tuple of distinct names of `EXTRA_NAMES`, else raise ValueError."""
    extra = tuple(str(e) for e in extra)
    if extra and getattr(model, 'name', None) != 'vdp_duffing':
        raise ValueError('estimated parameters and forces are for the vdp_duffing model')
    unknown = [e for e in extra if e not in EXTRA_NAMES]
    if unknown:
        raise ValueError(f'unknown estimated entries {unknown}: expected names of '
                         f'{list(EXTRA_NAMES)}')
    if len(set(extra)) != len(extra):
        raise ValueError(f'estimated entries must be distinct, got {list(extra)}')
    return extra


#: the controller's model takes an estimated θ entry within [1/BOUND, BOUND] × its nominal
BOUND = 2.0


def model_of_estimate(model, extra, values):
    """Return (model with the estimated θ entries, d2, d4) from the extra entries `values`.

    A θ entry is projected onto [θ_nominal/BOUND, θ_nominal·BOUND] (the nominal of `model`), so
    that a transient of the filter never gives the controller k ≈ 0 (the flat maps divide by
    k) or a negative damping.
    """
    nominal = model.theta()
    theta = list(nominal)
    d = {'d2': 0.0, 'd4': 0.0}
    changed = False
    for name, v in zip(extra, values):
        if name in d:
            d[name] = float(v)
        else:
            j = PARAMETER_NAMES.index(name)
            lo, hi = sorted((nominal[j] / BOUND, nominal[j] * BOUND))
            theta[j] = min(max(float(v), lo), hi)
            changed = True
    return (model.with_theta(theta) if changed else model), d['d2'], d['d4']


class AugmentedModel:
    """z = (x, p): the model's state and the estimated entries `extra` (module docstring)."""

    def __init__(self, model, extra):
        self.base = model
        self.extra = check_extra(model, extra)
        self.n_x = int(model.n)
        self.n = self.n_x + len(self.extra)
        self.state_names = tuple(model.state_names) + self.extra
        self.name = model.name
        self._theta_at = [(self.n_x + i, PARAMETER_NAMES.index(e))
                          for i, e in enumerate(self.extra) if e in PARAMETER_NAMES]
        self._force_at = [(self.n_x + i, DISTURBANCE_ROWS[e])
                          for i, e in enumerate(self.extra) if e in DISTURBANCE_ROWS]

    def initial_extra(self):
        """Return the extra entries of the model as built: its θ, zero forces."""
        theta = self.base.theta()
        return np.array([theta[PARAMETER_NAMES.index(e)] if e in PARAMETER_NAMES else 0.0
                         for e in self.extra])

    def _coefficients(self, z):
        c = list(self.base.coefficients())
        for i, j in self._theta_at:
            c[j] = _C_SIGN[j] * float(z[i])
        return tuple(c)

    def _force(self, z):
        d = np.zeros(self.n_x)
        for i, row in self._force_at:
            d[row] = float(z[i])
        return d

    def rhs(self, t, z, u):
        """ż = (f(x; θ) + g(τ) u + d, 0)."""
        e, c = self.base.equations, self._coefficients(z)
        x = z[:self.n_x]
        dx = np.array(e.f.py_func(x, e.input_term.py_func(t, u, c), c)) + self._force(z)
        return np.concatenate([dx, np.zeros(self.n - self.n_x)])

    def jacobian(self, z):
        """Return ∂ż/∂z at z (module docstring)."""
        c = self._coefficients(z)
        x = [float(v) for v in z[:self.n_x]]
        A = np.zeros((self.n, self.n))
        nx = self.n_x
        A[:nx, :nx] = np.array(self.base.equations.dfdx.py_func(x, c)).reshape(nx, nx)
        if self._theta_at:
            dfdp = self.base.parameter_jacobian(x)
            for i, j in self._theta_at:
                A[:nx, i] = dfdp[:, j]
        for i, row in self._force_at:
            A[row, i] = 1.0
        return A

    def rk4_period(self, t, z, u, dt, substeps, d=None, contact=False):
        """RK4 of x over dt with θ's coefficients and the forces (p unchanged), or None.

        The fast path of `mems_sim.integrate.integrate_period`: the base model's RK4 kernel.
        """
        if d is not None or contact:
            return None
        z = np.asarray(z, dtype=float)
        x, ok = pick(self.base.equations.rk4)(
            float(t), np.ascontiguousarray(z[:self.n_x]), float(u), float(dt), int(substeps),
            self._force(z), True, self._coefficients(z), False)
        return (*x, *z[self.n_x:].tolist()) if ok else None
