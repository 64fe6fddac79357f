"""Van der Pol oscillator elastically coupled to a forced Duffing oscillator (section 6.3).

Normalized time τ, corrected state equations (6.82)-(6.83)::

    x1' = x2
    x2' = -γ1 (x1² − 1) x2 − Ω² x1 + k (x3 − x1)          Ω = ω2/ω1
    x3' = x4
    x4' = -γ2 x4 − δ x3³ + k (x1 − x3) + b(τ) u

The chapter writes k(x2 − x1) and δ x3² in (6.82); the flatness relation (6.126) and the
Duffing oscillator need k(x3 − x1) and δ x3³, and its Jacobian (6.89) carries the same typos.

Input modes: 'voltage' (b = 1: u is the applied voltage) and 'carrier' (b(τ) = cos(ν τ),
ν = ω_d/ω1: the applied voltage is V = u cos(ν τ), as in (6.81)).
"""
import dataclasses
import math

import numpy as np

from mems_sim.models.params import check_finite, params_from_dict

INPUT_MODES = ('voltage', 'carrier')


@dataclasses.dataclass(frozen=True)
class VdpDuffingParams:
    """γ1, γ2 damping, Ω = ω2/ω1, coupling k ≠ 0, Duffing stiffness δ, carrier ν = ω_d/ω1."""

    gamma1: float = 0.5
    gamma2: float = 0.3
    Omega: float = 1.1
    k: float = 0.8
    delta: float = 0.8
    nu: float = 1.0

    def __post_init__(self):
        for f in dataclasses.fields(self):
            object.__setattr__(self, f.name, check_finite(f.name, getattr(self, f.name)))
        if self.k == 0.0:
            raise ValueError('k must be non-zero: the coupling carries the input to x1 '
                             '(flatness (6.126) divides by k)')


class VdpDuffing:
    """Coupled Van der Pol–Duffing MEMS: drift, input vector, Jacobian, flatness maps."""

    name = 'vdp_duffing'
    state_names = ('x1', 'x2', 'x3', 'x4')
    default_measured = ('x1', 'x3')
    n = 4
    flat_order = 4   # states need y..y''', the input needs y''''

    def __init__(self, params=None, input_mode='voltage'):
        self.params = params if params is not None else VdpDuffingParams()
        if input_mode not in INPUT_MODES:
            raise ValueError(f'input_mode must be one of {INPUT_MODES}, got {input_mode!r}')
        self.input_mode = input_mode

    @classmethod
    def from_dict(cls, values, input_mode='voltage'):
        return cls(params_from_dict(VdpDuffingParams, values), input_mode=input_mode)

    def input_gain(self, t):
        """Scalar b(τ) multiplying u in x4': 1 (voltage) or cos(ν τ) (carrier), (6.84)."""
        return 1.0 if self.input_mode == 'voltage' else math.cos(self.params.nu * t)

    def drift(self, x):
        """f(x) of (6.84), corrected."""
        p = self.params
        x1, x2, x3, x4 = x
        return np.array([
            x2,
            -p.gamma1 * (x1 * x1 - 1.0) * x2 - p.Omega ** 2 * x1 + p.k * (x3 - x1),
            x4,
            -p.gamma2 * x4 - p.delta * x3 ** 3 + p.k * (x1 - x3),
        ])

    def rhs(self, t, x, u):
        """ẋ = f(x) + g(τ) u, (6.85)."""
        dx = self.drift(x)
        dx[3] += self.input_gain(t) * u
        return dx

    def rk4_period(self, t, x, u, dt, substeps, d=None):
        """`substeps` RK4 steps of ẋ = f(x) + b(τ)u (+ d) over dt on Python floats.

        The fast path of `mems_sim.integrate.integrate_period`: the same operations in the
        same order as `rk4_integrate(rhs, ...)` with `rhs` = `self.rhs` (+ d), so the result is
        bit-identical (test_fast_paths.py checks it), in ~1/20 of the time. Returns the state
        as a list, or None if a sub-step is not finite (the caller then redoes the period on
        the generic path, which reports where it stopped).
        """
        p = self.params
        ng1, om2, kc, ng2, dl = -p.gamma1, p.Omega ** 2, p.k, -p.gamma2, p.delta
        carrier = self.input_mode != 'voltage'
        nu = p.nu
        x1, x2, x3, x4 = x.tolist() if hasattr(x, 'tolist') else x
        if d is None:
            d1 = d2 = d3 = d4 = None
        else:
            d1, d2, d3, d4 = d.tolist() if hasattr(d, 'tolist') else d
        h = dt / substeps
        hh = 0.5 * h
        h6 = h / 6.0
        cos = math.cos
        bu1 = bu2 = bu4 = u          # b(τ)·u: 1.0 * u == u in voltage mode
        for i in range(substeps):
            ti = t + i * h
            if carrier:
                bu1 = cos(nu * ti) * u
                bu2 = cos(nu * (ti + 0.5 * h)) * u
                bu4 = cos(nu * (ti + h)) * u
            # k1
            a1 = x2
            a2 = ng1 * (x1 * x1 - 1.0) * x2 - om2 * x1 + kc * (x3 - x1)
            a3 = x4
            a4 = ng2 * x4 - dl * x3 ** 3 + kc * (x1 - x3) + bu1
            if d1 is not None:
                a1 += d1; a2 += d2; a3 += d3; a4 += d4      # noqa: E702
            # k2 at x + (h/2) k1
            y1, y2, y3, y4 = x1 + hh * a1, x2 + hh * a2, x3 + hh * a3, x4 + hh * a4
            b1 = y2
            b2 = ng1 * (y1 * y1 - 1.0) * y2 - om2 * y1 + kc * (y3 - y1)
            b3 = y4
            b4 = ng2 * y4 - dl * y3 ** 3 + kc * (y1 - y3) + bu2
            if d1 is not None:
                b1 += d1; b2 += d2; b3 += d3; b4 += d4      # noqa: E702
            # k3 at x + (h/2) k2
            y1, y2, y3, y4 = x1 + hh * b1, x2 + hh * b2, x3 + hh * b3, x4 + hh * b4
            c1 = y2
            c2 = ng1 * (y1 * y1 - 1.0) * y2 - om2 * y1 + kc * (y3 - y1)
            c3 = y4
            c4 = ng2 * y4 - dl * y3 ** 3 + kc * (y1 - y3) + bu2
            if d1 is not None:
                c1 += d1; c2 += d2; c3 += d3; c4 += d4      # noqa: E702
            # k4 at x + h k3
            y1, y2, y3, y4 = x1 + h * c1, x2 + h * c2, x3 + h * c3, x4 + h * c4
            e1 = y2
            e2 = ng1 * (y1 * y1 - 1.0) * y2 - om2 * y1 + kc * (y3 - y1)
            e3 = y4
            e4 = ng2 * y4 - dl * y3 ** 3 + kc * (y1 - y3) + bu4
            if d1 is not None:
                e1 += d1; e2 += d2; e3 += d3; e4 += d4      # noqa: E702
            x1 = x1 + h6 * (a1 + 2.0 * b1 + 2.0 * c1 + e1)
            x2 = x2 + h6 * (a2 + 2.0 * b2 + 2.0 * c2 + e2)
            x3 = x3 + h6 * (a3 + 2.0 * b3 + 2.0 * c3 + e3)
            x4 = x4 + h6 * (a4 + 2.0 * b4 + 2.0 * c4 + e4)
            s = x1 + x2 + x3 + x4
            if s - s != 0.0:          # inf or nan (or an overflowing sum): generic path
                return None
        return [x1, x2, x3, x4]

    def jacobian(self, x):
        """A = ∂f/∂x (6.87, 6.89 corrected)."""
        p = self.params
        x1, x2, x3, _ = x
        return np.array([
            [0.0, 1.0, 0.0, 0.0],
            [-2.0 * p.gamma1 * x1 * x2 - p.Omega ** 2 - p.k, -p.gamma1 * (x1 * x1 - 1.0), p.k, 0.0],
            [0.0, 0.0, 0.0, 1.0],
            [p.k, 0.0, -3.0 * p.delta * x3 * x3 - p.k, -p.gamma2],
        ])

    def input_matrix(self, t):
        """B = g(τ) (6.88): [0, 0, 0, b(τ)]ᵀ as an n×1 array."""
        return np.array([[0.0], [0.0], [0.0], [self.input_gain(t)]])

    def flat_to_state(self, y):
        """States from the flat output y = x1 and its derivatives y[0..3], (6.126).

        Returns (x, x4_dot) where x4_dot = x3'' is needed by the input map.
        `y` holds y, y', y'', y''', y'''' (the last one only used by `flat_to_input`).
        """
        p = self.params
        y0, y1, y2, y3 = y[0], y[1], y[2], y[3]
        a = p.gamma1 * (y0 * y0 - 1.0)
        x3 = (y2 + a * y1 + (p.Omega ** 2 + p.k) * y0) / p.k
        # x4 = x3' : differentiate (6.126) once.
        x4 = (y3 + 2.0 * p.gamma1 * y0 * y1 * y1 + a * y2 + (p.Omega ** 2 + p.k) * y1) / p.k
        return np.array([y0, y1, x3, x4])

    def flat_to_x4dot(self, y):
        """x4' = x3'' from y..y'''' (second derivative of (6.126))."""
        p = self.params
        y0, y1, y2, y3, y4 = y[0], y[1], y[2], y[3], y[4]
        a = p.gamma1 * (y0 * y0 - 1.0)
        return (y4 + 2.0 * p.gamma1 * (y1 ** 3 + 3.0 * y0 * y1 * y2) + a * y3
                + (p.Omega ** 2 + p.k) * y2) / p.k

    def flat_to_input(self, y, t):
        """Input from the flat output (6.127), corrected: returns b(τ)·u, i.e. the term that
        enters x4'. Divide by `input_gain(t)` for u (undefined where cos(ν τ) = 0)."""
        p = self.params
        x = self.flat_to_state(y)
        return self.flat_to_x4dot(y) + p.gamma2 * x[3] + p.delta * x[2] ** 3 - p.k * (x[0] - x[2])
