"""The controller's watchdog (`loop.watchdog`) fed event sequences, without ROS.

Stamps in ns, period TS (0.01). A pass-through controller shows the safe values themselves;
the H∞ controller of the default parameters shows them through saturation and slew limit.
"""
import math

import pytest

from mems_control.config.controller import controller_from_values, controller_params
from mems_control.loop.watchdog import ALIVE, ENTERED, LEFT, LOST, UNKNOWN, Watchdog

TS = 10_000_000


class PassThrough:
    """external_command applies u as given (no limits); records the calls."""

    def __init__(self):
        self.calls = []

    def external_command(self, t, u):
        self.calls.append((t, u))
        return u


def answered(wd, k, u):
    """Feed an estimate at sample k, answered by the law with u (as the node does)."""
    answer, change = wd.estimate(k * TS)
    if answer:
        wd.commanded(k * TS, u)
    return answer, change


def test_entry_after_more_than_n_periods_not_at_n():
    wd = Watchdog(PassThrough(), periods=3)
    for k in (0, 1):
        wd.clock(k * TS, TS if k else None)
        assert answered(wd, k, 0.5) == (True, None)
    for k in (2, 3, 4):                          # ages 1..3 periods: not stale
        assert wd.clock(k * TS, TS) == (None, None) and not wd.safe
    u, change = wd.clock(5 * TS, TS)             # age 4 > 3: safe, sample 5 answered
    assert (u, change) == (0.0, ENTERED) and wd.safe and wd.entries == 1
    assert wd.answered_ns == 5 * TS
    assert wd.clock(6 * TS, TS) == (0.0, None)   # one safe command per tick, no new entry
    assert wd.entries == 1


def test_no_period_or_no_estimate_is_never_stale():
    wd = Watchdog(PassThrough(), periods=1)
    assert wd.clock(100 * TS, TS) == (None, None)         # no estimate accepted yet
    answered(wd, 0, 1.0)
    assert wd.clock(100 * TS, None) == (None, None)       # the clock period still unknown


def test_next_estimate_ends_the_safe_state():
    wd = Watchdog(PassThrough(), periods=2)
    answered(wd, 0, 1.0)
    wd.clock(3 * TS, TS)
    assert wd.safe
    assert answered(wd, 4, 2.0) == (True, LEFT)
    assert not wd.safe and wd.u_law == 2.0 and wd.superseded == 0
    assert wd.clock(5 * TS, TS) == (None, None)


def test_estimate_for_a_sample_answered_by_a_safe_command_is_superseded():
    """Supersede the estimate for a sample the safe command answered.

    The safe command answered sample 4: the estimate for 4 ends the safe state with no
    command; the one for 5 is answered by the law.
    """
    wd = Watchdog(PassThrough(), periods=2)
    answered(wd, 0, 1.0)
    answered(wd, 1, 1.0)
    wd.clock(4 * TS, TS)
    assert wd.safe and wd.answered_ns == 4 * TS
    assert answered(wd, 4, 9.0) == (False, LEFT)
    assert wd.superseded == 1 and wd.u_law == 1.0 and not wd.safe
    assert answered(wd, 5, 2.0) == (True, None) and wd.superseded == 1
    assert wd.entries == 1


def test_hold_decays_the_last_law_command_as_the_closed_form():
    """'hold': u·exp(−(t − t_last)/τ), u the last law command, t_last its estimate's stamp."""
    ctrl = PassThrough()
    wd = Watchdog(ctrl, periods=3, mode='hold', decay=0.02)
    answered(wd, 0, 0.3)
    answered(wd, 1, -1.7)
    for k in range(2, 10):
        u, _ = wd.clock(k * TS, TS)
        if k <= 4:
            assert u is None
        else:
            want = -1.7 * math.exp(-(k * 0.01 - 0.01) / 0.02)
            assert u == pytest.approx(want, rel=1e-14, abs=0)
    assert [t for t, _ in ctrl.calls] == pytest.approx([k * 0.01 for k in range(5, 10)])


def test_zero_mode_through_the_controller_limits():
    """Pass 'zero' through the H∞ controller's saturation and slew limit (slew_rate 100).

    The safe commands step towards 0 by at most 100·Ts.
    """
    v = {p.name: p.default for p in controller_params('vdp_duffing')}
    v['slew_rate'] = 100.0
    ctrl = controller_from_values('vdp_duffing', v)
    wd = Watchdog(ctrl, periods=1, mode='zero')
    u0 = ctrl.compute(0.0, [0.3, -0.1, 0.2, 0.05])
    wd.estimate(0)
    wd.commanded(0, u0)
    assert abs(u0) > 5.0
    u, last = [], u0
    for k in range(2, 2 + int(abs(u0)) + 3):
        cmd, _ = wd.clock(k * TS, TS)
        step = 100.0 * (0.01 if u else 0.02)
        assert cmd == pytest.approx(last - max(-step, min(step, last)), abs=1e-12)
        u.append(cmd)
        last = cmd
    assert u[-1] == 0.0 and ctrl.diagnostics()['slew_limited'] >= 5


def test_watchdog_off_never_goes_safe():
    wd = Watchdog(PassThrough(), periods=0)
    answered(wd, 0, 1.0)
    assert all(wd.clock(k * TS, TS) == (None, None) for k in range(1, 100))
    assert not wd.safe and wd.entries == 0


def test_relaxed_or_disabled_at_runtime_leaves_the_safe_state():
    wd = Watchdog(PassThrough(), periods=1)
    answered(wd, 0, 1.0)
    wd.clock(2 * TS, TS)
    assert wd.safe
    wd.configure(10, 'zero', 1.0)                 # relaxed: age 3 ≤ 10
    assert wd.clock(3 * TS, TS) == (None, LEFT) and not wd.safe
    wd.configure(1, 'zero', 1.0)
    assert wd.clock(4 * TS, TS) == (0.0, ENTERED)
    wd.configure(0, 'zero', 1.0)                  # off
    assert wd.clock(5 * TS, TS) == (None, LEFT) and wd.entries == 2


def test_reset_forgets_estimates_and_answers_keeps_counters():
    wd = Watchdog(PassThrough(), periods=1, mode='hold')
    answered(wd, 0, 1.0)
    answered(wd, 1, 2.0)
    wd.clock(3 * TS, TS)
    assert wd.safe
    assert wd.reset() == LEFT
    assert (wd.last_estimate_ns, wd.answered_ns, wd.u_law, wd.safe) == (None, -1, 0.0, False)
    assert wd.entries == 1
    assert wd.reset() is None
    assert wd.clock(0, TS) == (None, None)        # no estimate since the reset
    assert answered(wd, 0, 0.5) == (True, None)   # stamp 0 answered again after the reset


# -- late versus dead: the estimator's link (liveliness) -------------------------------------

def run_estimates(wd, last):
    """Clock and estimate for samples 0..last (period TS from sample 1), each answered."""
    for k in range(last + 1):
        wd.clock(k * TS, TS if k else None)
        answered(wd, k, 0.5)


def test_late_but_alive_waits_up_to_its_bound_then_goes_safe():
    """ALIVE: ages up to late_periods are waited for (no command, no entry); beyond: safe."""
    wd = Watchdog(PassThrough(), periods=4, late_periods=20)
    assert wd.link(ALIVE) == (None, None)
    run_estimates(wd, 1)
    for k in range(2, 22):                       # ages 1..20 periods: late, waited for
        assert wd.clock(k * TS, TS) == (None, None), k
    assert not wd.safe and wd.entries == 0 and wd.late_ticks == 20 - 4
    assert wd.max_age_periods == pytest.approx(20.0)
    assert wd.clock(22 * TS, TS) == (0.0, ENTERED)   # age 21 > 20
    assert wd.entries == 1 and wd.dead_entries == 0


def test_late_estimate_answers_its_sample_and_nothing_was_entered():
    """A burst of late ticks while alive: the estimates answer their samples when they come."""
    wd = Watchdog(PassThrough(), periods=4, late_periods=20)
    wd.link(ALIVE)
    run_estimates(wd, 1)
    for k in range(2, 12):                       # 10 ticks, no estimate (a stall)
        assert wd.clock(k * TS, TS) == (None, None)
    for k in range(2, 12):                       # the late estimates come, in order
        assert answered(wd, k, 1.0) == (True, None)
    assert wd.entries == 0 and wd.superseded == 0 and wd.answered_ns == 11 * TS


def test_dead_goes_safe_at_once_when_the_link_is_lost_with_an_overdue_estimate():
    """LOST with age > periods: the latest sample is answered at the event, between ticks."""
    ctrl = PassThrough()
    wd = Watchdog(ctrl, periods=4, late_periods=50)
    wd.link(ALIVE)
    run_estimates(wd, 1)
    for k in range(2, 7):                        # ages 1..5: alive, so waited for
        assert wd.clock(k * TS, TS) == (None, None)
    u, change = wd.link(LOST)                    # the lease lapsed: age 5 > 4 at sample 6
    assert (u, change) == (0.0, ENTERED) and wd.answered_ns == 6 * TS
    assert wd.dead_entries == 1
    assert ctrl.calls[-1][0] == pytest.approx(0.06)
    assert wd.clock(7 * TS, TS) == (0.0, None)   # then one safe command per tick


def test_lost_link_trips_at_periods_when_the_event_comes_early():
    """LOST before the estimate is overdue: no trip at the event; the tick past `periods` trips."""
    wd = Watchdog(PassThrough(), periods=4, late_periods=50)
    wd.link(ALIVE)
    run_estimates(wd, 1)
    wd.clock(2 * TS, TS)
    assert wd.link(LOST) == (None, None) and not wd.safe
    for k in (3, 4, 5):                          # ages 2..4
        assert wd.clock(k * TS, TS) == (None, None)
    assert wd.clock(6 * TS, TS) == (0.0, ENTERED)


def test_a_liveliness_lapse_while_estimates_come_on_time_is_no_trip():
    """Lapses and returns of liveliness (a busy machine) between on-time estimates: no entry."""
    wd = Watchdog(PassThrough(), periods=4, late_periods=50)
    for k in range(200):
        wd.clock(k * TS, TS if k else None)
        if k % 7 == 3:
            assert wd.link(LOST) == (None, None)
        if k % 7 == 4:
            assert wd.link(ALIVE) == (None, None)
        answered(wd, k, 0.5)
    assert wd.entries == 0 and not wd.safe


def test_recovery_only_by_an_estimate_not_by_liveliness_alone():
    """A restarted estimator's liveliness does not end the safe state; its first estimate does."""
    wd = Watchdog(PassThrough(), periods=4, late_periods=50)
    wd.link(ALIVE)
    run_estimates(wd, 1)
    for k in range(2, 7):
        wd.clock(k * TS, TS)
    wd.link(LOST)
    assert wd.safe
    assert wd.link(ALIVE) == (None, None)        # restarted: alive, no estimate yet
    for k in range(7, 12):
        assert wd.clock(k * TS, TS) == (0.0, None) and wd.safe
    assert answered(wd, 12, 0.7) == (True, LEFT)
    assert wd.clock(13 * TS, TS) == (None, None) and wd.entries == 1


def test_unknown_link_keeps_the_period_count():
    """No liveliness offered (UNKNOWN): the period count alone, as before the link existed."""
    wd = Watchdog(PassThrough(), periods=3, late_periods=50)
    assert wd.state == UNKNOWN
    run_estimates(wd, 1)
    for k in (2, 3, 4):
        assert wd.clock(k * TS, TS) == (None, None)
    assert wd.clock(5 * TS, TS) == (0.0, ENTERED)


def test_late_bound_below_periods_is_periods():
    """late_periods below periods never makes an alive estimator stricter than an unknown one."""
    wd = Watchdog(PassThrough(), periods=4, late_periods=1)
    wd.link(ALIVE)
    run_estimates(wd, 0)
    for k in (1, 2, 3, 4):
        assert wd.clock(k * TS, TS) == (None, None)
    assert wd.clock(5 * TS, TS) == (0.0, ENTERED)


MS = 1_000_000      # wall ns


def test_lost_link_with_a_sample_waiting_longer_than_the_lease_trips_before_periods():
    """Wall-time deadline: LOST and the latest sample waiting > dead_wall_ns: safe at once.

    At a low rate the period count would take `periods` periods; the lease takes less.
    """
    wd = Watchdog(PassThrough(), periods=4, late_periods=50, dead_wall_ns=8 * MS)
    wd.link(ALIVE, 0)
    for k in (0, 1):                             # 100 Hz in wall time: tick k at 10k ms
        wd.clock(k * TS, TS if k else None, 10 * k * MS)
        answered_at(wd, k, 0.5, (10 * k + 1) * MS)
    assert wd.clock(2 * TS, TS, 20 * MS) == (None, None)   # sample 2 waits from 20 ms
    assert wd.link(LOST, 25 * MS) == (None, None)          # 5 ms: within the lease
    assert wd.clock(3 * TS, TS, 30 * MS) == (0.0, ENTERED)  # 10 ms > 8: dead at sample 3
    assert wd.dead_entries == 1


def test_lost_link_at_1khz_waits_for_the_lease_not_the_period_count():
    """At 1 kHz a LOST link waits for the lease, not for the period count.

    Wall times passed in: ages past `periods` with a wait within the lease are no trip (a
    starved estimator, late by less than the lease); past the lease: dead.
    """
    wd = Watchdog(PassThrough(), periods=4, late_periods=50, dead_wall_ns=6 * MS)
    wd.link(ALIVE, 0)
    for k in (0, 1):
        wd.clock(k * TS, TS if k else None, k * MS)
        answered_at(wd, k, 0.5, k * MS + MS // 2)
    wd.clock(2 * TS, TS, 2 * MS)                 # sample 2 waits from 2 ms
    assert wd.link(LOST, 3 * MS) == (None, None)
    for k in range(3, 9):                        # ages 2..7 periods, waits 1..6 ms: no trip
        assert wd.clock(k * TS, TS, k * MS) == (None, None), k
    assert wd.link(LOST, 8 * MS + MS // 2) == (0.0, ENTERED)   # 6.5 ms > 6: dead
    assert wd.answered_ns == 8 * TS and wd.dead_entries == 1


def test_lockstep_waiting_sample_never_trips_until_the_plant_moves_on():
    """Lockstep: the plant waits for the answer, no newer /clock: LOST and a long wait is no trip.

    Only once the plant has gone on (its timeout: the next /clock) is the estimator dead.
    """
    wd = Watchdog(PassThrough(), periods=4, late_periods=50, dead_wall_ns=6 * MS)
    wd.link(ALIVE, 0)
    wd.clock(0, None, 0)
    answered_at(wd, 0, 0.5, 1 * MS)
    wd.clock(TS, TS, 2 * MS)                     # sample 1 waits (a slow estimator)
    assert wd.link(LOST, 3 * MS) == (None, None)
    assert wd.link(LOST, 900 * MS) == (None, None) and not wd.safe   # 0.9 s: no newer tick
    assert wd.clock(2 * TS, TS, 1002 * MS) == (0.0, ENTERED)        # the plant went on


def test_a_lapse_at_a_tick_of_a_slow_loop_is_no_trip():
    """LOST just after a tick whose estimate is on its way (wait < lease): no entry."""
    wd = Watchdog(PassThrough(), periods=4, late_periods=50, dead_wall_ns=8 * MS)
    wd.link(ALIVE, 0)
    for k in range(50):                          # 100 Hz; each estimate 1 ms after its tick
        wd.clock(k * TS, TS if k else None, 10 * k * MS)
        if k % 5 == 2:
            assert wd.link(LOST, (10 * k) * MS + MS // 2) == (None, None)
        answered_at(wd, k, 0.5, (10 * k + 1) * MS)
        if k % 5 == 2:
            wd.link(ALIVE, (10 * k + 2) * MS)
    assert wd.entries == 0


def answered_at(wd, k, u, now_ns):
    """Feed an estimate at sample k received at wall now_ns, answered with u."""
    answer, change = wd.estimate(k * TS, now_ns)
    if answer:
        wd.commanded(k * TS, u)
    return answer, change


def answered_at_1khz():
    """Return a 1 kHz watchdog (lease 6 ms, alive): samples 0-2 answered 0.5 ms after ticks."""
    wd = Watchdog(PassThrough(), periods=4, late_periods=50, dead_wall_ns=6 * MS)
    wd.link(ALIVE, 0)
    for k in range(3):
        wd.clock(k * TS, TS if k else None, k * MS)
        answered_at(wd, k, 0.5, k * MS + MS // 2)
    return wd


def waiting_at_3_ms():
    """Return `answered_at_1khz()` with sample 3 waiting from 3 ms."""
    wd = answered_at_1khz()
    wd.clock(3 * TS, TS, 3 * MS)
    return wd


def test_a_pause_of_the_whole_machine_is_no_trip_and_a_dead_estimator_is_found_after_it():
    """1 kHz, lease 6 ms: sample 3 waits when every process pauses 100 ms (a VM's steal).

    After it the lapsed liveliness (LOST) and the plant's next tick come first: the controller
    heard nothing for the pause, so the wait restarts there and no entry follows; the
    estimate then answers. A second such wait, the estimator now dead, trips a lease after
    the resume's restart, not at once.
    """
    wd = waiting_at_3_ms()                       # sample 3 waits from 3 ms; the pause
    assert wd.link(LOST, 103 * MS) == (None, None) and wd.silent_gaps == 1
    assert wd.clock(4 * TS, TS, 103 * MS + MS // 10) == (None, None)
    assert answered_at(wd, 3, 0.5, 104 * MS) == (True, None)
    wd.link(ALIVE, 104 * MS + MS // 10)
    assert answered_at(wd, 4, 0.5, 104 * MS + MS // 5) == (True, None)
    assert wd.entries == 0 and not wd.safe
    for k in range(5, 8):                        # the loop's pace again, 1 ms
        wd.clock(k * TS, TS, (100 + k) * MS)
        answered_at(wd, k, 0.5, (100 + k) * MS + MS // 2)
    wd.clock(8 * TS, TS, 108 * MS)               # sample 8 waits from 108 ms; pause again
    assert wd.link(LOST, 208 * MS) == (None, None) and wd.silent_gaps == 2
    for k in range(9, 14):                       # the estimator is dead: waits 1..5 ms
        assert wd.clock(k * TS, TS, (200 + k) * MS) == (None, None), k
    assert wd.clock(14 * TS, TS, 214 * MS + MS // 2) == (0.0, ENTERED)   # 6.5 ms > 6
    assert wd.dead_entries == 1


def test_without_the_pause_the_same_wait_trips_at_once():
    """The sequence above with the controller hearing ticks through the wait: dead at once."""
    wd = waiting_at_3_ms()
    for k in range(1, 100):                      # a silent estimator, the controller awake
        wd.link(LOST if k > 5 else ALIVE, (3 + k) * MS)
    assert wd.link(LOST, 103 * MS) == (None, None)   # no newer tick yet: lockstep-like wait
    assert wd.clock(4 * TS, TS, 103 * MS + MS // 10) == (0.0, ENTERED)
    assert wd.silent_gaps == 0


def waiting_at_sample_1(periods=4):
    """Return a watchdog (lease 6 ms, alive): sample 0 answered, sample 1 waiting from 1 ms."""
    wd = Watchdog(PassThrough(), periods=periods, late_periods=50, dead_wall_ns=6 * MS)
    wd.link(ALIVE, 0)
    wd.clock(0, None, 0)
    answered_at(wd, 0, 0.5, MS // 2)
    wd.clock(TS, TS, MS)
    return wd


def test_lockstep_timeout_gap_keeps_a_lost_links_wait():
    """A gap after the link was LOST (the plant waiting out its timeout) restarts nothing."""
    wd = waiting_at_sample_1()
    wd.link(LOST, 7 * MS)        # 6 ms of nothing before it (> 3 + 1): the wait restarts
    assert wd.silent_gaps == 1 and wd.waiting_since_ns == 7 * MS
    assert wd.clock(2 * TS, TS, 1001 * MS) == (0.0, ENTERED) and wd.silent_gaps == 2


def test_an_idle_controller_rechecks_a_lost_link_a_lease_after_its_silence():
    """No event after the gap: the recheck finds the estimator dead a lease later.

    A realtime plant's ticks stopped (samples 2..8 wait, the link alive); the estimator dies
    and its LOST comes after 50 ms without events: the wait restarts, the recheck is due, and
    judged within the lease nothing happens, after it the latest sample gets the safe command.
    Lockstep (no newer /clock than the waiting sample) has no recheck: the plant's next tick
    judges it.
    """
    wd = Watchdog(PassThrough(), periods=2, late_periods=50, dead_wall_ns=6 * MS)
    wd.link(ALIVE, 0)
    for k in range(9):
        wd.clock(k * TS, TS if k else None, k * MS)
        if k < 2:
            answered_at(wd, k, 0.5, k * MS + MS // 2)
    assert not wd.recheck_due()
    assert wd.link(LOST, 58 * MS) == (None, None) and wd.recheck_due()
    assert wd.link(LOST, 63 * MS) == (None, None)              # 5 ms since the restart
    assert wd.link(LOST, 65 * MS) == (0.0, ENTERED)            # 7 ms: dead
    assert wd.answered_ns == 8 * TS and not wd.recheck_due()
    lockstep = waiting_at_sample_1(periods=2)
    lockstep.link(LOST, 60 * MS)
    assert not lockstep.recheck_due()


def test_the_pace_of_a_100_hz_loop_is_learned_and_its_ticks_are_no_silence():
    """100 Hz in wall time, each estimate 0.5 ms after its tick: the pace is 10 ms.

    A LOST 8 ms after an unanswered tick is no silence then (8 < 3 + 10): the estimator
    died, and the next tick finds it dead, 10 ms after the wait began. A 100 ms pause is
    silence, and it does not become the pace.
    """
    wd = Watchdog(PassThrough(), periods=4, late_periods=50, dead_wall_ns=6 * MS)
    wd.link(ALIVE, 0)
    for k in range(50):
        wd.clock(k * TS, TS if k else None, 10 * k * MS)
        answered_at(wd, k, 0.5, 10 * k * MS + MS // 2)
    assert wd.pace_ns == 10 * MS and wd.silent_gaps == 1       # the first tick pair only
    wd.clock(50 * TS, TS, 500 * MS)
    assert wd.link(LOST, 508 * MS) == (None, None) and wd.silent_gaps == 1
    assert wd.clock(51 * TS, TS, 510 * MS) == (0.0, ENTERED)
    wd.clock(52 * TS, TS, 620 * MS)                             # a pause of 100 ms
    assert wd.silent_gaps == 2 and wd.pace_ns == 10 * MS


def test_a_recheck_no_longer_due_leaves_a_pause_to_the_next_event():
    """The link back ALIVE, the node's armed timer finds nothing due and judges nothing.

    Sample 3 waits; LOST (a recheck due), then ALIVE; the pause; at its end the overdue timer
    (not due: the node returns) and then LOST: the silence restarts the wait, no entry. A
    link lost before a pause keeps its wait: the overdue recheck is silence, and dead.
    """
    wd = waiting_at_3_ms()
    wd.clock(4 * TS, TS, 4 * MS)
    wd.link(LOST, 4 * MS + MS // 2)
    assert wd.recheck_due()
    wd.link(ALIVE, 5 * MS)
    assert not wd.recheck_due()
    assert wd.link(LOST, 105 * MS) == (None, None) and wd.silent_gaps == 1
    assert wd.clock(5 * TS, TS, 105 * MS + MS // 10) == (None, None)
    assert answered_at(wd, 5, 0.5, 106 * MS) == (True, None) and wd.entries == 0
    wd.clock(6 * TS, TS, 107 * MS)
    wd.clock(7 * TS, TS, 108 * MS)
    wd.link(LOST, 108 * MS + MS // 2)            # lost, then the pause
    assert wd.recheck_due()
    assert wd.link(LOST, 208 * MS) == (0.0, ENTERED) and wd.silent_gaps == 2


def inactive_for_100_ticks():
    """Return `answered_at_1khz()` with samples 3-102 answered by an inactive controller."""
    wd = answered_at_1khz()
    for k in range(3, 103):                      # the inactive controller answers each tick
        assert wd.safe_command(k * TS) == 0.0
    return wd


def test_resume_after_an_inactive_time_counts_the_age_afresh():
    """Reactivated: the first tick is no entry, its estimate answers it.

    Without resume the same tick finds the last estimate 101 periods old: safe, and the
    estimate that follows is superseded.
    """
    for resumed in (False, True):
        wd = inactive_for_100_ticks()
        if resumed:
            assert wd.resume() is None
        u, change = wd.clock(103 * TS, TS, 103 * MS)
        assert (change is None) == resumed and (u is None) == resumed
        left = None if resumed else LEFT
        assert answered_at(wd, 103, 0.5, 103 * MS + MS // 2) == (resumed, left)


def test_a_dead_estimator_after_the_activation_is_found_from_it():
    """No estimate after the activation: the age counts from the last inactive answer."""
    wd = inactive_for_100_ticks()
    wd.resume()
    for k in range(103, 153):                    # ages 1..50 periods: the late bound
        assert wd.clock(k * TS, TS, k * MS) == (None, None), k
    assert wd.clock(153 * TS, TS, 153 * MS) == (0.0, ENTERED)
