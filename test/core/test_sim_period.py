"""Periodic work in simulated time: the count depends on the stamps only."""
from mems_control.loop.sim_period import SimPeriod

MS = 1_000_000


def count(stamps, period):
    s = SimPeriod(period)
    return [t for t in stamps if s.due(t)]


def test_one_per_period_from_the_first_sample():
    """Over [0, 4 s] at 10 ms samples and a 1 s period: t = 0, 1, 2, 3, 4 s."""
    stamps = range(0, 4000 * MS + 1, 10 * MS)
    assert count(stamps, 1.0) == [k * 1000 * MS for k in range(5)]


def test_a_gap_in_the_samples_gives_one_point_not_a_burst():
    """Samples lost over 3 periods: one point at the next sample, then aligned again."""
    stamps = [0, 500 * MS, 3500 * MS, 3600 * MS, 4000 * MS]
    assert count(stamps, 1.0) == [0, 3500 * MS, 4000 * MS]


def test_a_clock_that_goes_back_starts_anew():
    """A restarted plant: due at its first sample again."""
    s = SimPeriod(1.0)
    assert [s.due(t) for t in (0, 10 * MS, 1000 * MS, 0, 10 * MS)] == [
        True, False, True, True, False]
