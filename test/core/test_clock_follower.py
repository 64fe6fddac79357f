"""`ClockFollower` without ROS: the period, far-ahead ticks held, resets, the kept sample."""
import math

import pytest

from mems_control.loop.clock_follower import (FUTURE_PERIODS, PERIOD_WINDOW, ClockFollower,
                                              ClockOutcome)
from mems_control.loop.rejection import InputRejected

P = 10_000_000                       # 10 ms in ns


def follow(*stamps):
    clock = ClockFollower()
    outcomes = [clock.tick(t).outcome for t in stamps]
    return clock, outcomes


def refused(clock, t_ns):
    with pytest.raises(InputRejected) as info:
        clock.tick(t_ns)
    return info.value.reason


def test_period_is_the_smallest_recent_increment_so_lost_ticks_do_not_count():
    clock, outcomes = follow(0)
    assert clock.period_ns is None and outcomes == [ClockOutcome.TICK]
    clock.tick(P)
    assert clock.period_ns == P
    clock.tick(3 * P)                # tick 2 lost: an increment of 2 periods
    clock.tick(4 * P)
    assert clock.period_ns == P and clock.clock_ns == 4 * P
    # every other tick lost from here: the period stays P while P is in the window
    t = 4 * P
    for k in range(PERIOD_WINDOW - 1):
        t += 2 * P
        clock.tick(t)
        assert clock.period_ns == P, k
    t += 2 * P
    clock.tick(t)                    # the last P has left the window of PERIOD_WINDOW
    assert clock.period_ns == 2 * P


def test_repeated_stamp_is_a_duplicate_and_changes_nothing():
    clock, _ = follow(0, P)
    assert refused(clock, P) == 'duplicate'
    assert clock.clock_ns == P and clock.period_ns == P and clock.resets == 0


def test_stray_far_ahead_tick_is_held_then_dropped():
    clock, _ = follow(0, P, 2 * P)
    assert refused(clock, 10 ** 6 * 10 ** 9) == 'future'
    assert clock.clock_ns == 2 * P                       # not taken
    tick = clock.tick(3 * P)                             # behind it: the stray is dropped
    assert tick.outcome is ClockOutcome.TICK and tick.previous_ns == 2 * P
    assert clock.clock_ns == 3 * P and clock.period_ns == P and clock.resets == 0


def test_real_jump_ahead_is_taken_at_the_next_tick_with_the_period_anew():
    clock, _ = follow(0, P, 2 * P)
    jump = 2 * P + 100 * P
    assert refused(clock, jump) == 'future'
    assert refused(clock, jump) == 'future'              # the same stamp again: still held
    tick = clock.tick(jump + 2 * P)
    assert tick.outcome is ClockOutcome.JUMP and tick.previous_ns == 2 * P
    assert clock.clock_ns == jump + 2 * P and clock.period_ns == 2 * P
    clock.tick(jump + 3 * P)
    assert clock.period_ns == P and clock.resets == 0


def test_held_jump_survives_a_duplicate():
    clock, _ = follow(0, P, 2 * P)
    assert refused(clock, 500 * P) == 'future'
    assert refused(clock, 2 * P) == 'duplicate'
    assert clock.tick(501 * P).outcome is ClockOutcome.JUMP
    assert clock.period_ns == P


def test_exactly_future_periods_ahead_is_a_plain_tick():
    clock, _ = follow(0, P)
    tick = clock.tick(P + FUTURE_PERIODS * P)
    assert tick.outcome is ClockOutcome.TICK
    assert clock.period_ns == P and clock.clock_ns == (1 + FUTURE_PERIODS) * P


def test_clock_going_back_is_a_reset_with_the_kept_stale_sample():
    clock, _ = follow(0, P, 2 * P, 3 * P)
    clock.keep_stale(0, 'y0')        # a restarted plant's first measurement, refused stale
    tick = clock.tick(0)
    assert tick.outcome is ClockOutcome.RESET and tick.previous_ns == 3 * P
    assert tick.restart_sample == (0, 'y0')
    assert clock.resets == 1 and clock.clock_ns == 0 and clock.period_ns == P
    assert clock.tick(P).outcome is ClockOutcome.TICK


def test_kept_sample_is_handed_back_only_for_its_own_stamp_and_only_once():
    clock, _ = follow(0, P, 2 * P)
    clock.keep_stale(P, 'y1')
    tick = clock.tick(0)                                 # back, but not to the kept stamp
    assert tick.outcome is ClockOutcome.RESET and tick.restart_sample is None
    clock.keep_stale(0, 'y0')
    clock.tick(P)                                        # an accepted tick forgets it
    tick = clock.tick(0)
    assert tick.outcome is ClockOutcome.RESET and tick.restart_sample is None
    assert clock.resets == 2


def test_check_future_and_age_need_a_period():
    clock, _ = follow(0)
    clock.check_future(10 ** 18)                         # no period yet: anything goes
    assert math.isnan(clock.age_periods(0))
    clock.tick(P)
    clock.tick(2 * P)
    clock.check_future((2 + FUTURE_PERIODS) * P)
    with pytest.raises(InputRejected) as info:
        clock.check_future((2 + FUTURE_PERIODS) * P + 1)
    assert info.value.reason == 'future'
    assert clock.age_periods(0) == 2.0 and clock.age_periods(3 * P) == -1.0
    assert math.isnan(clock.age_periods(None))
