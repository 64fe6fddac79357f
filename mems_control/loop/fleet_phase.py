"""The start phases of a fleet's realtime plants: device k of n ticks at k/n of the period.

N plants in one process, started at one moment, would tick at the same instants: their N
samples would queue behind each other in the estimator's and the controller's process, and the
last device would wait for the N − 1 before it. Spread over the period, each device's sample
finds the pipeline empty. The grid is common to the fleet (`origin_ns`), so the phases hold
however long each device takes to connect.
"""


def slot_delay_ns(now_ns, origin_ns, period_ns, k, n):
    """Return the wait (ns, ≥ 0) from `now_ns` to device k's next slot.

    The slots of device k (0 … n − 1) are origin_ns + (m + k/n)·period_ns for integer m.
    """
    if not 0 <= k < n:
        raise ValueError(f'device index {k} outside 0..{n - 1}')
    if period_ns <= 0:
        raise ValueError(f'period must be positive, got {period_ns} ns')
    offset = (k * period_ns) // n
    return (origin_ns + offset - now_ns) % period_ns
