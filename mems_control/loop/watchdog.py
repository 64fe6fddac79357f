"""The controller's watchdog and its safe command, driven by events (no ROS).

Safe state: an estimate was accepted before and the latest /clock is more than `periods`
sample periods after it (`periods` 0: off). While safe, every /clock tick's sample is answered
with the safe command (`command_guard.safe_value`): 0 (`zero`) or the last command computed
from an estimate decayed as u·exp(−(t − t_last)/τ) (`hold`, t_last that estimate's stamp,
τ = `decay`), through the controller's saturation and slew limit (`external_command`).

The next estimate ends the safe state; one stamped with a sample a safe command answered
already gets no command (counted in `superseded`). A relaxed or disabled watchdog ends it at
the next tick, a clock reset (a restarted plant) at once.
"""
from mems_control.numerics.controllers.command_guard import safe_value

ENTERED, LEFT = 'entered', 'left'     # the state changes the events return


class Watchdog:
    """The safe state of a controller (`external_command(t, u)` → the command applied).

    `estimate`, `clock` and `reset` return the state change they caused (ENTERED, LEFT or
    None) with what to publish; `commanded` records a command of the law.
    """

    def __init__(self, controller, periods=4, mode='zero', decay=1.0):
        self.controller = controller
        self.configure(periods, mode, decay)
        self.safe = False
        self.entries = 0              # times the safe state was entered
        self.superseded = 0           # estimates for a sample a safe command answered
        self.last_estimate_ns = None  # stamp of the last accepted estimate
        self.answered_ns = -1         # newest sample a command answered
        self.u_law = 0.0              # the last command computed from an estimate

    def configure(self, periods, mode, decay):
        """Take new settings (runtime parameters), applied from the next event."""
        self.periods, self.mode, self.decay = int(periods), mode, float(decay)

    def stale(self, t_ns, period_ns):
        """Tell whether a /clock at t_ns is more than `periods` periods after the estimate."""
        return (self.periods > 0 and self.last_estimate_ns is not None
                and period_ns is not None
                and t_ns - self.last_estimate_ns > self.periods * period_ns)

    def estimate(self, t_ns):
        """Take an accepted estimate stamped t_ns; return (answer, change).

        `answer` is False when a safe command has answered that sample already (the
        estimate is superseded).
        """
        self.last_estimate_ns = t_ns
        answer = t_ns > self.answered_ns
        if not answer:
            self.superseded += 1
        return answer, self._leave()

    def commanded(self, t_ns, u):
        """Record that the law answered sample t_ns with u."""
        self.u_law = u
        self.answered_ns = t_ns

    def clock(self, t_ns, period_ns):
        """Take a /clock tick at t_ns; return (safe command for sample t_ns or None, change).

        `period_ns` is the sample period (None while unknown: never stale).
        """
        if not self.stale(t_ns, period_ns):
            return None, self._leave()
        change = None
        if not self.safe:
            self.safe = True
            self.entries += 1
            change = ENTERED
        if t_ns <= self.answered_ns:
            return None, change
        t = t_ns * 1e-9
        u = self.controller.external_command(t, safe_value(
            self.mode, self.u_law, t, self.last_estimate_ns * 1e-9, self.decay))
        self.answered_ns = t_ns
        return u, change

    def inactive_command(self, t_ns):
        """Return the safe command for sample t_ns of an inactive controller (None: answered)."""
        if t_ns <= self.answered_ns:
            return None
        t = t_ns * 1e-9
        t_last = t if self.last_estimate_ns is None else self.last_estimate_ns * 1e-9
        u = self.controller.external_command(t, safe_value(
            self.mode, self.u_law, t, t_last, self.decay))
        self.answered_ns = t_ns
        return u

    def reset(self):
        """Forget estimates and answers (the clock went back: a restarted plant).

        The counters are kept. Returns the change.
        """
        self.last_estimate_ns = None
        self.answered_ns = -1
        self.u_law = 0.0
        return self._leave()

    def _leave(self):
        if not self.safe:
            return None
        self.safe = False
        return LEFT
