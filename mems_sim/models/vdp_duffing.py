"""Van der Pol oscillator elastically coupled to a forced Duffing oscillator (section 6.3).

Normalized time τ, state (x1, x2, x3, x4) = (z1, ż1, z2, ż2) of (6.81); the corrected
equations (6.82)–(6.89) are in `mems_sim.models.equations`. Input modes: 'voltage' (b = 1:
u is the applied voltage) and 'carrier' (b(τ) = cos(ν τ), ν = ω_d/ω1: the applied voltage
is V = u cos(ν τ), as in (6.81)). Flat output y = x1, (6.126)–(6.127).
"""
import dataclasses
import math

import numpy as np

from mems_sim.models.device import DeviceModel
from mems_sim.models.equations import VDP_DUFFING, vdp_duffing_coefficients
from mems_sim.models.params import VdpDuffingParams, params_from_dict

INPUT_MODES = ('voltage', 'carrier')
#: θ of the joint state–parameter estimation, in the order of `parameter_jacobian`'s columns
PARAMETER_NAMES = ('gamma1', 'Omega2', 'k', 'gamma2', 'delta')


class VdpDuffing(DeviceModel):
    """Coupled Van der Pol–Duffing MEMS: drift, input vector, Jacobian, flatness maps."""

    name = 'vdp_duffing'
    state_names = ('x1', 'x2', 'x3', 'x4')
    default_measured = ('x1', 'x3')
    n = 4
    flat_order = 4   # states need y..y''', the input needs y''''
    equations = VDP_DUFFING

    def __init__(self, params=None, input_mode='voltage'):
        if input_mode not in INPUT_MODES:
            raise ValueError(f'input_mode must be one of {INPUT_MODES}, got {input_mode!r}')
        self._input_mode = input_mode
        self.params = params if params is not None else VdpDuffingParams()

    @property
    def input_mode(self):
        """'voltage' or 'carrier'."""
        return self._input_mode

    @classmethod
    def from_dict(cls, values, input_mode='voltage'):
        return cls(params_from_dict(VdpDuffingParams, values), input_mode=input_mode)

    def coefficients(self):
        """Return c of `mems_sim.models.equations.vdp_duffing_f`."""
        return vdp_duffing_coefficients(self.params, self.input_mode)

    def theta(self):
        """Return θ = (γ1, Ω², k, γ2, δ) (`PARAMETER_NAMES`)."""
        p = self.params
        return (p.gamma1, p.Omega ** 2, p.k, p.gamma2, p.delta)

    def with_theta(self, theta):
        """Return this model with θ = (γ1, Ω², k, γ2, δ) replaced (Ω = √Ω², Ω² ≥ 0)."""
        g1, om2, k, g2, dl = (float(v) for v in theta)
        params = dataclasses.replace(self.params, gamma1=g1, Omega=math.sqrt(max(om2, 0.0)),
                                     k=k, gamma2=g2, delta=dl)
        return VdpDuffing(params, self._input_mode)

    @staticmethod
    def parameter_jacobian(x):
        """Return ∂f/∂θ at x, θ = (γ1, Ω², k, γ2, δ), 4×5: f of (6.82) is linear in θ."""
        x1, x2, x3, x4 = float(x[0]), float(x[1]), float(x[2]), float(x[3])
        return np.array([[0.0, 0.0, 0.0, 0.0, 0.0],
                         [-(x1 * x1 - 1.0) * x2, -x1, x3 - x1, 0.0, 0.0],
                         [0.0, 0.0, 0.0, 0.0, 0.0],
                         [0.0, 0.0, x1 - x3, -x4, -x3 * x3 * x3]])  # inf, not OverflowError

    def flat_to_state(self, y, d2=0.0):
        """States from the flat output y = x1 and its derivatives y[0..3], (6.126).

        `y` holds y, y', y'', y''', y'''' (the last one only used by `flat_to_input`). `d2`:
        a constant force added to x2' (an estimated model error) that x3 must balance.
        """
        return np.array([y[0], y[1], *self._flat_x3_x4(y, d2)])

    def _flat_x3_x4(self, y, d2=0.0):
        """(x3, x4) of (6.126) and its first derivative, from y[0..3] (d2 constant)."""
        p = self.params
        y0, y1, y2, y3 = y[0], y[1], y[2], y[3]
        a = p.gamma1 * (y0 * y0 - 1.0)
        x3 = (y2 + a * y1 + (p.Omega ** 2 + p.k) * y0) / p.k
        if d2:
            x3 -= d2 / p.k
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

    def flat_to_input(self, y, t, d2=0.0, d4=0.0):
        """Return b(τ)·u, the input term of x4', from the flat output (6.127), corrected.

        Divide by `input_gain(t)` for u (undefined where cos(ν τ) = 0). `d2`, `d4`: constant
        forces added to x2' and x4' (estimated model errors) that the input must balance.
        """
        p = self.params
        x3, x4 = self._flat_x3_x4(y, d2)
        return (self.flat_to_x4dot(y) + p.gamma2 * x4 + p.delta * x3 ** 3 - p.k * (y[0] - x3)
                - d4)
