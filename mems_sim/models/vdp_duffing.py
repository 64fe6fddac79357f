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

from mems_sim.jit import pick
from mems_sim.models.params import check_finite, params_from_dict
from mems_sim.models.rk4_kernels import vdp_duffing_rk4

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
        """`substeps` RK4 steps of ẋ = f(x) + b(τ)u (+ d) over dt on floats.

        The fast path of `mems_sim.integrate.integrate_period`: the kernel
        `rk4_kernels.vdp_duffing_rk4` (numba-compiled where available) does the same
        operations in the same order as `rk4_integrate(rhs, ...)` with `rhs` = `self.rhs`
        (+ d), so the result is bit-identical (test_fast_paths.py checks it). Returns the
        state as a list, or None if a sub-step is not finite (the caller then redoes the
        period on the generic path, which reports where it stopped).
        """
        p = self.params
        x1, x2, x3, x4 = x.tolist() if hasattr(x, 'tolist') else x
        if d is None:
            has_d, d1, d2, d3, d4 = False, 0.0, 0.0, 0.0, 0.0
        else:
            has_d = True
            d1, d2, d3, d4 = d.tolist() if hasattr(d, 'tolist') else d
        x1, x2, x3, x4, ok = pick(vdp_duffing_rk4)(
            float(t), x1, x2, x3, x4, float(u), float(dt), int(substeps), has_d, d1, d2, d3, d4,
            -p.gamma1, p.Omega ** 2, p.k, -p.gamma2, p.delta, self.input_mode != 'voltage',
            p.nu)
        return [x1, x2, x3, x4] if ok else None

    def jacobian(self, x):
        """A = ∂f/∂x (6.87, 6.89 corrected)."""
        p = self.params
        x1, x2, x3, _ = x.tolist() if hasattr(x, 'tolist') else x
        return np.array([                      # one flat list: ~1/3 cheaper than nested rows
            0.0, 1.0, 0.0, 0.0,
            -2.0 * p.gamma1 * x1 * x2 - p.Omega ** 2 - p.k, -p.gamma1 * (x1 * x1 - 1.0), p.k, 0.0,
            0.0, 0.0, 0.0, 1.0,
            p.k, 0.0, -3.0 * p.delta * x3 * x3 - p.k, -p.gamma2,
        ]).reshape(4, 4)

    def input_matrix(self, t):
        """B = g(τ) (6.88): [0, 0, 0, b(τ)]ᵀ as an n×1 array."""
        return np.array([[0.0], [0.0], [0.0], [self.input_gain(t)]])

    def flat_to_state(self, y):
        """States from the flat output y = x1 and its derivatives y[0..3], (6.126).

        Returns (x, x4_dot) where x4_dot = x3'' is needed by the input map.
        `y` holds y, y', y'', y''', y'''' (the last one only used by `flat_to_input`).
        """
        return np.array([y[0], y[1], *self._flat_x3_x4(y)])

    def _flat_x3_x4(self, y):
        """(x3, x4) of (6.126) and its first derivative, from y[0..3]."""
        p = self.params
        y0, y1, y2, y3 = y[0], y[1], y[2], y[3]
        a = p.gamma1 * (y0 * y0 - 1.0)
        x3 = (y2 + a * y1 + (p.Omega ** 2 + p.k) * y0) / p.k
        # x4 = x3' : differentiate (6.126) once.
        x4 = (y3 + 2.0 * p.gamma1 * y0 * y1 * y1 + a * y2 + (p.Omega ** 2 + p.k) * y1) / p.k
        return x3, x4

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
        x3, x4 = self._flat_x3_x4(y)
        return self.flat_to_x4dot(y) + p.gamma2 * x4 + p.delta * x3 ** 3 - p.k * (y[0] - x3)
