"""Periodic work scheduled in simulated time (no ROS).

In lockstep a run's wall duration depends on the machine, so a wall-clock period gives a
machine-dependent number of /diagnostics messages and ρ_min evaluations. `SimPeriod` makes
them due at the first sample at or after each multiple of the period in simulated time:
over [0, T] that is floor(T / period) + 1 of them, whatever the machine.
"""


class SimPeriod:
    """Due once per `period` s of simulated time, on the sample stamps it is shown."""

    def __init__(self, period):
        self.period_ns = max(1, int(round(period * 1e9)))
        self.next_ns = None
        self.last_ns = None

    def due(self, t_ns):
        """Return True if the sample stamped t_ns is the first one of a new period.

        A stamp that goes back (a restarted plant) starts the schedule anew.
        """
        if self.last_ns is not None and t_ns < self.last_ns:
            self.next_ns = None
        self.last_ns = t_ns
        if self.next_ns is not None and t_ns < self.next_ns:
            return False
        self.next_ns = (t_ns // self.period_ns + 1) * self.period_ns
        return True
