"""`mems sweep SCENARIO`: the scenario over a grid or a Monte Carlo of node parameters."""
import os
import shlex
import sys
import time

from mems_control.tools.sweep import ENGINES


def add_arguments(parser):
    """`mems sweep`'s options on `parser`."""
    parser.add_argument('scenario', help='a scenario name in config/ or a YAML')
    parser.add_argument('--grid', action='append', metavar='NODE.PARAM=V1,V2,...',
                        help='a grid axis (repeat for a cartesian product), e.g. '
                        '--grid plant.Omega=0.88,1.1,1.32')
    parser.add_argument('--perturb', action='append', metavar='NODE.A[,NODE.B...]=P%',
                        help='Monte Carlo: each parameter uniform in ±P %% of its scenario '
                        'value, e.g. --perturb plant.gamma1,plant.k=20%%')
    parser.add_argument('--samples', type=int, help='Monte Carlo draws')
    parser.add_argument('--seed', type=int, default=0, help='seed of the draws (default 0): '
                        'draw j depends only on (seed, j)')
    parser.add_argument('--set', action='append', metavar='NODE.PARAM=VALUE',
                        help='override a parameter in every case, as in mems run')
    parser.add_argument('--duration', type=float, help='simulated time of each case')
    parser.add_argument('--bound', action='append', metavar='METRIC=LIMIT',
                        help='a case meets it when METRIC <= LIMIT, e.g. '
                        '--bound rms_tracking_error.x1=0.02 (repeatable)')
    parser.add_argument('--out', help='output folder (default runs/sweep-<scenario>-<time>)')
    parser.add_argument('--engine', choices=ENGINES,
                        help='where the cases run (default process: a process pool; serial '
                        'with --ros)')
    parser.add_argument('--workers', type=int, help='worker processes (default: every core)')
    parser.add_argument('--scheduler', metavar='ADDRESS', help='a dask.distributed scheduler '
                        '(e.g. tcp://host:8786); implies --engine dask')
    parser.add_argument('--ros', action='store_true', help='run each case through the '
                        'topics (one process, one case at a time) instead of offline')
    parser.add_argument('--no-figures', action='store_true', help='the table only')
    return parser


def cmd_sweep(args, argv=None):
    """Run the sweep of the parsed `args` (`argv`: the command line); 0, or 130 on Ctrl-C."""
    if args.scheduler and args.engine not in (None, 'dask'):
        raise ValueError(f'--scheduler runs on Dask, not --engine {args.engine}')
    engine = 'dask' if args.scheduler else args.engine or ('serial' if args.ros else 'process')
    if args.workers is not None and args.workers < 1:
        raise ValueError(f'--workers must be >= 1, got {args.workers}')
    if args.ros and engine != 'serial':
        raise ValueError('--ros runs the cases one by one in this process (their topics '
                         'share one ROS domain): use --engine serial')
    if args.duration is not None and not args.duration > 0:
        raise ValueError(f'--duration must be > 0, got {args.duration}')
    from mems_control.tools.sweep.driver import Progress, run_sweep
    from mems_control.tools.sweep.spec import build_sweep
    sweep = build_sweep(args.scenario, args.grid, args.perturb, args.samples, args.seed,
                        args.set, args.duration, args.bound)
    name = os.path.splitext(os.path.basename(args.scenario))[0]
    out = args.out or os.path.join('runs', f'sweep-{name}-{time.strftime("%Y%m%d-%H%M%S")}')
    progress = Progress(len(sweep.cases))
    command = 'mems ' + shlex.join(argv if argv is not None else sys.argv[1:])
    try:
        rows, summary, interrupted = run_sweep(
            sweep, out, engine, args.workers, args.scheduler, ros=args.ros, progress=progress,
            figures=not args.no_figures, command=command, scenario=name)
    finally:
        progress.close()
    from mems_control.tools.sweep.table import key_metrics, summary_lines
    print('\n'.join(summary_lines(summary, key_metrics(summary))))
    print(f'table: {os.path.join(out, "sweep.csv")} (.json, .md)')
    if interrupted:
        print(f'interrupted: {len(rows)} of {len(sweep.cases)} cases written',
              file=sys.stderr)
        return 130
    return 0
