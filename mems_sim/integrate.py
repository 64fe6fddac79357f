"""Fixed-step RK4 and the plant simulator's disturbance and sensor models (no ROS)."""
import dataclasses

import numpy as np


def rk4_step(rhs, t, x, u, h):
    """One classical Runge–Kutta step of ẋ = rhs(t, x, u) with u held constant."""
    k1 = rhs(t, x, u)
    k2 = rhs(t + 0.5 * h, x + 0.5 * h * k1, u)
    k3 = rhs(t + 0.5 * h, x + 0.5 * h * k2, u)
    k4 = rhs(t + h, x + h * k3, u)
    return x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def rk4_integrate(rhs, t, x, u, dt, substeps, stop=None):
    """Integrate over one control period dt with `substeps` RK4 steps, u held (zero-order hold).

    `stop(x)` may flag an event (e.g. plate contact); integration then ends at the first
    sub-step where it holds or where the state is not finite. Returns (t, x, reason) with
    reason None, 'non_finite' or 'contact' and x the last valid sub-step state.
    """
    h = dt / substeps
    for i in range(substeps):
        x_new = rk4_step(rhs, t + i * h, x, u, h)
        if not np.all(np.isfinite(x_new)):
            return t + i * h, x, 'non_finite'
        if stop is not None and stop(x_new):
            return t + (i + 1) * h, x_new, 'contact'
        x = x_new
    return t + dt, x, None


def integrate_period(model, t, x, u, dt, substeps, d=None, stop=None):
    """One control period of ẋ = model.rhs(t, x, u) (+ d, a constant force) with RK4.

    Same contract and result as `rk4_integrate` (bit for bit): returns (t, x, reason). Uses
    the model's scalar fast path `model.rk4_period` when it has one (its RK4 kernel from
    `mems_sim.models.equations`: no numpy temporaries, ~100× faster numba-compiled) and
    `stop` is None or the model's own `in_contact`; any sub-step event (non-finite state,
    contact) redoes the period on the generic path, which reports it. `FAST_PATH = False`
    (module attribute) forces the generic path, for comparisons.
    """
    fast = getattr(model, 'rk4_period', None) if FAST_PATH else None
    if fast is not None:
        contact = getattr(model, 'in_contact', None)
        if stop is None or stop is contact:
            try:
                if stop is None:
                    x_new = fast(t, x, u, dt, substeps, d)
                else:
                    x_new = fast(t, x, u, dt, substeps, d, contact=True)
            except (OverflowError, ZeroDivisionError):  # float ** raises where numpy gives inf
                x_new = None
            if x_new is not None:
                return t + dt, np.array(x_new), None
    if d is None:
        rhs = model.rhs
    else:
        def rhs(t_, x_, u_):
            return model.rhs(t_, x_, u_) + d
    return rk4_integrate(rhs, t, x, u, dt, substeps, stop)


#: use the models' scalar RK4 (`rk4_period`) where they have one
FAST_PATH = True


@dataclasses.dataclass
class NoiseModel:
    """Seeded process disturbance and measurement noise.

    The disturbance is a force d ~ N(0, σ_w² I) held over each control period and added to ẋ
    (plus a constant `bias`), the measurement y = C x + v with v ~ N(0, σ_v² I); a
    measurement is dropped with probability `dropout`. The generator always draws the same
    numbers per period whatever the levels, so changing a level at runtime keeps the rest of
    the random sequence.
    """

    n: int
    m: int
    sigma_w: float = 0.0
    sigma_v: float = 0.0
    dropout: float = 0.0
    seed: int = 0

    def __post_init__(self):
        self.rng = np.random.default_rng(self.seed)

    def draw(self):
        """(disturbance ∈ R^n, noise ∈ R^m, dropped: bool) for one period."""
        z = self.rng.standard_normal(self.n + self.m)   # = the n then the m normals drawn apart
        drop = self.rng.random() < self.dropout
        return self.sigma_w * z[:self.n], self.sigma_v * z[self.n:], bool(drop)
