"""Plant simulator: a device model, RK4 between samples, disturbance and a sparse noisy sensor.

Plain numpy, no ROS. Sample k is taken at t_k = t_{k−1} + dt (integer nanoseconds, so
stamps match exactly); dt may change between samples.
"""
import numpy as np

from mems_sim.integrate import NoiseModel, integrate_period


def measured_indices(model, measured):
    """Return (names, indices) of the measured states.

    `measured` (default: the model's own subset) must be distinct state names of `model`;
    else ValueError, naming the states.
    """
    names = tuple(model.state_names)
    measured = tuple(measured or getattr(model, 'default_measured', ()))
    unknown = [m for m in measured if m not in names]
    if unknown or not measured or len(set(measured)) != len(measured):
        raise ValueError(f'measured must be distinct names among {names}, got {list(measured)}')
    return measured, [names.index(m) for m in measured]


class PlantSimulator:
    """Simulates `model` from `x0`; `measure()` samples, `step(u)` advances one period."""

    def __init__(self, model, x0, dt, substeps=10, measured=None, sigma_w=0.0, sigma_v=0.0,
                 dropout=0.0, seed=0, disturbance_bias=None):
        self.model = model
        x0 = np.asarray(x0, dtype=float)
        if x0.shape != (model.n,) or not np.all(np.isfinite(x0)):
            raise ValueError(f'initial state must be {model.n} finite values {model.state_names}, '
                             f'got {x0.tolist()}')
        if not dt > 0.0:
            raise ValueError(f'dt must be > 0, got {dt}')
        if int(substeps) < 1:
            raise ValueError(f'substeps must be >= 1, got {substeps}')
        self.measured, index = measured_indices(model, measured)
        self.C_index = np.array(index)
        self.dt, self.substeps = float(dt), int(substeps)
        self.x = x0.copy()
        self.k = 0                 # samples taken so far
        self.t_ns = 0              # sample time in integer nanoseconds (exact stamps)
        self.noise = NoiseModel(model.n, len(self.measured), sigma_w, sigma_v, dropout, seed)
        self.bias = np.zeros(model.n) if disturbance_bias is None else np.asarray(
            disturbance_bias, dtype=float)
        self.stopped = None        # None, 'contact' or 'non_finite'
        self.stop_time = None      # time of the state `x` kept when it stopped
        self._w, self._v, self._drop = self.noise.draw()
        contact = getattr(model, 'in_contact', None)
        self._stop = contact
        if contact is not None and contact(self.x):
            raise ValueError('initial state is in plate contact (x >= 1)')

    @property
    def t(self):
        return self.t_ns * 1e-9

    @property
    def dt_ns(self):
        return int(round(self.dt * 1e9))

    def measure(self):
        """Noisy measured subset at t_k, or None if this sample is dropped."""
        if self._drop:
            return None
        return self.x[self.C_index] + self._v

    def step(self, u):
        """Advance from t_k to t_{k+1} with input u held; returns the stop reason or None."""
        if self.stopped:
            return self.stopped
        d = self._w + self.bias
        t_end, x, reason = integrate_period(self.model, self.t, self.x, float(u), self.dt,
                                            self.substeps, d, self._stop)
        self.x = x
        if reason:
            # the event's sub-step time (the time of the returned state), not the period start
            self.stopped, self.stop_time = reason, t_end
            return reason
        self.k += 1
        self.t_ns += self.dt_ns
        self._w, self._v, self._drop = self.noise.draw()
        return None
