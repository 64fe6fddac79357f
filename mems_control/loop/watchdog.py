"""The controller's watchdog and its safe command, driven by events (no ROS).

The watchdog tells a late estimate from a dead estimator. Besides the estimates and the /clock
ticks it is told what is known of the estimator's publisher (`link`): UNKNOWN (nothing tells:
no liveliness is offered), ALIVE (its liveliness is asserted: the process runs, whatever its
Python thread is doing) or LOST (its liveliness lapsed, or it left the graph). With a, the age
of the last estimate at the latest /clock, in sample periods, the safe state is entered when

* LOST and a sample waiting for its estimate for more than `dead_wall_ns` of wall time (the
  lease; since its /clock, or since the last estimate if that came later) while a newer
  /clock has come (the plant went on without the answer: in lockstep only after its own
  timeout, so a slow lockstep run never trips): dead, safe at once, also between two ticks
  (`link` answers the latest sample). Without wall times
  (`dead_wall_ns` None): LOST and a > `periods`. A LOST link whose wait is shorter is held to
  `late_periods`, as an alive one;
* ALIVE and a > `late_periods`: alive but silent for that long (stuck, or degraded and no
  longer publishing). Until then a late estimate is waited for: nothing is published, the
  plant holds the last command, and the estimate answers its sample when it comes;
* UNKNOWN and a > `periods`: the period count alone.

A lapse of liveliness while the estimates come on time (a busy machine delays the
middleware's assertions too) is no trip. Nor is one across the controller's own silence: an
event after more than half the lease plus the plant's pace (the wall interval of its last
two /clock ticks) without any (`silent_gaps`: this process stood still, with the whole VM or
its vCPU, as a shared VM's steal does for up to 100 ms; or nothing happened) restarts a
waiting sample's wait when the link was not LOST before it, so the estimator's lapse must
then last a lease of the controller's own hearing. A link LOST before the gap (a lockstep
plant waiting out its timeout) keeps its wait. An idle controller cannot tell its silence
from a pause, so while a LOST link has a sample waiting that no event may come to judge
(`recheck_due`), the node looks again a lease later (`link` with the same state). `periods`
0 turns the watchdog off.

While safe, every /clock tick's sample is answered with the safe command
(`command_guard.safe_value`): 0 (`zero`) or the last command computed from an estimate decayed
as u·exp(−(t − t_last)/τ) (`hold`, t_last that estimate's stamp, τ = `decay`), through the
controller's saturation and slew limit (`external_command`). The next estimate ends the safe
state; one stamped with a sample a safe command answered already gets no command (counted in
`superseded`). Once safe, the bound is `periods` whatever the link. A relaxed or disabled
watchdog ends it at the next tick, a clock reset (a restarted plant) at once. An inactive
controller answers each tick with the same safe command (`safe_command`); activated again
(`resume`), the age counts from the newest sample it answered so.
"""
from mems_control.numerics.controllers.command_guard import safe_value

ENTERED, LEFT = 'entered', 'left'     # the state changes the events return
UNKNOWN, ALIVE, LOST = 'unknown', 'alive', 'lost'   # what is known of the estimator


class Watchdog:
    """The safe state of a controller (`external_command(t, u)` → the command applied).

    `estimate`, `clock`, `link` and `reset` return the state change they caused (ENTERED,
    LEFT or None) with what to publish; `commanded` records a command of the law.
    """

    def __init__(self, controller, periods=4, mode='zero', decay=1.0, late_periods=None,
                 dead_wall_ns=None):
        self.controller = controller
        self.configure(periods, mode, decay, late_periods)
        self.dead_wall_ns = dead_wall_ns   # None: no wall-time criterion
        self.waiting_since_ns = None       # wall time a sample began to wait for its estimate
        self.waiting_ns = None             # ... and its stamp
        self.now_ns = None                 # wall time of the latest event
        self.safe = False
        self.entries = 0              # times the safe state was entered
        self.dead_entries = 0         # ... of them with the estimator's link lost
        self.superseded = 0           # estimates for a sample a safe command answered
        self.last_estimate_ns = None  # stamp of the last accepted estimate
        self.resumed_ns = None        # the newest sample answered when last activated
        self.answered_ns = -1         # newest sample a command answered
        self.u_law = 0.0              # the last command computed from an estimate
        self.state = UNKNOWN          # the estimator's link
        self.clock_ns = None          # the latest /clock stamp and period
        self.period_ns = None
        self.max_age_periods = 0.0    # the oldest estimate a tick found (alive or not)
        self.late_ticks = 0           # ticks that found the estimate overdue and waited
        self.clock_wall_ns = None     # wall time of the latest /clock
        self.pace_ns = None           # ... and wall interval of the last two
        self.silent_gaps = 0          # events after the controller's own silence (_heard)

    def configure(self, periods, mode, decay, late_periods=None):
        """Take new settings (runtime parameters), applied from the next event.

        `late_periods` None: the same as `periods` (no distinction).
        """
        self.periods, self.mode, self.decay = int(periods), mode, float(decay)
        self.late_periods = self.periods if late_periods is None else int(late_periods)

    def bound(self):
        """Return the age in periods beyond which the watchdog is safe (0: off).

        Once safe, `periods` whatever the link: only an estimate (or a relaxed watchdog)
        ends the safe state, not a restarted estimator's liveliness alone.
        """
        if self.periods <= 0:
            return 0
        if self.state == ALIVE and not self.safe:
            return max(self.late_periods, self.periods)
        return self.periods

    def age_periods(self, t_ns, period_ns):
        """Age of the last estimate at t_ns in periods (None: no estimate or no period).

        Counted from the activation (`resume`) when that came later.
        """
        since = self.last_estimate_ns
        if self.resumed_ns is not None and (since is None or self.resumed_ns > since):
            since = self.resumed_ns
        if since is None or not period_ns:
            return None
        return (t_ns - since) / period_ns

    def stale(self, t_ns, period_ns):
        """Tell whether a /clock at t_ns is past the current link's bound."""
        age, limit = self.age_periods(t_ns, period_ns), self.bound()
        if limit <= 0 or age is None:
            return False
        if self.state == LOST and not self.safe and self.dead_wall_ns is not None:
            return self._silent() or age > max(self.late_periods, self.periods)
        return age > limit

    def _silent(self):
        """Tell whether a sample has waited for its estimate more than `dead_wall_ns`."""
        return (self.dead_wall_ns is not None and self.now_ns is not None
                and self.waiting_since_ns is not None and self.clock_ns > self.waiting_ns
                and self.now_ns - self.waiting_since_ns > self.dead_wall_ns)

    def _heard(self, now_ns):
        """Take an event at wall now_ns; tell whether it ends the controller's own silence.

        Silence: no event for more than half the lease (the estimator asserts its liveliness
        that often: a shorter pause lapses no lease) plus the plant's pace. A waiting
        sample's wait then restarts at now_ns unless the link was LOST before it.
        """
        if self.dead_wall_ns is None or now_ns is None or self.now_ns is None:
            return False
        if now_ns - self.now_ns <= self.dead_wall_ns // 2 + (self.pace_ns or 0):
            return False
        self.silent_gaps += 1
        if self.state != LOST and self.waiting_since_ns is not None:
            self.waiting_since_ns = now_ns
        return True

    def estimate(self, t_ns, now_ns=None):
        """Take an accepted estimate stamped t_ns (received at wall `now_ns`).

        Returns (answer, change); `answer` is False when a safe command has answered that
        sample already (the estimate is superseded).
        """
        self._heard(now_ns)
        self.last_estimate_ns, self.now_ns = t_ns, now_ns
        newest = self.clock_ns is None or t_ns >= self.clock_ns
        self.waiting_since_ns = None if newest else now_ns
        self.waiting_ns = None if newest else self.clock_ns
        answer = t_ns > self.answered_ns
        if not answer:
            self.superseded += 1
        return answer, self._leave()

    def commanded(self, t_ns, u):
        """Record that the law answered sample t_ns with u."""
        self.u_law = u
        self.answered_ns = t_ns

    def clock(self, t_ns, period_ns, now_ns=None):
        """Take a /clock tick at t_ns; return (safe command for sample t_ns or None, change).

        `period_ns` is the sample period (None while unknown: never stale); `now_ns` the wall
        time.
        """
        silence = self._heard(now_ns)
        if now_ns is not None and self.clock_wall_ns is not None and (
                not silence or self.pace_ns is None):     # a pause is not the plant's pace
            self.pace_ns = now_ns - self.clock_wall_ns
        self.clock_wall_ns = now_ns
        self.clock_ns, self.period_ns, self.now_ns = t_ns, period_ns, now_ns
        if self.waiting_since_ns is None and (self.last_estimate_ns is None
                                              or t_ns > self.last_estimate_ns):
            self.waiting_since_ns, self.waiting_ns = now_ns, t_ns
        age = self.age_periods(t_ns, period_ns)
        if age is not None and age > self.max_age_periods:
            self.max_age_periods = age
        if not self.stale(t_ns, period_ns):
            if age is not None and age > self.periods > 0:
                self.late_ticks += 1
            return None, self._leave()
        return self._safe_answer(t_ns)

    def link(self, state, now_ns=None):
        """Take what is now known of the estimator (UNKNOWN, ALIVE, LOST) at wall `now_ns`.

        Returns (safe command for the latest /clock sample or None, change): a LOST link
        whose estimate is overdue goes safe at once, without waiting for the next tick.
        """
        self._heard(now_ns)
        self.state, self.now_ns = state, now_ns
        t_ns = self.clock_ns
        if self.safe or t_ns is None or not self.stale(t_ns, self.period_ns):
            return None, None
        return self._safe_answer(t_ns)

    def recheck_due(self):
        """Tell whether a LOST link's waiting sample (a newer /clock came) is not yet dead.

        The node then calls `link` with the same state a lease later, in case no event comes
        meanwhile.
        """
        return (self.state == LOST and not self.safe and self.dead_wall_ns is not None
                and self.waiting_since_ns is not None and self.clock_ns is not None
                and self.clock_ns > self.waiting_ns)

    def _safe_answer(self, t_ns):
        change = None
        if not self.safe:
            self.safe = True
            self.entries += 1
            self.dead_entries += self.state == LOST
            change = ENTERED
        return self.safe_command(t_ns), change

    def safe_command(self, t_ns):
        """Return the safe command for sample t_ns (None: answered already); marks it answered.

        Also what an inactive controller answers every tick with.
        """
        if t_ns <= self.answered_ns:
            return None
        t = t_ns * 1e-9
        t_last = t if self.last_estimate_ns is None else self.last_estimate_ns * 1e-9
        u = self.controller.external_command(t, safe_value(
            self.mode, self.u_law, t, t_last, self.decay))
        self.answered_ns = t_ns
        return u

    def resume(self):
        """Count the estimate's age from now on: the controller was inactive.

        It took no estimate meanwhile and answered the samples itself (`safe_command`),
        so the age counts from the newest of them, and any wait and silence are forgotten.
        Returns the change.
        """
        self.resumed_ns = self.answered_ns if self.answered_ns >= 0 else None
        self.waiting_since_ns = self.waiting_ns = self.now_ns = self.clock_wall_ns = None
        return self._leave()

    def reset(self):
        """Forget estimates and answers (the clock went back: a restarted plant).

        The counters and the link are kept. Returns the change.
        """
        self.last_estimate_ns = self.resumed_ns = None
        self.answered_ns = -1
        self.u_law = 0.0
        self.clock_ns = self.waiting_since_ns = self.clock_wall_ns = None
        return self._leave()

    def _leave(self):
        if not self.safe:
            return None
        self.safe = False
        return LEFT
