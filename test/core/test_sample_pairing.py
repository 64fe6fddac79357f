"""`SamplePairing` without ROS, fed event sequences.

The command wait, losses and the degraded state, gap stepping, the reset, the stamp gate
after a prediction.
"""
import numpy as np
import pytest

from mems_control.loop import sample_pairing
from mems_control.loop.clock_follower import ClockFollower
from mems_control.loop.rejection import InputRejected, check_newer
from mems_control.loop.sample_pairing import SamplePairing

P = 10_000_000                       # 10 ms in ns
Y = np.array([0.25, -0.5])


class FakeEstimator:
    """Records its calls; the estimate is (t, u, 1 if measured else 0)."""

    def __init__(self, fail_at=(), error=ValueError):
        self.steps, self.ahead, self.resets = [], [], 0
        self.fail_at, self.error = set(fail_at), error

    def step(self, t, y, u):
        if round(t * 1e9) in self.fail_at:
            raise self.error('no step here')
        self.steps.append((round(t * 1e9), None if y is None else tuple(y), u))
        return np.array([t, u, 0.0 if y is None else 1.0])

    def predict_ahead(self, t, u):
        self.ahead.append((round(t * 1e9), u))

    def reset(self):
        self.resets += 1


class Loop:
    """A pairing with its clock and the events it told its owner, in order."""

    def __init__(self, loss_wait=0.002, command_wait=0.5, max_predictions=10, **est):
        self.clock = ClockFollower()
        self.est = FakeEstimator(**est)
        self.events = []
        self.p = SamplePairing(
            self.est, lambda x: x, self.clock, loss_wait, command_wait, max_predictions,
            publish=lambda t, out: self.events.append(('publish', t // P)),
            answered=lambda: self.events.append(('answered',)),
            degraded_changed=lambda on: self.events.append(('degraded', on)),
            wait_for_measurement=lambda on: self.events.append(('wait', on)),
            log=lambda level, key, message, period=2.0: self.events.append(('log', key)))

    def tick(self, k, now=0.0):
        self.clock.tick(k * P)
        self.p.clock_tick(k * P, now)

    def measured(self, k, u, now=0.0):
        """Sample k as in lockstep: measurement, /clock, then the command answering it."""
        self.p.measurement(k * P, Y, now)
        self.tick(k, now)
        self.p.command(k * P, u)

    def published(self):
        return [e[1] for e in self.events if e[0] == 'publish']

    def take(self):
        events, self.events = self.events, []
        return events


def test_measurement_waits_for_the_command_answering_the_sample_before():
    lp = Loop()
    lp.measured(0, 0.5)
    assert lp.est.steps == [(0, tuple(Y), 0.0)]          # the first sample: u = 0
    lp.p.measurement(P, Y, 1.0)                          # before the /clock and command 0?
    lp.tick(1, 1.0)
    assert len(lp.est.steps) == 2 and lp.est.steps[-1][2] == 0.5   # command 0 was in
    lp.p.measurement(2 * P, Y, 2.0)                      # command 1 not in yet: pending
    assert lp.p.pending == (2 * P, Y, 2.0) and len(lp.est.steps) == 2
    lp.p.command(P, 0.75)
    assert lp.p.pending is None and lp.est.steps[-1] == (2 * P, tuple(Y), 0.75)
    assert lp.p.missing_commands == 0 and lp.published() == [0, 1, 2]


def test_a_command_that_never_comes_costs_command_wait_then_the_last_one_is_used():
    lp = Loop(command_wait=0.5)
    lp.measured(0, 0.5)
    lp.p.measurement(P, Y, 10.0)     # command 0 is in: at once
    assert lp.p.pending is None and len(lp.est.steps) == 2
    lp.p.measurement(2 * P, Y, 20.0)  # command 1 missing
    lp.p.timer(20.4)
    assert lp.p.pending is not None and lp.p.missing_commands == 0
    lp.p.command(5 * P, -1.0)        # a command for another sample: the last one received
    lp.p.timer(20.5)
    assert lp.p.pending is None and lp.p.missing_commands == 1
    assert lp.est.steps[-1] == (2 * P, tuple(Y), -1.0)
    # the next sample flushes a pending one at once, whatever the wall time
    lp.p.measurement(3 * P, Y, 30.0)
    lp.p.measurement(4 * P, Y, 30.0)
    assert lp.p.missing_commands == 2 and lp.est.steps[-1] == (3 * P, tuple(Y), -1.0)
    assert lp.p.pending == (4 * P, Y, 30.0) and lp.published() == [0, 1, 2, 3]


def test_predict_ahead_once_the_command_for_the_last_sample_is_in():
    lp = Loop()
    lp.measured(0, 0.5)
    assert lp.est.ahead == []                            # no period known yet
    lp.measured(1, 0.25)
    assert lp.est.ahead == [(2 * P, 0.25)]
    lp.p.command(0, 0.5)                                 # not the last sample's: nothing
    assert lp.est.ahead == [(2 * P, 0.25)]


def test_losses_predicted_up_to_max_predictions_then_degraded_until_a_measurement():
    m = 2
    lp = Loop(max_predictions=m)
    lp.measured(0, 0.0)
    lp.measured(1, 0.1)
    lp.take()
    for k in range(2, 2 + m + 2):                        # /clock only: samples lost
        lp.tick(k)
        assert lp.take() == [('wait', True)] and lp.p.awaited_ns == k * P
        lp.p.loss_timeout(0.1)
        events = lp.take()
        if k < 2 + m:
            assert events == [('wait', False), ('publish', k), ('answered',)], k
        elif k == 2 + m:
            assert events == [('wait', False), ('degraded', True)], k
        else:
            assert events == [('wait', False)], k
        assert lp.est.steps[-1] == (k * P, None, 0.1 if k == 2 else 0.0)
        lp.p.command(k * P, 0.0)     # the watchdog's answer
    assert lp.p.degraded and lp.p.consecutive_missing == m + 2
    assert lp.p.predictions == m + 2 and lp.p.unpublished_predictions == 2
    lp.p.measurement((2 + m + 2) * P, Y, 1.0)
    assert lp.take() == [('publish', 2 + m + 2), ('degraded', False), ('answered',)]
    assert not lp.p.degraded and lp.p.consecutive_missing == 0


def test_measurement_within_the_loss_wait_is_no_loss():
    lp = Loop()
    lp.measured(0, 0.0)
    lp.take()
    lp.tick(1)                       # the /clock first
    lp.p.measurement(P, Y, 0.0)
    assert lp.take() == [('wait', True), ('wait', False), ('publish', 1), ('answered',)]
    assert lp.p.predictions == 0 and lp.p.awaited_ns is None


def test_a_later_measurement_means_the_awaited_sample_was_lost():
    lp = Loop()
    lp.measured(0, 0.0)
    lp.measured(1, 0.2)
    lp.take()
    lp.tick(2)
    lp.p.measurement(3 * P, Y, 0.0)  # sample 2's measurement never came
    assert lp.take() == [('wait', True), ('wait', False), ('publish', 2), ('answered',)]
    assert lp.p.pending == (3 * P, Y, 0.0)                # waits for command 2
    assert lp.est.steps[-1] == (2 * P, None, 0.2) and lp.p.predictions == 1


def test_without_loss_wait_a_tick_alone_is_predicted_at_once():
    lp = Loop(loss_wait=0.0)
    lp.measured(0, 0.3)
    lp.take()
    lp.tick(1)
    assert lp.take() == [('publish', 1), ('answered',)]
    assert lp.est.steps[-1] == (P, None, 0.3)


def test_a_measurement_after_its_sample_was_predicted_is_a_duplicate():
    lp = Loop(loss_wait=0.0)
    lp.measured(0, 0.3)
    lp.tick(1)                       # predicted
    assert lp.p.newest_ns == P
    with pytest.raises(InputRejected) as info:
        check_newer(P, lp.p.newest_ns)
    assert info.value.reason == 'duplicate'
    lp.p.measurement(2 * P, Y, 0.0)  # pending for command 1: the gate is at sample 2
    assert lp.p.newest_ns == 2 * P


def test_unannounced_samples_are_stepped_through_unpublished():
    lp = Loop()
    lp.measured(0, 0.1)
    lp.measured(1, 0.2)
    lp.take()
    lp.p.command(2 * P, 0.3)         # a command for sample 2, whose /clock never came
    lp.p.measurement(4 * P, Y, 0.0)  # samples 2 and 3 announced by nothing
    assert lp.est.steps[-3:] == [(2 * P, None, 0.2), (3 * P, None, 0.3),
                                 (4 * P, tuple(Y), 0.3)]
    assert lp.take() == [('publish', 4), ('answered',)]
    assert lp.p.predictions == 2 and lp.p.unpublished_predictions == 2
    assert lp.p.consecutive_missing == 0


def test_gap_stepping_is_bounded(monkeypatch):
    monkeypatch.setattr(sample_pairing, 'MAX_GAP_STEPS', 3)
    lp = Loop()
    lp.measured(0, 0.1)
    lp.measured(1, 0.2)
    lp.take()
    lp.p.measurement(20 * P, Y, 0.0)
    assert [s[0] for s in lp.est.steps[2:]] == [2 * P, 3 * P, 4 * P, 20 * P]
    assert lp.take() == [('log', 'gap'), ('publish', 20), ('answered',)]


def test_reset_returns_to_the_first_sample_and_leaves_the_degraded_state():
    lp = Loop(max_predictions=0, loss_wait=0.0)
    lp.measured(0, 0.1)
    lp.tick(1)                       # one missing sample: degraded at once
    lp.p.measurement(2 * P, Y, 0.0)  # pending: no command for sample 1
    assert lp.p.degraded and lp.p.pending is not None
    lp.take()
    lp.p.reset()
    assert lp.take() == [('wait', False), ('degraded', False)]
    assert lp.est.resets == 1 and lp.p.pending is None and lp.p.prev_ns is None
    assert lp.p.commands == {} and lp.p.u_last == 0.0 and lp.p.newest_ns == -1
    lp.p.measurement(0, Y, 0.0)      # the restarted plant's first sample: u = 0, at once
    assert lp.est.steps[-1] == (0, tuple(Y), 0.0) and lp.published()[-1] == 0


@pytest.mark.parametrize('error', [ValueError, OverflowError, ZeroDivisionError])
def test_a_failed_step_is_counted_and_the_sample_not_taken(error):
    lp = Loop(fail_at={P}, error=error)     # OverflowError: a diverging filter's float power
    lp.measured(0, 0.1)
    lp.take()
    lp.p.measurement(P, Y, 0.0)
    assert lp.take() == [('log', 'step')]
    assert lp.p.failures == 1 and lp.p.prev_ns == 0
