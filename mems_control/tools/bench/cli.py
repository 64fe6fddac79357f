"""`mems bench`: the loop's speed, each figure measured beside its baseline in the same run.

The table goes to stdout and the bench's own progress lines to stderr; what the nodes and
libraries print while it runs (the nodes' [INFO] lines, written by rcutils to the process's
stderr) goes to a log file (--log), so that neither mixes into the table.
"""
import argparse
import contextlib
import json
import os
import sys
import tempfile
import time

import numpy as np

from mems_control.tools.bench.pauses import check_pause
from mems_control.tools.bench.realtime import REALTIME_RATES
from mems_control.tools.bench.suite import run_bench
from mems_control.tools.bench.table import format_table


def add_arguments(parser):
    """`mems bench`'s options on `parser`."""
    parser.add_argument('--json', metavar='FILE', help='write the results as JSON')
    parser.add_argument('--quick', action='store_true',
                        help='tiny sizes (a smoke test, ~30 s): not for the figures')
    parser.add_argument('--no-realtime', action='store_true',
                        help='skip the three-process realtime runs')
    parser.add_argument('--rates', type=float, nargs='+', default=list(REALTIME_RATES),
                        help='realtime plant rates in Hz (default 250 500 1000)')
    parser.add_argument('--seconds', type=float,
                        help='wall seconds per realtime run (default 6, the judged 1 kHz '
                        'runs 10; quick 1.5)')
    parser.add_argument('--repeats', type=int, default=5,
                        help='runs of the 1 kHz EventsExecutor configuration (default 5; the '
                        'targets take the median and the worst run)')
    parser.add_argument('--no-sweep', action='store_true',
                        help="skip the sweep's cases/s (serial, process pool, Dask)")
    parser.add_argument('--soak', type=float, default=0.0, metavar='SECONDS',
                        help='also a long 1 kHz realtime run sampling RSS and counting safe '
                        'entries, ending with a kill -9 of the estimator (e.g. 600)')
    parser.add_argument('--pause', type=float, nargs=2, metavar=('SECONDS', 'EVERY'),
                        help="with --soak: the soak's three processes stand still together "
                        'for SECONDS every EVERY seconds (SIGSTOP, SIGCONT), as a shared VM '
                        'does now and then; e.g. 0.05 0.3')
    parser.add_argument('--rt-priority', type=int, default=0, metavar='N',
                        help='run the realtime node processes under SCHED_FIFO priority N '
                        '(MEMS_RT_PRIORITY; needs CAP_SYS_NICE or an rtprio limit; default 0: '
                        'normal priority)')
    parser.add_argument('--reliable', action='store_true',
                        help='realtime runs with reliable QoS (default best effort)')
    parser.add_argument('--qos-depth', type=int, default=1,
                        help='history depth of the loop topics in the realtime runs (default 1)')
    parser.add_argument('--baseline-executor', choices=('single',), default='single',
                        help='executor of the realtime baseline runs')
    parser.add_argument('--fleet', action='store_true',
                        help='also the fleet on one host (N = 1 ... 16 devices at 100 and 250 '
                        'Hz, one process per role) and the loops across hosts')
    parser.add_argument('--log', metavar='FILE',
                        help='file for what the nodes print while the bench runs (default: '
                        'mems_bench-<time>.log in the temporary folder)')
    parser.add_argument('--domain', type=int,
                        help='ROS domain id of the bench\'s nodes, in this process and the '
                        'realtime node processes (default: a free private domain of this host, '
                        'as `mems run` claims one)')
    return parser


@contextlib.contextmanager
def output_to(path):
    """Send the process's stdout and stderr (file descriptors 1 and 2) to `path`.

    Yields a text stream on the terminal's stderr, for the bench's own progress lines.
    """
    sys.stdout.flush()
    sys.stderr.flush()
    saved = {fd: os.dup(fd) for fd in (1, 2)}
    terminal = os.fdopen(os.dup(saved[2]), 'w', buffering=1)
    with open(path, 'ab') as log_file:
        try:
            for fd in (1, 2):
                os.dup2(log_file.fileno(), fd)
            yield terminal
        finally:
            sys.stdout.flush()
            sys.stderr.flush()
            for fd, copy in saved.items():
                os.dup2(copy, fd)
                os.close(copy)
            terminal.close()


def cmd_bench(args):
    """Run the bench with the parsed `args`, print the table, write the JSON."""
    if args.pause is not None:
        if not args.soak:
            raise ValueError('--pause applies to the soak: give --soak SECONDS too')
        check_pause(*args.pause)
    from mems_control.tools.kernel_cache import announce_compilation
    announce_compilation()
    if getattr(args, 'rt_priority', 0):
        os.environ['MEMS_RT_PRIORITY'] = str(args.rt_priority)   # the node processes' own
    log_path = args.log or os.path.join(tempfile.gettempdir(),
                                        f'mems_bench-{time.strftime("%Y%m%d-%H%M%S")}.log')
    from mems_control.tools.domain import claimed_domain, private_environment
    with contextlib.ExitStack() as stack:
        domain = args.domain
        if domain is None:
            domain = stack.enter_context(claimed_domain())
            os.environ.update(private_environment(domain))
        else:
            os.environ['ROS_DOMAIN_ID'] = str(domain)
        terminal = stack.enter_context(output_to(log_path))

        def log(msg):
            print(msg, file=terminal, flush=True)
        log(f'(ROS domain {domain}; what the nodes print goes to {log_path})')
        res = run_bench(quick=args.quick, realtime=not args.no_realtime,
                        rates=tuple(args.rates), seconds=args.seconds, soak=args.soak,
                        reliable=args.reliable, qos_depth=args.qos_depth,
                        baseline_executor=args.baseline_executor, domain=domain, log=log,
                        repeats=max(1, args.repeats),
                        sweep=not getattr(args, 'no_sweep', False),
                        fleet=getattr(args, 'fleet', False), pause=args.pause)
    print(format_table(res))
    if 'hosts' in res:
        from mems_control.tools.bench.hosts import format_hosts
        print(format_hosts(res['hosts']))
    if args.json:
        with open(args.json, 'w', encoding='utf-8') as fh:
            json.dump(res, fh, indent=2, default=json_default)
    return 0


def json_default(o):
    """JSON form of numpy scalars and arrays (else the string)."""
    if hasattr(o, 'item'):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    return str(o)


def main(argv=None):
    """`mems bench` as a program."""
    parser = add_arguments(argparse.ArgumentParser(prog='mems bench', description=__doc__
                                                   .split('\n\n')[0]))
    args = parser.parse_args(argv)
    try:
        return cmd_bench(args)
    except ValueError as exc:       # refused arguments: one line, exit 2 (as `mems bench`)
        parser.error(str(exc))
