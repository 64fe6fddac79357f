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

from mems_control.loop.closed_loop import run_loop
from mems_control.loop.metrics import json_values, run_metrics
from mems_control.config.schema import ConfigError, resolve_values
from mems_sim.models import MODELS


def loop_objects(params):
    """(PlantSimulator, estimator, controller, steps) of a merged parameter dict (the
    sections `plant`, `estimator`, `controller` of `cli.run.prepare_params`)."""
    from mems_control.config import controller as cn, estimator as en
    from mems_control.config.plant import plant_params, simulator_from_values
    given = {n: params[n]['ros__parameters'] for n in ('plant', 'estimator', 'controller')}
    model_name = given['plant'].get('model', 'vdp_duffing')
    if model_name not in MODELS:
        raise ConfigError(f'unknown model {model_name!r}: expected one of {sorted(MODELS)}')
    for node, section in given.items():      # as each node reads its `model`
        if section.get('model', 'vdp_duffing') != model_name:
            raise ConfigError(f'node {node!r} has model {section.get("model")!r}, the plant '
                              f'{model_name!r}')
    est_method = en.check_method(model_name, given['estimator'].get('method',
                                                                    en.DEFAULT_METHOD))
    ctrl_method = cn.check_method(model_name, given['controller'].get('method',
                                                                      cn.DEFAULT_METHOD))
    p = resolve_values(plant_params(model_name), given['plant'], 'plant')
    e = resolve_values(en.estimator_params(model_name, est_method), given['estimator'],
                       'estimator')
    c = resolve_values(cn.controller_specs(model_name, ctrl_method), given['controller'],
                       'controller')
    sim = simulator_from_values(model_name, p)
    est = en.estimator_from_values(model_name, e)
    ctrl = cn.controller_from_values(model_name, c)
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
               'estimator_diagnostics': json_values(est.diagnostics()),
               'controller_diagnostics': json_values(ctrl.diagnostics()),
               'wall_time_s': wall, 'steps_per_second': n / wall if wall > 0 else None,
               'mode': 'offline'})
    data = {k: out[k] for k in ('t', 'x', 'x_hat', 'x_d', 'u')}
    return metrics, data
