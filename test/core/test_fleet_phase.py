"""The slots of a fleet's realtime plants (`loop.fleet_phase`)."""
import pytest

from mems_control.loop.fleet_phase import slot_delay_ns

PERIOD = 4_000_000      # 250 Hz


@pytest.mark.parametrize('n', [1, 2, 3, 8, 16])
def test_device_k_starts_at_k_over_n_of_the_period(n):
    """From any moment, device k's start lands on origin + (m + k/n)·period, within a period."""
    origin = 1_234_567_891
    for now in (origin, origin + 1, origin + 3 * PERIOD + 17, origin - 5 * PERIOD - 3):
        for k in range(n):
            wait = slot_delay_ns(now, origin, PERIOD, k, n)
            assert 0 <= wait < PERIOD
            assert (now + wait - origin) % PERIOD == (k * PERIOD) // n


def test_the_slots_of_n_devices_are_spread_evenly():
    """Started at one moment, 8 devices tick half a millisecond apart at 250 Hz."""
    now = 10 ** 12 + 999
    starts = sorted((now + slot_delay_ns(now, 0, PERIOD, k, 8)) % PERIOD for k in range(8))
    assert [b - a for a, b in zip(starts, starts[1:])] == [PERIOD // 8] * 7


def test_bad_index_or_period_refused():
    with pytest.raises(ValueError):
        slot_delay_ns(0, 0, PERIOD, 3, 3)
    with pytest.raises(ValueError):
        slot_delay_ns(0, 0, 0, 0, 1)
