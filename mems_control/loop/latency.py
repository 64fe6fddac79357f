"""Constant-memory latency statistics (no ROS): a fixed histogram, exact count, mean and max.

The plant node feeds it the sense→actuate latency of every sample (wall time from publishing
measurement k to receiving the command stamped k); `mems bench` reads the summary. Memory does
not grow with the run length: 1 µs bins up to `max_us`, one overflow bin.
"""
import math

import numpy as np


class LatencyStats:
    """Histogram of latencies in nanoseconds; percentiles to 1 µs (bin upper edge)."""

    def __init__(self, max_us=50_000):
        self.max_us = int(max_us)
        self.bins = np.zeros(self.max_us + 1, dtype=np.int64)   # last bin: overflow
        self.count = 0
        self.total_ns = 0
        self.max_ns = 0

    def add(self, ns):
        ns = int(ns)
        if ns < 0:
            ns = 0
        self.count += 1
        self.total_ns += ns
        if ns > self.max_ns:
            self.max_ns = ns
        self.bins[min(ns // 1000, self.max_us)] += 1

    def percentile_us(self, q):
        """Return the q-th percentile (0..100) in µs: the upper edge of the bin holding it.

        nan if empty; the max itself when it falls in the overflow bin.
        """
        if not self.count:
            return math.nan
        rank = max(1, int(math.ceil(q / 100.0 * self.count)))
        # bins past the max are empty: summing up to it only (a few thousand bins, not
        # 50,000: ~5 µs instead of ~150 µs, which the plant paid twice per /diagnostics)
        top = min(self.max_ns // 1000, self.max_us) + 1
        i = int(np.searchsorted(np.cumsum(self.bins[:top]), rank))
        if i >= self.max_us:
            return self.max_ns / 1000.0
        return min(float(i + 1), self.max_ns / 1000.0)

    def summary(self):
        """{count, mean_us, p50_us, p90_us, p99_us, max_us} (None where empty)."""
        nan = None                    # JSON null where there is no sample
        return {
            'count': self.count,
            'mean_us': self.total_ns / self.count / 1000.0 if self.count else nan,
            'p50_us': self.percentile_us(50) if self.count else nan,
            'p90_us': self.percentile_us(90) if self.count else nan,
            'p99_us': self.percentile_us(99) if self.count else nan,
            'max_us': self.max_ns / 1000.0 if self.count else nan,
        }
