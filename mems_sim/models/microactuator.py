"""Electrostatic parallel-plate microactuator (section 6.2), normalized with (6.6).

State (x, v, q): deflection x = 1 − G/G0 ∈ [0, 1) (x → 1 is plate contact), its rate
v = dx/dτ, charge q = Q/Q_pi; τ = ω0 t. The corrected equations (6.7)–(6.9) are in
`mems_sim.models.equations`. The electrical constant is named `r_e` (r_e = ω0 C0 R of
(6.6)) so that it is not mistaken for the controllers' weight r.

Flat output y = x (6.19–6.27): q = sqrt(3(ÿ + 2ζẏ + y)), y‴ = f + g u with
f = −2ζÿ − ẏ − (2/r_e)(1 − y)(ÿ + 2ζẏ + y) and g = (4/(9 r_e)) q.
"""
import dataclasses
import math

import numpy as np

from mems_sim.models.device import DeviceModel
from mems_sim.models.equations import (MICROACTUATOR, microactuator_coefficients,
                                       microactuator_contact)
from mems_sim.models.params import MicroactuatorParams, check_finite, params_from_dict


@dataclasses.dataclass(frozen=True)
class PhysicalActuator:
    """Physical constants of (6.1)–(6.5), SI units.

    Mass m, damping b, stiffness k_s, rest gap G0, plate area A, permittivity eps, series
    resistance R.
    """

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
        """Return the normalized parameters (ζ = b/(2 m ω0), r_e = ω0 C0 R), (6.6)."""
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


class Microactuator(DeviceModel):
    """Normalized microactuator: drift, input vector, Jacobian, flatness maps."""

    name = 'microactuator'
    state_names = ('x', 'v', 'q')
    default_measured = ('x',)
    n = 3
    flat_order = 3
    equations = MICROACTUATOR
    in_contact = staticmethod(microactuator_contact.py_func)

    def __init__(self, params=None):
        self.params = params if params is not None else MicroactuatorParams()

    @classmethod
    def from_dict(cls, values, input_mode='voltage'):
        if input_mode != 'voltage':
            raise ValueError("the microactuator has only the 'voltage' input mode")
        return cls(params_from_dict(MicroactuatorParams, values))

    def coefficients(self):
        """Return c of `mems_sim.models.equations.microactuator_f`."""
        return microactuator_coefficients(self.params)

    @staticmethod
    def static_voltage(x):
        """Equilibrium input for deflection x: u = (3/2) sqrt(3x) (1 − x); max 1 at x = 1/3."""
        return 1.5 * math.sqrt(3.0 * x) * (1.0 - x)

    def charge_from_flat(self, y0, y1, y2):
        """Return q = sqrt(3(ÿ + 2ζẏ + y)) (6.19), the positive root (q ≥ 0 for u ≥ 0)."""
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
        """Return u from y..y‴ (6.20): u = (y‴ − f)/g; needs q > 0."""
        f, g = self.flat_fg(y[0], y[1], y[2])
        if g <= 0.0:
            raise ValueError('flat input undefined where q = 0 (ÿ + 2ζẏ + y ≤ 0)')
        return (y[3] - f) / g

    def state_to_flat(self, s):
        """Brunovsky coordinates (y, ẏ, ÿ) from the state: ÿ = −2ζv − x + q²/3."""
        p = self.params
        x, v, q = s
        return np.array([x, v, -2.0 * p.zeta * v - x + q * q / 3.0])
