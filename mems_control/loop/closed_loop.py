"""The closed loop without ROS: plant simulator → estimator → controller, in lockstep order.

Used by tests and tuning scripts to check the numerical core independently of the nodes; the
nodes run exactly this order over topics (measurement k → estimate k → command k → step).

Estimator protocol: ``step(t, y, u_prev) -> x_hat`` where ``y`` is the measured subset at t
(None when the sample is missing) and ``u_prev`` the command applied over the last period.
Controller protocol: ``compute(t, x_hat) -> u`` and the attribute ``last_setpoint``.
An estimate longer than the plant's state carries extra entries (estimated parameters or
model-error forces, `numerics.estimators.augmented`): the controller gets all of it, the
arrays keep the state part in 'x_hat' and the rest in 'x_hat_extra'.
"""
import numpy as np


def run_loop(sim, estimator, controller, steps, u0=0.0):
    """Run `steps` periods; returns a dict of arrays (t, x, x_hat, x_d, u) and the stop reason."""
    n = sim.model.n
    out = {key: np.full((steps, n), np.nan) for key in ('x', 'x_hat', 'x_d')}
    out['t'] = np.full(steps, np.nan)
    out['u'] = np.full(steps, np.nan)
    n_extra = len(getattr(estimator, 'model', sim.model).state_names) - n
    if n_extra > 0:
        out['x_hat_extra'] = np.full((steps, n_extra), np.nan)
    u_prev = u0
    stop = None
    for k in range(steps):
        t = sim.t
        out['t'][k], out['x'][k] = t, sim.x
        x_hat = estimator.step(t, sim.measure(), u_prev)
        u = controller.compute(t, x_hat)
        out['x_hat'][k], out['x_d'][k], out['u'][k] = x_hat[:n], controller.last_setpoint, u
        if n_extra > 0:
            out['x_hat_extra'][k] = x_hat[n:]
        stop = sim.step(u)
        u_prev = u
        if stop:
            for key in out:
                out[key] = out[key][:k + 1]
            break
    out['stop'] = stop
    return out
