"""Base of the device models: the numpy and RK4 paths derived from the scalar equations."""
import numpy as np

from mems_sim.jit import pick


class DeviceModel:
    """ẋ = f(x) + g(τ) u (6.8)/(6.85), every path from one `ModelEquations` (`equations`).

    A subclass sets `equations`, `n`, `state_names`, `default_measured` and
    `coefficients()`, the tuple c its scalar functions take, refreshed with `params`.
    """

    equations = None

    @property
    def params(self):
        """The model's parameters (a frozen dataclass of `mems_sim.models.params`)."""
        return self._params

    @params.setter
    def params(self, params):
        self._params = params
        self._c = self.coefficients()

    def rhs(self, t, x, u):
        """ẋ = f(x) + g(τ) u at time t for a state x, or for states as the columns of x."""
        e, c = self.equations, self._c
        return np.array(e.f.py_func(x, e.input_term.py_func(t, u, c), c))

    def drift(self, x):
        """f(x): the right-hand side with u = 0."""
        e, c = self.equations, self._c
        return np.array(e.f.py_func(x, 0.0, c))

    def input_gain(self, t):
        """Return the scalar entry of g(τ) = B (6.88), in row `equations.input_row`."""
        return self.equations.input_term.py_func(t, 1.0, self._c)

    def input_matrix(self, t):
        """B = g(τ) (6.88) as an n×1 array."""
        B = np.zeros((self.n, 1))
        B[self.equations.input_row, 0] = self.input_gain(t)
        return B

    def jacobian(self, x):
        """Return A = ∂f/∂x at x (6.87)."""
        x = x.tolist() if isinstance(x, np.ndarray) else x
        return np.array(self.equations.dfdx.py_func(x, self._c)).reshape(self.n, self.n)

    def rk4_period(self, t, x, u, dt, substeps, d=None, contact=False):
        """`substeps` RK4 steps of ẋ = f(x) + g(τ)u (+ d, a constant force) over dt, u held.

        The fast path of `mems_sim.integrate.integrate_period`: the model's RK4 kernel
        (numba-compiled where available), bit-identical to `rk4_integrate` on `rhs` (+ d).
        Returns the state as a tuple, or None if a sub-step is not finite or, with
        `contact`, in contact: the caller then redoes the period on the generic path,
        which reports where it stopped.
        """
        has_d = d is not None
        x, ok = pick(self.equations.rk4)(
            float(t), np.asarray(x, dtype=float), float(u), float(dt), int(substeps),
            np.asarray(d, dtype=float) if has_d else np.zeros(self.n), has_d, self._c,
            bool(contact))
        return x if ok else None
