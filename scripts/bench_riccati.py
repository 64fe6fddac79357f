#!/usr/bin/env python3
"""Benchmark PerTickRiccatiSolver vs scipy.linalg.solve_continuous_are on (6.111).

Problems: Jacobians of the Van der Pol-Duffing model along an open-loop RK4 trajectory
sampled at the controller tick (1 kHz), B = [0,0,0,1]^T, Q = I, r = 0.01, rho = 6. Calls are
interleaved (order alternating) in one process. No rclpy. The code lives in
`mems_control.tools.bench.numerics` (`benchmark_riccati`), where `mems bench` runs it on a
recorded closed-loop trajectory too. Usage: python scripts/bench_riccati.py [--n 2000] [--seed 1]
(seed 1 stays feasible for rho = 6; seed 0 crosses rho_min > 6 for a while)
"""
import argparse
import os
import sys

os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from mems_control.tools.bench.numerics import benchmark_riccati  # noqa: E402
from mems_control.tools.bench.table import format_riccati_table  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--n', type=int, default=2000)
    ap.add_argument('--seed', type=int, default=1)
    ap.add_argument('--no-robust', action='store_true')
    a = ap.parse_args(argv)
    res = benchmark_riccati(n_problems=a.n, seed=a.seed, include_robust=not a.no_robust)
    print(format_riccati_table(res))
    return 0


if __name__ == '__main__':
    sys.exit(main())
