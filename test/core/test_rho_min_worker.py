"""The ρ_min worker (`loop.rho_min_worker`): the bisection of (6.111) off the tick thread."""
import math
import time

import numpy as np

from mems_control.config.controller import controller_from_values, controller_params
from mems_control.loop.rho_min_worker import RhoMinWorker


def controller():
    v = {p.name: p.default for p in controller_params('vdp_duffing')}
    return controller_from_values('vdp_duffing', v)


def test_worker_result_equals_the_direct_bisection_and_gaps_only_signal_while_busy():
    """The paced evaluation on the worker equals `rho_min` called directly (same operating point).

    Paced by tick gaps signalled from this thread; before and after the evaluation a gap
    signals nothing (the worker is idle: no wake-up per tick).
    """
    ctrl = controller()
    ctrl.compute(0.0, np.array([0.3, -0.1, 0.2, 0.05]))
    want = ctrl.rho_min()
    errors = []
    worker = RhoMinWorker(errors.append)
    assert math.isnan(worker.rho_min)
    worker.tick_gap()                       # no thread yet: nothing happens
    worker.submit(ctrl)
    end = time.monotonic() + 60.0           # a generous bound on a busy machine
    while math.isnan(worker.rho_min):
        assert time.monotonic() < end and not errors, errors
        worker.tick_gap()
        time.sleep(0.001)
    assert worker.rho_min == want.rho_min
    assert worker.hamiltonian_rho_min == want.hamiltonian_rho_min
    end = time.monotonic() + 10.0
    while worker._busy:
        assert time.monotonic() < end
        time.sleep(0.001)
    worker._gap.clear()
    worker.tick_gap()
    assert not worker._gap.is_set()         # idle: a tick gap wakes nobody
