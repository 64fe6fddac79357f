"""The plant's /clock as a loop node follows it: latest stamp, sample period, jumps, resets.

The plant publishes /clock once per sample, after the measurement. `ClockFollower.tick`
takes each stamp and keeps `clock_ns` and `period_ns`: the smallest of the last
PERIOD_WINDOW positive increments (the last one, unless ticks were lost). It refuses
(`InputRejected`) a repeated stamp (`duplicate`) and a stamp more than FUTURE_PERIODS periods
ahead (`future`); such a far-ahead stamp is held until the next tick shows whether the clock
jumped (the tick follows it: taken, the period measured anew) or it was a stray stamp (the
tick is behind it: dropped). A clock that goes back is a restarted plant (`RESET`). The
restarted plant's first sample reaches a node before the /clock that reveals the restart and
is refused as stale; one such sample is kept (`keep_stale`) and handed back with the reset if
the clock went back to its stamp.
"""
import collections
import enum
from typing import Any, NamedTuple, Optional, Tuple

from mems_control.loop.rejection import InputRejected

# A sample may legitimately lead the latest /clock that reached a node: with best-effort
# depth-1 QoS a late event takes the newest sample, with its /clock ticks still queued
# (seen as false rejections at 250 Hz under load with 2 periods). A bogus stamp up to this
# far ahead costs at most this many samples rejected as stale afterwards.
FUTURE_PERIODS = 10
PERIOD_WINDOW = 8


class ClockOutcome(enum.Enum):
    """What an accepted /clock stamp was."""

    TICK = 'tick'     # the next stamp
    JUMP = 'jump'     # a jump ahead, confirmed by the tick after it: the period starts anew
    RESET = 'reset'   # the clock went back: a restarted plant


class ClockTick(NamedTuple):
    """An accepted stamp.

    Its outcome, the stamp before it, and for a reset the kept stale sample stamped at the
    new clock, (stamp_ns, sample), if there is one.
    """

    outcome: ClockOutcome
    previous_ns: Optional[int]
    restart_sample: Optional[Tuple[int, Any]] = None


class ClockFollower:
    """The state of a followed /clock; `tick(t_ns)` takes each stamp."""

    def __init__(self):
        self.clock_ns = None         # latest accepted stamp
        self.period_ns = None        # sample period seen on the clock
        self.resets = 0
        self._increments = collections.deque(maxlen=PERIOD_WINDOW)
        self._kept = None            # (stamp_ns, sample): the last stale sample
        self._held = None            # a far-ahead stamp, held until the next tick

    def tick(self, t_ns):
        """Take stamp t_ns: a `ClockTick`, or InputRejected (`duplicate`, `future`)."""
        if t_ns == self.clock_ns:
            raise InputRejected('duplicate', f'clock stamp {t_ns} again')
        held, self._held = self._held, None
        confirmed = held is not None and t_ns > held
        if not confirmed and self._far_ahead(t_ns):
            self._held = t_ns
            raise InputRejected('future', f'clock stamp {t_ns} more than {FUTURE_PERIODS} '
                                f'periods after {self.clock_ns}: taken once the next tick '
                                'follows it')
        last, kept = self.clock_ns, self._kept
        self.clock_ns, self._kept = t_ns, None
        if confirmed:
            self._increments.clear()
            self._increments.append(t_ns - held)
            self.period_ns = t_ns - held
            return ClockTick(ClockOutcome.JUMP, last)
        if last is not None and t_ns < last:
            self.resets += 1
            restart = kept if kept is not None and kept[0] == t_ns else None
            return ClockTick(ClockOutcome.RESET, last, restart)
        if last is not None:
            self._increments.append(t_ns - last)
            self.period_ns = min(self._increments)
        return ClockTick(ClockOutcome.TICK, last)

    def keep_stale(self, t_ns, sample):
        """Keep one sample refused as stale, in case it is a restarted plant's first."""
        self._kept = (t_ns, sample)

    def check_future(self, stamp_ns):
        """Refuse (`future`) a stamp more than FUTURE_PERIODS periods after the clock."""
        if self._far_ahead(stamp_ns):
            raise InputRejected('future', f'stamp {stamp_ns} more than {FUTURE_PERIODS} '
                                f'periods after /clock {self.clock_ns}')

    def age_periods(self, stamp_ns):
        """(latest clock − stamp) in periods; NaN without a period or a stamp."""
        if stamp_ns is None or not self.period_ns:
            return float('nan')
        return (self.clock_ns - stamp_ns) / self.period_ns

    def _far_ahead(self, stamp_ns):
        return bool(self.period_ns) and stamp_ns > self.clock_ns + FUTURE_PERIODS * self.period_ns
