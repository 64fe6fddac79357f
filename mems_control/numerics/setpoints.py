"""Smooth references y_d(τ) with four derivatives and flatness-based setpoints (6.126–6.127).

A reference gives the flat output y = x1 and its derivatives y, ẏ, ÿ, y⁽³⁾, y⁽⁴⁾ in closed
form; `FlatSetpoint` maps them through the model's flatness relations to the desired state of
all four variables and to the feed-forward input.
"""
import math

import numpy as np

REFERENCE_KINDS = ('constant', 'sines', 'smooth_steps')

# Smoothstep of degree 9: s(0)=0, s(1)=1 and its first four derivatives vanish at both ends,
# so a step shaped by it keeps y⁽⁴⁾ bounded and continuous (what the input map (6.127) needs).
_SMOOTHSTEP = np.polynomial.Polynomial([0, 0, 0, 0, 0, 126, -420, 540, -315, 70])
_SMOOTHSTEP_DERIVS = [_SMOOTHSTEP.deriv(i) for i in range(5)]


class Reference:
    """y_d(τ) = offset + Σ a_i sin(ω_i τ + φ_i) + Σ smoothed steps; `derivatives(t)` → 5 values.

    Steps: level changes to `levels[j]` starting at `step_times[j]`, each shaped over
    `transition` time units by the degree-9 smoothstep. The initial level is `offset`.
    """

    def __init__(self, kind='sines', offset=0.0, amplitudes=(), frequencies=(), phases=(),
                 levels=(), step_times=(), transition=1.0):
        if kind not in REFERENCE_KINDS:
            raise ValueError(f'reference kind must be one of {REFERENCE_KINDS}, got {kind!r}')
        self.kind = kind
        self.offset = _finite('reference.offset', offset)
        amps, freqs = _floats('amplitudes', amplitudes), _floats('frequencies', frequencies)
        phases = _floats('phases', phases) if len(phases) else np.zeros(len(amps))
        if kind == 'sines' and not (len(amps) == len(freqs) == len(phases)):
            raise ValueError('reference amplitudes, frequencies and phases must have the same '
                             f'length, got {len(amps)}, {len(freqs)}, {len(phases)}')
        levels, times = _floats('levels', levels), _floats('step_times', step_times)
        if kind == 'smooth_steps':
            if len(levels) != len(times) or len(levels) == 0:
                raise ValueError('reference levels and step_times must be non-empty and of the '
                                 f'same length, got {len(levels)} and {len(times)}')
            if np.any(np.diff(times) < 0):
                raise ValueError('reference step_times must be non-decreasing')
            if not transition > 0:
                raise ValueError(f'reference transition must be > 0, got {transition}')
        self.sines = list(zip(amps, freqs, phases)) if kind == 'sines' else []
        self.steps = list(zip(times, levels)) if kind == 'smooth_steps' else []
        self.transition = float(transition)

    @classmethod
    def from_dict(cls, spec):
        unknown = set(spec) - {'kind', 'offset', 'amplitudes', 'frequencies', 'phases',
                               'levels', 'step_times', 'transition'}
        if unknown:
            raise ValueError(f'unknown reference field(s) {sorted(unknown)}')
        return cls(**spec)

    def derivatives(self, t):
        """[y, ẏ, ÿ, y⁽³⁾, y⁽⁴⁾] at τ = t."""
        # Python floats, term by term in the order of the array form
        # d += a·[s, ωc, −ω²s, −ω³c, ω⁴s] (same rounding, no numpy temporaries)
        d0, d1, d2, d3, d4 = self.offset, 0.0, 0.0, 0.0, 0.0
        for a, w, phi in self.sines:
            a, w, phi = float(a), float(w), float(phi)
            arg = w * t + phi
            s, c = math.sin(arg), math.cos(arg)
            d0 += a * s
            d1 += a * (w * c)
            d2 += a * (-w * w * s)
            d3 += a * (-w ** 3 * c)
            d4 += a * (w ** 4 * s)
        d = np.array([d0, d1, d2, d3, d4])
        if not self.steps:
            return d
        prev = self.offset
        T = self.transition
        for t0, level in self.steps:
            sigma = (t - t0) / T
            if sigma >= 1.0:
                d[0] += level - prev
            elif sigma > 0.0:
                jump = level - prev
                for i in range(5):
                    d[i] += jump * _SMOOTHSTEP_DERIVS[i](sigma) / T ** i
            prev = level
        return d


class FlatSetpoint:
    """Desired state and feed-forward from a reference through the model's flatness maps."""

    def __init__(self, model, reference):
        self.model = model
        self.reference = reference
        self._ahead = None   # (t, the reference's derivatives, at(t) or None) from `prepare`

    def at(self, t, model=None, d2=0.0, d4=0.0):
        """(x_d, b·u_d): desired state (6.126) and the input term of x4' that holds it (6.127).

        `model`, `d2`, `d4`: an estimated model and model-error forces (a controller that
        corrects its model) in place of the nominal model; `prepare`'s derivatives serve
        both, its maps only the nominal model.
        """
        ahead = self._ahead
        if ahead is not None and ahead[0] == t:
            if model is None and ahead[2] is not None:
                return ahead[2]
            y = ahead[1]
        else:
            y = self._derivatives(t)
        if model is None:
            return self.model.flat_to_state(y), self.model.flat_to_input(y, t)
        return model.flat_to_state(y, d2), model.flat_to_input(y, t, d2, d4)

    def prepare(self, t, nominal=True):
        """Compute the reference's derivatives at t now (with `nominal`, `at(t)` too).

        Kept for the call at that t: the controller node does so for the next tick, after
        the command went out, off the estimate→command path. A controller that corrects its
        model passes ``nominal=False`` (its maps need the next estimate).
        """
        self._ahead = None
        self._ahead = (t, self._derivatives(t), None)
        if nominal:           # `at` maps the derivatives just kept
            self._ahead = (t, self._ahead[1], self.at(t))

    def _derivatives(self, t):
        y = self.reference.derivatives(t)
        return y.tolist() if hasattr(y, 'tolist') else y   # Python floats: ~3× cheaper maps


def _finite(name, value):
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f'{name} must be finite, got {value!r}')
    return v


def _floats(name, values):
    arr = np.asarray(list(values), dtype=float)
    if not np.all(np.isfinite(arr)):
        raise ValueError(f'reference {name} must be finite, got {arr.tolist()}')
    return arr
