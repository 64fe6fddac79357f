"""A scenario's closed loop without ROS (`mems run --offline`): the same objects, the same order.

The plant simulator, the estimator and the controller are built from the parameter values the
three nodes would declare (`params.resolve_values`: the scenario's sections over the declared
defaults, checked as the nodes check them) by the nodes' own builders, and stepped in the
lockstep order of `closed_loop.run_loop` (measurement k → estimate k → command k → step). A
lockstep run through the topics computes exactly this (the tests compare the two to 1e-12);
offline it runs at the speed of the numerics alone, ~6,000 steps/s for the coupled MEMS
(H∞ KF + per-tick Riccati H∞ control), for sweeps and tuning. There is no bag: nothing went
over a topic.
"""
import time

from mems_control.closed_loop import run_loop
from mems_control.metrics import run_metrics
from mems_control.params import resolve_values


def loop_objects(params):
    """(PlantSimulator, estimator, controller, steps) of a merged parameter dict (the
    sections `plant`, `estimator`, `controller` of `cli.run.prepare_params`)."""
    from mems_control.nodes.controller_node import controller_from_values, controller_specs
    from mems_control.nodes.estimator_node import estimator_from_values, estimator_params
    from mems_sim.plant_node import plant_params, simulator_from_values
    given = {n: params[n]['ros__parameters'] for n in ('plant', 'estimator', 'controller')}
    model_name = given['plant'].get('model', 'vdp_duffing')
    default_ctrl = 'adaptive_fuzzy' if model_name == 'microactuator' else 'hinf'
    default_est = 'flatness_observer' if model_name == 'microactuator' else 'hinf_kf'
    p = resolve_values(plant_params(model_name), given['plant'], 'plant')
    e = resolve_values(estimator_params(model_name, given['estimator'].get('method',
                                                                           default_est)),
                       given['estimator'], 'estimator')
    c = resolve_values(controller_specs(model_name, given['controller'].get('method',
                                                                           default_ctrl)),
                       given['controller'], 'controller')
    sim = simulator_from_values(model_name, p)
    est = estimator_from_values(model_name, e)
    ctrl = controller_from_values(model_name, c)
    if hasattr(ctrl, 'attach'):       # the adaptive law reads the flat estimate in process
        ctrl.attach(est)
    if not p['duration'] > 0:
        raise ValueError('an offline run needs a finite duration: set plant duration')
    return sim, est, ctrl, int(round(p['duration'] / p['dt']))


def run_offline(params):
    """Run the loop to its end; (metrics, arrays) as `cli.run.run_closed_loop` returns them."""
    sim, est, ctrl, steps = loop_objects(params)
    t0 = time.monotonic()
    out = run_loop(sim, est, ctrl, steps)
    wall = time.monotonic() - t0
    n = out['t'].size
    metrics = run_metrics(
        sim.model.state_names, out['t'], out['x'], out['x_hat'], out['x_d'], out['u'],
        infeasible_ticks=getattr(ctrl, 'infeasible_ticks', 0),
        rejected_inputs=getattr(est, 'rejected_inputs', 0),
        contact=out['stop'] == 'contact',
        extra={'stop_reason': out['stop'] or 'duration', 'command_misses': 0,
               'missing_commands': 0,
               'estimator_diagnostics': _jsonable(est.diagnostics()),
               'controller_diagnostics': _jsonable(ctrl.diagnostics()),
               'wall_time_s': wall, 'steps_per_second': n / wall if wall > 0 else None,
               'mode': 'offline'})
    data = {k: out[k] for k in ('t', 'x', 'x_hat', 'x_d', 'u')}
    return metrics, data


def _jsonable(d):
    from mems_control.cli.run import _jsonable as jsonable
    return jsonable(d)
