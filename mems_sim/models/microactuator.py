"""Electrostatic parallel-plate microactuator (section 6.2), normalized with (6.6).

Corrected state equations (6.7), τ = ω0 t::

    x' = v
    v' = −2ζ v − x + q²/3
    q' = −(1/r_e) q (1 − x) + (2/(3 r_e)) u

(6.7) has the wrong sign on q(1 − x); these are the standard forms (pull-in at u = 1,
x = 1/3). x ∈ [0, 1): x → 1 is plate contact. The electrical constant is named `r_e`
(r_e = ω0 C0 R of (6.6)) so that it is not mistaken for the controllers' weight r.

Flat output y = x (6.19–6.27): q = sqrt(3(ÿ + 2ζẏ + y)), y‴ = f + g u with
f = −2ζÿ − ẏ − (2/r_e)(1 − y)(ÿ + 2ζẏ + y) and g = (4/(9 r_e)) q.
"""
import dataclasses
import math

import numpy as np

from mems_sim.jit import pick
from mems_sim.models.params import check_finite, params_from_dict
from mems_sim.models.rk4_kernels import microactuator_rk4


@dataclasses.dataclass(frozen=True)
class MicroactuatorParams:
    """Damping ratio ζ ≥ 0 and electrical time constant r_e > 0 (normalized, (6.6))."""

    zeta: float = 1.0
    r_e: float = 1.0

    def __post_init__(self):
        for f in dataclasses.fields(self):
            object.__setattr__(self, f.name, check_finite(f.name, getattr(self, f.name)))
        if self.zeta < 0.0:
            raise ValueError(f'zeta must be >= 0, got {self.zeta}')
        if self.r_e <= 0.0:
            raise ValueError(f'r_e must be > 0, got {self.r_e}')


@dataclasses.dataclass(frozen=True)
class PhysicalActuator:
    """Physical constants of (6.1)–(6.5), SI units: mass m, damping b, stiffness k_s, rest
    gap G0, plate area A, permittivity eps, series resistance R."""

    m: float
    b: float
    k_s: float
    G0: float
    A: float
    eps: float
    R: float

    def __post_init__(self):
        for f in dataclasses.fields(self):
            v = check_finite(f.name, getattr(self, f.name))
            if v < 0.0 or (v == 0.0 and f.name != 'b'):
                raise ValueError(f'{f.name} must be positive, got {v}')
            object.__setattr__(self, f.name, v)

    @property
    def C0(self):
        """Rest capacitance C0 = εA/G0 (6.1)."""
        return self.eps * self.A / self.G0

    @property
    def omega0(self):
        """Undamped natural frequency ω0 = sqrt(k/m)."""
        return math.sqrt(self.k_s / self.m)

    @property
    def V_pi(self):
        """Pull-in voltage (6.4): V_pi = sqrt(8 k G0² / (27 C0))."""
        return math.sqrt(8.0 * self.k_s * self.G0 ** 2 / (27.0 * self.C0))

    @property
    def Q_pi(self):
        """Pull-in charge Q_pi = (3/2) C0 V_pi (6.6)."""
        return 1.5 * self.C0 * self.V_pi

    def normalized(self):
        """Normalized parameters (ζ = b/(2 m ω0), r_e = ω0 C0 R), (6.6)."""
        return MicroactuatorParams(zeta=self.b / (2.0 * self.m * self.omega0),
                                   r_e=self.omega0 * self.C0 * self.R)

    def to_normalized(self, t, G, G_dot, Q, V_s):
        """(t, G, Ġ, Q, V_s) → (τ, [x, v, q], u) with x = 1 − G/G0, v = dx/dτ, (6.6)."""
        w = self.omega0
        state = np.array([1.0 - G / self.G0, -G_dot / (self.G0 * w), Q / self.Q_pi])
        return t * w, state, V_s / self.V_pi

    def to_physical(self, tau, state, u):
        """Inverse of `to_normalized`: (τ, [x, v, q], u) → (t, G, Ġ, Q, V_s)."""
        w = self.omega0
        x, v, q = state
        return tau / w, self.G0 * (1.0 - x), -v * self.G0 * w, q * self.Q_pi, u * self.V_pi

    def rhs(self, t, s, V_s):
        """Physical dynamics (6.3) and (6.5) for s = [G, Ġ, Q]."""
        G, G_dot, Q = s
        ea = self.eps * self.A
        G_ddot = (-self.b * G_dot - self.k_s * (G - self.G0) - Q * Q / (2.0 * ea)) / self.m
        Q_dot = (V_s - Q * G / ea) / self.R
        return np.array([G_dot, G_ddot, Q_dot])


class Microactuator:
    """Normalized microactuator: drift, input vector, Jacobian, flatness maps."""

    name = 'microactuator'
    state_names = ('x', 'v', 'q')
    default_measured = ('x',)
    n = 3
    flat_order = 3

    def __init__(self, params=None):
        self.params = params if params is not None else MicroactuatorParams()

    @classmethod
    def from_dict(cls, values, input_mode='voltage'):
        if input_mode != 'voltage':
            raise ValueError("the microactuator has only the 'voltage' input mode")
        return cls(params_from_dict(MicroactuatorParams, values))

    def drift(self, s):
        """f(s) of (6.7), corrected."""
        p = self.params
        x, v, q = s
        return np.array([v, -2.0 * p.zeta * v - x + q * q / 3.0, -q * (1.0 - x) / p.r_e])

    def input_gain(self, t):
        return 2.0 / (3.0 * self.params.r_e)

    def rhs(self, t, s, u):
        dx = self.drift(s)
        dx[2] += 2.0 * u / (3.0 * self.params.r_e)
        return dx

    def rk4_period(self, t, s, u, dt, substeps, d=None, contact=False):
        """`substeps` RK4 steps of the corrected (6.7) (+ d) over dt on floats.

        Fast path of `mems_sim.integrate.integrate_period` (kernel
        `rk4_kernels.microactuator_rk4`), bit-identical to `rk4_integrate(self.rhs (+ d),
        ...)`. Returns the state as a list, or None when a sub-step is not finite or (with
        `contact`) reaches x >= 1: the caller then redoes the period on the generic path,
        which reports the event and its time.
        """
        p = self.params
        x, v, q = s.tolist() if hasattr(s, 'tolist') else s
        if d is None:
            has_d, d1, d2, d3 = False, 0.0, 0.0, 0.0
        else:
            has_d = True
            d1, d2, d3 = d.tolist() if hasattr(d, 'tolist') else d
        x, v, q, ok = pick(microactuator_rk4)(
            x, v, q, float(dt), int(substeps), has_d, d1, d2, d3, -2.0 * p.zeta, p.r_e,
            2.0 * float(u) / (3.0 * p.r_e), bool(contact))
        return [x, v, q] if ok else None

    def jacobian(self, s):
        """∂f/∂s of the corrected (6.7)."""
        p = self.params
        x, _, q = s
        return np.array([
            [0.0, 1.0, 0.0],
            [-1.0, -2.0 * p.zeta, 2.0 * q / 3.0],
            [q / p.r_e, 0.0, -(1.0 - x) / p.r_e],
        ])

    def input_matrix(self, t):
        return np.array([[0.0], [0.0], [2.0 / (3.0 * self.params.r_e)]])

    @staticmethod
    def in_contact(s):
        """Plate contact: normalized deflection x reached 1 (G = 0)."""
        return s[0] >= 1.0

    @staticmethod
    def static_voltage(x):
        """Equilibrium input for deflection x: u = (3/2) sqrt(3x) (1 − x); max 1 at x = 1/3."""
        return 1.5 * math.sqrt(3.0 * x) * (1.0 - x)

    def charge_from_flat(self, y0, y1, y2):
        """q = sqrt(3(ÿ + 2ζẏ + y)) (6.19); the positive root (q ≥ 0 for u ≥ 0)."""
        return math.sqrt(max(0.0, 3.0 * (y2 + 2.0 * self.params.zeta * y1 + y0)))

    def flat_fg(self, y0, y1, y2):
        """(f, g) of y‴ = f + g u, (6.25)–(6.27), corrected with r_e and the factor 3."""
        p = self.params
        s = y2 + 2.0 * p.zeta * y1 + y0
        f = -2.0 * p.zeta * y2 - y1 - (2.0 / p.r_e) * (1.0 - y0) * s
        g = (4.0 / (9.0 * p.r_e)) * math.sqrt(max(0.0, 3.0 * s))
        return f, g

    def flat_to_state(self, y):
        """[x, v, q] from y, ẏ, ÿ, (6.19)."""
        return np.array([y[0], y[1], self.charge_from_flat(y[0], y[1], y[2])])

    def flat_to_input(self, y, t=0.0):
        """u from y..y‴ (6.20): u = (y‴ − f)/g; needs q > 0."""
        f, g = self.flat_fg(y[0], y[1], y[2])
        if g <= 0.0:
            raise ValueError('flat input undefined where q = 0 (ÿ + 2ζẏ + y ≤ 0)')
        return (y[3] - f) / g

    def state_to_flat(self, s):
        """Brunovsky coordinates (y, ẏ, ÿ) from the state: ÿ = −2ζv − x + q²/3."""
        p = self.params
        x, v, q = s
        return np.array([x, v, -2.0 * p.zeta * v - x + q * q / 3.0])
