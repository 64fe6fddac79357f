"""ρ_min of (6.111) off the tick path: one worker thread, paced by the loop's ticks (no ROS).

A bisection at the last operating point (~30 per-tick solves and Hamiltonian tests, the final
bracket by scipy: ~10 ms) runs on a long-lived thread (no thread per evaluation: no allocator
churn), one solve per tick in the gap after the command (`tick_gap`), so that it does not hold
the GIL while a tick is due; the result is kept for the diagnostics when done.
"""
import math
import queue
import sys
import threading

PACE_WAIT = 0.05   # s: the worker's longest wait for a tick (a paused loop does not stall it)
SWITCH_INTERVAL = 1e-4   # s: the tick thread's longest wait for the GIL the worker holds


class RhoMinWorker:
    """ρ_min evaluations on one worker thread.

    `submit(controller)` hands a ρ_min evaluation at its last estimate to the worker;
    `rho_min` and `hamiltonian_rho_min` hold the latest result (NaN before the first);
    `on_error(exc)` is called (on the worker thread) if one fails.
    """

    def __init__(self, on_error, pace_wait=PACE_WAIT):
        self.on_error = on_error
        self.pace_wait = pace_wait
        self.rho_min = math.nan
        self.hamiltonian_rho_min = math.nan
        self._jobs = queue.Queue(maxsize=1)
        self._gap = None              # set after each command once the thread runs
        self._thread = None
        self._busy = False            # an evaluation is running (only then is a gap signalled)

    def submit(self, controller):
        """Queue ρ_min at the controller's last estimate (none yet: nothing).

        Skipped while the previous evaluation still runs. The thread starts with the first.
        """
        if controller.last_x is None:
            return
        if self._thread is None:
            if sys.getswitchinterval() > SWITCH_INTERVAL:
                sys.setswitchinterval(SWITCH_INTERVAL)
            self._gap = threading.Event()
            self._thread = threading.Thread(target=self._run, name='rho_min', daemon=True)
            self._thread.start()
        try:
            self._jobs.put_nowait((controller, controller.last_x.copy(), controller.Q,
                                   controller.r))
        except queue.Full:
            pass

    def tick_gap(self):
        """Signal that a command has gone out: the gap in which the worker may solve."""
        if self._busy:
            self._gap.set()

    def _pace(self):
        """Wait before each solve until the next command (at most `pace_wait` s)."""
        self._gap.clear()
        self._gap.wait(self.pace_wait)

    def _run(self):
        while True:
            controller, x, Q, r = self._jobs.get()
            self._busy = True
            try:
                bound = controller.rho_min(x, Q, r, pace=self._pace)
                self.rho_min = bound.rho_min
                self.hamiltonian_rho_min = bound.hamiltonian_rho_min
            except Exception as exc:  # never let the worker die silently
                self.on_error(exc)
            finally:
                self._busy = False
