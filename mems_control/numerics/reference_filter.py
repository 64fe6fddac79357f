"""Setpoint schedules and the third-order reference filter of the microactuator loop.

The flatness-based controller (6.39) needs the reference and its first three derivatives
(y_d, ẏ_d, ÿ_d, y_d‴): the flat chain y‴ = f + g u has relative degree 3. A piecewise-constant
setpoint r(t) (a `Staircase`) is passed through the critically damped third-order filter

    y_d‴ + 3ω ÿ_d + 3ω² ẏ_d + ω³ y_d = ω³ r(t),          H(s) = ω³ / (s + ω)³,

which has no overshoot, so a staircase past the pull-in point x = 1/3 is approached from one
side only. The filter state s = (y_d, ẏ_d, ÿ_d) is propagated exactly: r is constant between
switch times, and on every constant segment of length Δ the solution is s ← Φ(Δ) s + Γ(Δ) r with
Φ = e^{A_r Δ}, Γ = ∫₀^Δ e^{A_r τ} b_r dτ (one expm of the augmented matrix, cached per Δ). An
interval that contains a switch time is split there, so the result does not depend on the
sampling grid and two instances built from the same parameters (the observer's and the
controller's) produce bit-identical references at the same time stamps.

Switch-time convention: a switch at T is taken as having happened for every t ≥ T − 1e-9 (so
t = k·dt that lands a rounding error below T still sees the new level).

No ROS: the config layer builds it from parameters such as `staircase.levels: [0.2, 0.5, 0.7]`,
`staircase.step_time: 30.0`, `staircase.bandwidth` (`reference_from_params`).
"""
import bisect
import math

import numpy as np
import scipy.linalg

_EPS_T = 1e-9


class Staircase:
    """Piecewise-constant setpoint: level `levels[i]` from `times[i]` on (times increasing).

    Before `times[0]` the level is `levels[0]`. `Staircase.uniform(levels, step_time)` holds
    each level for `step_time` starting at t0; `Staircase.constant(level)` is a fixed setpoint.
    """

    def __init__(self, times, levels):
        times = np.asarray(times, dtype=float).ravel()
        levels = np.asarray(levels, dtype=float).ravel()
        if times.size == 0 or times.size != levels.size:
            raise ValueError(f'times and levels must be non-empty and of equal length, got '
                             f'{times.size} and {levels.size}')
        if not (np.all(np.isfinite(times)) and np.all(np.isfinite(levels))):
            raise ValueError('times and levels must be finite')
        if np.any(np.diff(times) <= 0.0):
            raise ValueError(f'times must be strictly increasing, got {times.tolist()}')
        self.times = times
        self.levels = levels
        self._times = times.tolist()
        self._levels = levels.tolist()

    @classmethod
    def uniform(cls, levels, step_time, t0=0.0):
        levels = list(levels)
        if not step_time > 0.0:
            raise ValueError(f'step_time must be > 0, got {step_time}')
        return cls([t0 + i * float(step_time) for i in range(len(levels))], levels)

    @classmethod
    def constant(cls, level, t0=0.0):
        return cls([t0], [level])

    @property
    def end_time(self):
        """Nominal end of the schedule: last switch + the last interval (or +1 if single)."""
        if self.times.size > 1:
            return float(self.times[-1] + (self.times[-1] - self.times[-2]))
        return float(self.times[-1] + 1.0)

    def index(self, t):
        """Index of the level in force at t."""
        return max(0, bisect.bisect_right(self._times, t + _EPS_T) - 1)

    def level(self, t):
        return self._levels[self.index(t)]

    def switches_between(self, t_a, t_b):
        """Switch times T with t_a + eps < T < t_b − eps (split points of a propagation)."""
        lo = bisect.bisect_right(self._times, t_a + _EPS_T)
        hi = bisect.bisect_left(self._times, t_b - _EPS_T)
        return self._times[lo:hi]


class ReferenceFilter:
    """Exact discrete propagation of ω³/(s + ω)³ driven by a `Staircase`.

    `advance_to(t)` moves the state to t (monotone) and returns `(z_d, y_d3)` with
    z_d = [y_d, ẏ_d, ÿ_d] and y_d3 = y_d‴ (using the level in force at t); `peek(t)` returns
    the same without committing. The first call to `advance_to` (or `reset`) fixes t0; the
    initial state is (y0, 0, 0), the plant's rest position by default (y0 = 0).
    """

    def __init__(self, schedule, bandwidth=1.0, y0=0.0, t0=None):
        if not isinstance(schedule, Staircase):
            raise TypeError('schedule must be a Staircase')
        self.schedule = schedule
        self.set_bandwidth(bandwidth)
        self.y0 = float(y0)
        self._t0 = None if t0 is None else float(t0)
        self.restart()

    def reset(self, t0=0.0, state=None):
        self.t = float(t0)
        self.state = (np.array([self.y0, 0.0, 0.0]) if state is None
                      else np.asarray(state, dtype=float).copy())

    def restart(self):
        """Go back to the initial state (y0, 0, 0) at the constructor's t0.

        Without a t0 the next `advance_to` fixes it.
        """
        self.t = self._t0
        self.state = np.array([self.y0, 0.0, 0.0])

    def set_bandwidth(self, bandwidth):
        """Set ω (validated; the state is kept). Clears the cached discretizations."""
        w = float(bandwidth)
        if not (math.isfinite(w) and w > 0.0):
            raise ValueError(f'bandwidth must be finite and > 0, got {bandwidth}')
        self.bandwidth = w
        self.A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-w ** 3, -3.0 * w ** 2, -3.0 * w]])
        self.b = np.array([0.0, 0.0, w ** 3])
        self._cache = {}
        self._last_delta, self._last_disc = None, None

    def set_schedule(self, schedule):
        """Replace the schedule (e.g. a runtime parameter change).

        The state is kept, so the reference stays smooth.
        """
        if not isinstance(schedule, Staircase):
            raise TypeError('schedule must be a Staircase')
        self.schedule = schedule

    def _disc(self, delta):
        if delta == self._last_delta:
            return self._last_disc
        key = round(delta, 12)
        hit = self._cache.get(key)
        if hit is None:
            M = np.zeros((4, 4))
            M[:3, :3] = self.A * delta
            M[:3, 3] = self.b * delta
            E = scipy.linalg.expm(M)
            hit = (E[:3, :3].copy(), E[:3, 3].copy())
            if len(self._cache) > 64:
                self._cache.clear()
            self._cache[key] = hit
        self._last_delta, self._last_disc = delta, hit
        return hit

    def segments(self, t_a, t_b):
        """Constant-input pieces of (t_a, t_b]: list of (Δ, r), split at switch times."""
        points = [t_a] + self.schedule.switches_between(t_a, t_b) + [t_b]
        out = []
        for lo, hi in zip(points[:-1], points[1:]):
            if hi - lo > 0.0:
                out.append((hi - lo, self.schedule.level(0.5 * (lo + hi))))
        return out

    def _propagate(self, state, t_a, t_b):
        s = state
        for delta, r in self.segments(t_a, t_b):
            Phi, Gam = self._disc(delta)
            s = Phi @ s + Gam * r
        return s

    def _output(self, state, t):
        r = self.schedule.level(t)
        y3 = float(self.A[2] @ state + self.b[2] * r)
        return state.copy(), y3

    def peek(self, t):
        if self.t is None:
            return self._output(self.state, t)
        if t < self.t - _EPS_T:
            raise ValueError(f'reference filter time went backwards: {t} < {self.t}')
        return self._output(self._propagate(self.state, self.t, max(t, self.t)), t)

    def advance_to(self, t):
        t = float(t)
        if self.t is None:
            self.reset(t)
        elif t < self.t - _EPS_T:
            raise ValueError(f'reference filter time went backwards: {t} < {self.t}')
        elif t > self.t:
            self.state = self._propagate(self.state, self.t, t)
            self.t = t
        return self._output(self.state, t)

    def setpoint(self, t):
        """Level r(t) of the schedule (the filter's input)."""
        return self.schedule.level(t)


def reference_from_params(levels, step_time, bandwidth=1.0, y0=0.0, t0=0.0):
    """Build a fresh ReferenceFilter from the config layer's values.

    The values: `staircase.levels`, `staircase.step_time`, `staircase.bandwidth`,
    `staircase.y0`.
    """
    return ReferenceFilter(Staircase.uniform(levels, step_time, t0=t0), bandwidth=bandwidth,
                           y0=y0)
