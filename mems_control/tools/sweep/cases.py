"""One case of a sweep: its parameters, its run, its row of the table.

A case is the offline loop of `mems run --offline` (`offline.run_offline`: the composition
root's objects in lockstep order) on the scenario with the case's values set, or with `ros`
the loop through the topics in one process (`session.run_closed_loop`). Its row holds the
values, every entry of metrics.json flattened to dotted names, the case's wall time and its
error: a builder that raises, a plant that hits contact or leaves the finite states. Nothing
in a row depends on the worker or the order, except the timing columns (`TIMING`).
"""
import copy
import time
import warnings

import numpy as np

from mems_control.config.schema import flatten
from mems_control.tools.sweep.spec import apply_values

ROW_WALL = 'case_wall_s'
# columns that measure time, not the loop: left out when two tables are compared
TIMING = ('wall_time_s', 'steps_per_second', 'controller_diagnostics.solve_time_us', ROW_WALL)

_warm = set()        # the models this process has run once (numba kernels loaded)


def short_params(params, ticks=3):
    """Return a copy of `params` that runs `ticks` samples (the warm-up and the probe)."""
    out = copy.deepcopy(params)
    plant = out['plant']['ros__parameters']
    plant['duration'] = ticks * float(plant.get('dt') or _default_dt(out))
    return out


def _default_dt(params):
    from mems_control.config.factories import loop_values
    return loop_values(params)['plant']['dt']


def warm_up(params):
    """Run a few ticks once per process and model: the compiled kernels load outside a case."""
    from mems_control.config.factories import loop_values
    from mems_control.tools.offline import run_offline
    try:
        model = loop_values(params)['plant']['model']
        if model not in _warm:
            _warm.add(model)
            run_offline(short_params(params))
    except Exception:  # the cases report it, each in its row
        pass


def metric_columns(params):
    """Return the flattened metric names of a run of `params` (a 3-tick probe run)."""
    from mems_control.tools.offline import run_offline
    metrics, _ = run_offline(short_params(params))
    return list(flatten(metrics))


def _run(p, ros):
    if ros:
        from mems_control.tools.session import run_closed_loop
        return run_closed_loop(p, None, quiet=True, record=False)
    from mems_control.tools.offline import run_offline
    return run_offline(p)


def run_case(params, case, ros=False, keep_data=False):
    """Run case `case` (a `spec.Case`) on the base parameters; return its row.

    With `keep_data` the row's '_data' holds the run's arrays (the worst case's figure).
    """
    warm_up(params)
    row = {'case': case.index, **case.values}
    t0 = time.perf_counter()
    try:
        with warnings.catch_warnings(), np.errstate(all='ignore'):
            warnings.simplefilter('ignore', RuntimeWarning)     # a diverging case's overflow
            metrics, data = _run(apply_values(params, case.values), ros)
    except Exception as exc:  # a builder that raises or a loop that fails: the row says so
        row[ROW_WALL] = time.perf_counter() - t0
        row['error'] = f'{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ""}'
        return row
    row.update(flatten(metrics))
    row[ROW_WALL] = time.perf_counter() - t0
    stop = metrics.get('stop_reason')
    if metrics.get('contact'):
        row['error'] = f'contact at t = {data["t"][-1]:.6g}'
    elif stop not in ('duration', None) or not metrics.get('finite', True):
        row['error'] = f'stopped: {stop}' + ('' if metrics.get('finite', True)
                                             else ' (non-finite values)')
    else:
        row['error'] = None
    if keep_data:
        row['_data'] = data
    return row
