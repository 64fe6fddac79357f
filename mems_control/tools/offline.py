"""A scenario's closed loop without ROS (`mems run --offline`): the same objects, the same order.

The plant simulator, the estimator and the controller come from the composition root
`config.factories.loop_objects` (the values the three nodes would declare, built by the nodes'
own factories) and are stepped in the lockstep order of `closed_loop.run_loop` (measurement
k → estimate k → command k → step). A lockstep run through the topics computes exactly this
(the tests compare the two to 1e-12); offline it runs at the speed of the numerics alone,
~6,000 steps/s for the coupled MEMS (H∞ KF + per-tick Riccati H∞ control), for sweeps and
tuning. There is no bag: nothing went over a topic.
"""
import time

from mems_control.config.factories import loop_objects
from mems_control.loop.closed_loop import run_loop
from mems_control.loop.metrics import json_values, run_metrics, staircase_of


def run_offline(params):
    """Run the loop to its end; (metrics, arrays) as `session.run_closed_loop` returns them."""
    sim, est, ctrl, steps = loop_objects(params)
    t0 = time.monotonic()
    out = run_loop(sim, est, ctrl, steps)
    wall = time.monotonic() - t0
    n = out['t'].size
    metrics = run_metrics(
        sim.model.state_names, out['t'], out['x'], out['x_hat'], out['x_d'], out['u'],
        infeasible_ticks=getattr(ctrl, 'infeasible_ticks', 0),
        rejected_inputs=getattr(est, 'rejected_inputs', 0),
        contact=out['stop'] == 'contact', measured=sim.measured, staircase=staircase_of(ctrl),
        extra={'stop_reason': out['stop'] or 'duration', 'command_misses': 0,
               'missing_commands': 0,
               'estimator_diagnostics': json_values(est.diagnostics()),
               'controller_diagnostics': json_values(ctrl.diagnostics()),
               'wall_time_s': wall, 'steps_per_second': n / wall if wall > 0 else None,
               'mode': 'offline'})
    data = {k: out[k] for k in ('t', 'x', 'x_hat', 'x_d', 'u')}
    return metrics, data
