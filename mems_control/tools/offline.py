"""A scenario's closed loop without ROS (`mems run --offline`): the same objects, the same order.

The plant simulator, the estimator and the controller come from the composition root
`config.factories.loop_objects` (the values the three nodes would declare, built by the nodes'
own factories) and are stepped in the lockstep order of `closed_loop.run_loop` (measurement
k → estimate k → command k → step). A lockstep run through the topics computes exactly this
(the tests compare the two to 1e-12); offline it runs at the speed of the numerics alone,
~6,000 steps/s for the coupled MEMS (H∞ KF + per-tick Riccati H∞ control), for sweeps and
tuning. There is no bag: nothing went over a topic. It runs in chunks (`run_chunked`) so that
the progress is shown and Ctrl-C keeps what ran.
"""
import time

import numpy as np

from mems_control.config.factories import loop_objects
from mems_control.loop.closed_loop import run_loop
from mems_control.loop.metrics import json_values, run_metrics, staircase_of

#: steps per `run_loop` call: the progress and the stop flag are looked at in between
CHUNK = 200
KEYS = ('t', 'x', 'x_hat', 'x_d', 'u')


def run_chunked(sim, est, ctrl, steps, progress=None, stop=None):
    """Run `run_loop` in chunks of CHUNK steps; its arrays and stop reason ('interrupted').

    The chunks carry the state on (the objects, and the last command as the next chunk's
    u0), so the arrays are those of one `run_loop` call; `progress(t)` after each chunk,
    and a set `stop` ends the run after the current chunk.
    """
    parts, u_prev, done, reason = [], 0.0, 0, None
    while done < steps:
        if stop is not None and stop.set:
            reason = 'interrupted'
            break
        out = run_loop(sim, est, ctrl, min(CHUNK, steps - done), u0=u_prev)
        parts.append(out)
        done += out['t'].size
        if out['u'].size:
            u_prev = out['u'][-1]
        if progress:
            progress(sim.t)
        if out['stop']:
            reason = out['stop']
            break
    n = sim.model.n
    arrays = {key: (np.concatenate([p[key] for p in parts]) if parts else
                    np.zeros((0, n)) if key in ('x', 'x_hat', 'x_d') else np.zeros(0))
              for key in KEYS}
    arrays['stop'] = reason
    return arrays


def run_offline(params, progress=None, stop=None):
    """Run the loop to its end; (metrics, arrays) as `session.run_closed_loop` returns them.

    `progress(t)` is called as it runs; a set `stop` (a StopSignal) ends it early, the
    metrics then over what ran, with stop_reason 'interrupted'.
    """
    sim, est, ctrl, steps = loop_objects(params)
    t0 = time.monotonic()
    out = run_chunked(sim, est, ctrl, steps, progress, stop)
    wall = time.monotonic() - t0
    n = out['t'].size
    if n == 0 and out['stop'] == 'interrupted':
        raise KeyboardInterrupt('interrupted before the first tick')
    metrics = run_metrics(
        sim.model.state_names, out['t'], out['x'], out['x_hat'], out['x_d'], out['u'],
        infeasible_ticks=getattr(ctrl, 'infeasible_ticks', 0),
        rejected_inputs=getattr(est, 'rejected_inputs', 0),
        contact=out['stop'] == 'contact', measured=sim.measured, staircase=staircase_of(ctrl),
        u_max=getattr(ctrl, 'u_max', None),
        extra={'stop_reason': out['stop'] or 'duration', 'command_misses': 0,
               'missing_commands': 0,
               'estimator_diagnostics': json_values(est.diagnostics()),
               'controller_diagnostics': json_values(ctrl.diagnostics()),
               'wall_time_s': wall, 'steps_per_second': n / wall if wall > 0 else None,
               'mode': 'offline'})
    data = {k: out[k] for k in KEYS}
    return metrics, data
