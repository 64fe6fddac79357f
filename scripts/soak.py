#!/usr/bin/env python3
"""Soak run from a source checkout.

Plant (realtime), estimator and controller as three processes for `--minutes` at `--rate` Hz.

Reports per node the RSS (/proc/PID/status VmRSS, sampled every `--sample-period` s) at the
start, after the warm-up and at the end, its growth after the warm-up and its slope; the
plant's deadline misses (ticks whose sample was not answered before the next tick) and
in-time fraction, the sense→actuate latency p50/p99 (the plant's `stats_file`); the nodes'
rejected inputs and counters from their last /diagnostics. The runner is `mems bench`'s
(`mems_control.tools.bench.realtime.bench_soak`). Not a test: nothing is asserted.

    python scripts/soak.py [--minutes 10] [--rate 250] [--json FILE]
"""
import argparse
import json
import os
import sys

os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from mems_control.tools.bench.cli import json_default  # noqa: E402
from mems_control.tools.bench.realtime import bench_soak  # noqa: E402
from mems_control.tools.bench.suite import machine_info  # noqa: E402
from mems_control.tools.bench.table import format_soak  # noqa: E402


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--minutes', type=float, default=10.0, help='wall minutes (default 10)')
    parser.add_argument('--rate', type=float, default=250.0,
                        help='realtime plant rate in Hz (default 250)')
    parser.add_argument('--sample-period', type=float, default=5.0,
                        help='wall seconds between RSS samples (default 5)')
    parser.add_argument('--reliable', action='store_true',
                        help='reliable QoS on the loop topics (default best effort, as '
                        'mems bench)')
    parser.add_argument('--qos-depth', type=int, default=1,
                        help='history depth of the loop topics (default 1)')
    parser.add_argument('--domain', type=int,
                        help='ROS_DOMAIN_ID of the node processes (default 150 + pid %% 50)')
    parser.add_argument('--json', metavar='FILE', help='also write the results as JSON')
    args = parser.parse_args(argv)
    if not (args.minutes > 0 and args.rate > 0 and args.sample_period > 0):
        parser.error('--minutes, --rate and --sample-period must be positive')
    m = machine_info()           # the load before the run
    print(f'soak: {args.minutes:g} min at {args.rate:g} Hz ...', file=sys.stderr, flush=True)
    res = bench_soak(60.0 * args.minutes, rate=args.rate, reliable=args.reliable,
                     qos_depth=args.qos_depth, domain=args.domain,
                     sample_period=args.sample_period)
    res['machine'] = m
    print(f"machine: {m.get('cpu')}, {m['cpus']} cores, load {m.get('load_average')}")
    print(format_soak(res))
    if args.json:
        with open(args.json, 'w', encoding='utf-8') as fh:
            json.dump(res, fh, indent=2, default=json_default)
    return 0


if __name__ == '__main__':
    sys.exit(main())
