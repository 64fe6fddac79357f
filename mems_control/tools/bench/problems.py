"""The bench's problems: an open-loop VdP–Duffing trajectory and a scenario's ROS-free loop."""
import numpy as np


def simulate_states(n, dt=1e-3, seed=0, x0=None):
    """Open-loop RK4 trajectory of the VdP–Duffing model: n states spaced dt."""
    from mems_sim.integrate import integrate_period
    from mems_sim.models import make_model
    model = make_model('vdp_duffing')
    rng = np.random.default_rng(seed)
    x = rng.uniform(-1.5, 1.5, 4) if x0 is None else np.asarray(x0, float)
    out = np.empty((n, 4))
    for i in range(n):
        out[i] = x
        _, x, _ = integrate_period(model, 0.0, x, 0.0, dt, 1)
    return out


def closed_loop_trajectory(duration=40.0, scenario='vdp_duffing'):
    """Run the ROS-free closed loop of a scenario (what `mems run` computes).

    Returns a dict of arrays t, x, x_hat, x_d, u, the measurements y, and the parameters.
    """
    params, (sim, est, ctrl, steps) = build_core(scenario, duration)
    from mems_control.loop.closed_loop import run_loop
    ys = []
    measure = sim.measure

    def recording_measure():
        y = measure()
        ys.append(None if y is None else y.copy())
        return y
    sim.measure = recording_measure
    out = run_loop(sim, est, ctrl, steps)
    out['y'] = ys
    out['params'] = params
    return out


def build_core(scenario='vdp_duffing', duration=None, overrides=()):
    """Return (merged params, (PlantSimulator, estimator, controller, steps)) of a scenario."""
    from mems_control.tools.session import prepare_params
    from mems_control.config.factories import loop_objects
    params = prepare_params(scenario, duration, overrides=overrides)
    return params, loop_objects(params)
