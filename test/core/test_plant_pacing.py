"""The plant's pacing (`loop.plant_pacing`) fed events and wall times, without ROS.

A stand-in simulator records the commands it is stepped with; its sample k is dropped when k
is in `dropped`. Wall times are made-up monotonic nanoseconds.
"""
import json

import numpy as np
import pytest

from mems_control.loop.plant_pacing import PlantPacing
from mems_control.loop.rejection import InputRejected

TS = 10_000_000
MS = 1_000_000


class StandInSim:
    """k, t_ns, t, x, measure() and step(u) of a PlantSimulator; the commands in `applied`."""

    def __init__(self, dropped=(), stop=None):
        self.k, self.t_ns, self.dt_ns = 0, 0, TS
        self.x = np.zeros(2)
        self.dropped, self.stop = set(dropped), stop
        self.applied = []

    @property
    def t(self):
        return self.t_ns * 1e-9

    def measure(self):
        return None if self.k in self.dropped else np.array([float(self.k)])

    def step(self, u):
        self.applied.append(u)
        self.k += 1
        self.t_ns += self.dt_ns
        return self.stop[1] if self.stop and self.k == self.stop[0] else None


def send(p, now):
    t_ns, y, _ = p.measure()
    p.sample_sent(t_ns, y is not None, now)
    return t_ns, y


def lockstep(**kw):
    sim = StandInSim(**{k: kw.pop(k) for k in ('dropped', 'stop') if k in kw})
    p = PlantPacing(sim, True, **kw)
    assert p.start() and not p.start()
    send(p, 0)
    return p, sim


def test_lockstep_steps_on_the_command_answering_the_sample():
    p, sim = lockstep()
    assert p.waiting_ns == 0
    assert p.command(0, 0.5, 100) == (True, False)
    assert p.waiting_ns is None
    assert p.step() == (None, False) and sim.applied == [0.5]
    send(p, 200)
    assert p.waiting_ns == TS
    assert p.command(TS, 0.7, 300) == (True, False)
    assert p.latency.count == 2 and p.latency.max_ns == 100 and p.misses == 0


def test_late_command_for_an_older_sample_is_held_without_a_step():
    """Waiting for sample 2, the command for sample 1 comes: taken (held), no step."""
    p, sim = lockstep()
    p.command(0, 0.1, 1)
    p.step()
    send(p, 2)
    assert p.check_wait(2 + int(1.5e9))           # sample 1 timed out
    p.step()
    send(p, 3)
    assert p.waiting_ns == 2 * TS
    assert refusal(p, TS) is None
    assert p.command(TS, 0.2, 4) == (False, False)
    assert p.u == 0.2 and p.waiting_ns == 2 * TS and p.answered_ns == TS


def refusal(p, stamp_ns):
    """Return the reason `check_command` refuses `stamp_ns` with (None: taken)."""
    try:
        p.check_command(stamp_ns)
    except InputRejected as exc:
        return exc.reason
    return None


def test_stamp_refusals():
    p, sim = lockstep()
    assert refusal(p, TS) == 'future'              # ahead of the current sample (0)
    assert refusal(p, 0) is None
    p.command(0, 0.1, 1)
    p.step()
    send(p, 2)
    assert refusal(p, 0) == 'duplicate'
    assert refusal(p, -5) == 'stale'
    with pytest.raises(InputRejected, match=f'future: stamp {2 * TS} ahead of sample {TS}'):
        p.check_command(2 * TS)
    assert refusal(p, TS) is None


def test_timeout_counts_a_miss_and_steps_with_the_held_command():
    p, sim = lockstep(lockstep_timeout=0.05)
    p.command(0, 0.7, 10)
    p.step()
    send(p, 1000)
    assert not p.check_wait(1000 + 50 * MS - 1)
    assert p.check_wait(1000 + 50 * MS)
    assert p.misses == 1 and p.waiting_ns is None
    assert not p.check_wait(1000 + 60 * MS)        # no wait any more: no second miss
    p.step()
    assert sim.applied == [0.7, 0.7]
    p.configure(0.0, 0.01, 3)                      # a runtime change applies to the next wait
    send(p, 2000)
    assert p.check_wait(2000 + 10 * MS) and p.misses == 2


def test_dropped_samples_are_waited_for_too():
    p, sim = lockstep(dropped={1})
    p.command(0, 0.1, 1)
    p.step()
    t_ns, y = send(p, 5)
    assert y is None and p.waiting_ns == t_ns == TS
    assert p.command(TS, 0.1, 6) == (True, False)
    assert p.latency.count == 1                    # no measurement sent: no latency sample


def test_holding_after_more_than_hold_warn_periods_then_resumed():
    p, sim = lockstep(hold_warn_periods=3)
    p.command(0, 0.4, 1)
    changes = []
    for _ in range(6):
        changes.append(p.step())
    assert changes == [(None, False)] * 3 + [(None, True)] + [(None, False)] * 2
    assert p.holding and p.unanswered == 6
    assert p.status() == ('warn', 'holding: no command for 6 samples, u=0.4 held')
    send(p, 2)
    assert p.command(sim.t_ns, 0.5, 3) == (True, True)
    assert not p.holding and p.status() == ('ok', 'running')


def test_duration_and_simulator_stop_finish_the_run():
    p, sim = lockstep(duration=0.03)
    for k in range(3):
        p.command(k * TS, 0.1, k)
        reason, _ = p.step()
        if k < 2:
            send(p, k)
    assert reason == 'duration' and p.finished and sim.k == 3
    assert p.command(2 * TS, 0.1, 9) == (False, False)          # taken, no step
    assert not p.tick() and not p.check_wait(10 ** 12)
    p, sim = lockstep(stop=(2, 'contact'))
    assert p.step() == (None, False)
    assert p.step() == ('contact', False)
    assert p.status() == ('error', 'contact') and p.diagnostics()['contact'] is True


def test_not_started_a_command_is_held_without_a_step():
    p = PlantPacing(StandInSim(), True)
    assert p.status() == ('ok', 'waiting for the loop to connect')
    assert p.command(0, 0.3, 1) == (False, False) and p.u == 0.3


def test_realtime_tick_misses_and_in_time_fraction():
    sim = StandInSim()
    p = PlantPacing(sim, False)
    p.start()
    send(p, 0)
    assert p.waiting_ns is None and p.in_time_fraction() is None
    answered = [True, True, False, True, False, False, True, True]
    for k, ok in enumerate(answered):
        if ok:
            p.command(sim.t_ns, 0.1 * k, 10 * k + 5)
        assert p.tick()
        p.step()
        send(p, 10 * k + 10)
    assert p.ticks == 8 and p.misses == 3
    assert p.in_time_fraction() == pytest.approx(1 - 3 / 8, abs=0)
    timing = p.timing()
    assert timing['wall_time_s'] == pytest.approx(80e-9) and timing['samples'] == 8
    assert timing['achieved_rate_hz'] == pytest.approx(8 / 80e-9)
    assert timing['in_time_fraction'] == 0.625 and timing['command_misses'] == 3


def test_write_timing(tmp_path):
    p, sim = lockstep()
    p.command(0, 0.1, 500)
    path = tmp_path / 'stats.json'
    p.write_timing(str(path), {'mode': 'lockstep'})
    data = json.loads(path.read_text())
    assert data['mode'] == 'lockstep' and data['latency']['count'] == 1
    assert data['in_time_fraction'] is None and data['finish_reason'] is None
    assert list(data)[-3:] == ['cpu_s', 'max_rss_kb', 'finish_reason']
    assert [f.name for f in tmp_path.iterdir()] == ['stats.json']
