"""Pause a set of processes together, again and again: a machine that stands still for a moment.

A shared VM's vCPUs are taken away now and then (steal time) and every process of the loop
stops at once; SIGSTOP to all of them, then SIGCONT, reproduces that on demand.
"""
import math
import os
import signal
import threading


def check_pause(pause, every):
    """Raise ValueError unless 0 < pause < every (seconds, finite)."""
    if not (math.isfinite(every) and 0.0 < pause < every):
        raise ValueError(f'pause {pause:g} s must be positive and shorter than every '
                         f'{every:g} s')


class ProcessPauser:
    """Every `every` s after `start_after` s, stop `pids` for `pause` s (a daemon thread).

    `count` is the number of pauses made; `stop()` ends them (the processes left running).
    """

    def __init__(self, pids, pause, every, start_after=0.0):
        check_pause(pause, every)
        self.pids, self.pause, self.every, self.start_after = list(pids), pause, every, start_after
        self.count = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def start(self):
        self._thread.start()
        return self

    def stop(self):
        """End the pauses; return the number made."""
        self._stop.set()
        self._thread.join()
        return self.count

    def _signal(self, sig):
        for pid in self.pids:
            try:
                os.kill(pid, sig)
            except ProcessLookupError:
                pass

    def _run(self):
        if self._stop.wait(self.start_after):
            return
        while not self._stop.wait(self.every - self.pause):
            try:
                self._signal(signal.SIGSTOP)
                self._stop.wait(self.pause)
            finally:
                self._signal(signal.SIGCONT)
            self.count += 1
