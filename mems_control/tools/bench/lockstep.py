"""Closed-loop steps per second in one process: the offline loop and the loop through the topics.

The messaging floor of those topics (`mems_control.ros.messaging_floor`) bounds, with the
offline compute, the rate through the topics from above.
"""
import os
import tempfile
import time

import numpy as np

from mems_control.tools.bench.problems import build_core


def bench_lockstep_core(duration, fast=True, compiled=True):
    """Measure the steps per second of the ROS-free closed loop of vdp_duffing (`run_loop`).

    `fast` = the models' scalar RK4 (else the generic numpy RK4), `compiled` = the numba
    kernels (`mems_sim.jit`, else their plain path).
    """
    import mems_sim.integrate as integ
    from mems_control.loop.closed_loop import run_loop
    from mems_sim import jit
    _, (sim, est, ctrl, steps) = build_core(duration=duration)
    keep = integ.FAST_PATH
    integ.FAST_PATH = fast
    try:
        with jit.reference_path(not compiled):
            t0 = time.perf_counter()
            out = run_loop(sim, est, ctrl, steps)
            wall = time.perf_counter() - t0
            used = jit.ENABLED
    finally:
        integ.FAST_PATH = keep
    return {'steps': int(len(out['t'])), 'wall_s': wall, 'steps_per_s': len(out['t']) / wall,
            'fast_path': fast, 'compiled': used}


class _TrivialWork:
    """Almost no work in one LoopSession: the cost of the loop's messaging alone.

    Replaces the plant step, the estimator step and the controller computation.
    """

    def __init__(self, session):
        sim, est, ctrl = session.plant.sim, session.estimator.est, session.controller.ctrl
        zeros = np.zeros(sim.model.n)
        estimate = np.zeros(len(session.estimator.state_names))   # with estimated parameters

        def step(u):
            sim.k += 1
            sim.t_ns += sim.dt_ns
            return None

        def compute(t, x_hat):
            ctrl.ticks += 1
            ctrl.last_setpoint = zeros
            return 0.0
        sim.step = step
        est.step = lambda t, y, u: estimate
        ctrl.compute = compute


def bench_lockstep_ros(duration, trivial=False, executor='events', loop='future'):
    """Lockstep through the topics in one process (`mems run` without recording): steps/s.

    `loop`: 'future' dispatches as `mems run` does (`LoopSession.run_until_finished`),
    'spin_once' in a Python `spin_once` loop (`LoopSession.spin_until`, the baseline).
    """
    from mems_control.tools.session import LoopSession, prepare_params
    params = prepare_params('vdp_duffing', duration)
    fd, path = tempfile.mkstemp(suffix='.yaml')
    os.close(fd)
    try:
        with LoopSession(params, path, executor) as session:
            if trivial:
                _TrivialWork(session)
            session.start()
            t0 = time.perf_counter()
            wall_limit = max(120.0, 50.0 * duration)
            if loop == 'future':
                session.run_until_finished(wall_limit)
            else:
                session.spin_until(lambda: session.plant.finished, wall_limit)
            wall = time.perf_counter() - t0
            steps = session.plant.sim.k
            lat = session.plant.latency.summary()
    finally:
        os.unlink(path)
    return {'steps': int(steps), 'wall_s': wall, 'steps_per_s': steps / wall,
            'trivial_work': trivial, 'executor': executor, 'loop': loop, 'latency': lat}
