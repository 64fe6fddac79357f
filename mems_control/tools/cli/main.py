"""The `mems` command line.

Subcommands: `mems run SCENARIO`, `report`, `replay`, `compare`, `bench`, `sweep`,
`scenarios`. `mems` alone prints this help (exit 0); `mems --version` the version.

Exit status: 0 done; 1 a run whose values are not finite, whose result may be wrong
(infeasible ticks, rejected inputs: said on stderr), or that failed (another publisher on its
topics, its wall-time limit); 2 refused arguments or configuration (one line on stderr,
`mems: error: ...`); 128 + the signal's number after SIGINT (130, Ctrl-C) or SIGTERM.
"""
import argparse
import os
import sys

os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')


def build_parser():
    from mems_control.ros.runtime import EXECUTORS
    import mems_control
    parser = argparse.ArgumentParser(
        prog='mems', description='MEMS control over ROS 2',
        epilog='`mems` alone prints this help. Exit status: 0 done, 1 a run not finite, '
        'doubtful (infeasible ticks, rejected inputs) or failed, 2 refused arguments, 130 '
        'interrupted (Ctrl-C).')
    parser.add_argument('--version', action='version',
                        version=f'mems {mems_control.__version__}')
    sub = parser.add_subparsers(dest='command', required=True)
    run = sub.add_parser('run', help='closed-loop run of a scenario with metrics')
    run.add_argument('scenario', help='a scenario name in config/ (e.g. vdp_duffing) or a YAML')
    run.add_argument('--out', help='run folder (default runs/<scenario>-<time>)')
    run.add_argument('--realtime', action='store_true', help='wall-clock timing (default '
                     'lockstep)')
    run.add_argument('--duration', type=float, help='simulated time units to run')
    run.add_argument('--executor', choices=EXECUTORS, default='events',
                     help="rclpy executor of the nodes: 'events' (EventsExecutor, the fast "
                     "one; default) or 'single' (SingleThreadedExecutor)")
    run.add_argument('--domain', type=int, metavar='N',
                     help='ROS domain id of the run, where `ros2 topic ...` can see it '
                     '(default: a free private domain of this host, which no other run and '
                     'no other host sees)')
    run.add_argument('--set', action='append', metavar='NODE.PARAM=VALUE',
                     help="override a parameter (VALUE in YAML; NODE '*' for every node), "
                     "e.g. --set controller.rho=8 --set '*.input_mode=carrier'")
    run.add_argument('--no-record', action='store_true', help='no rosbag2 bag (and no '
                     'figures) in the run folder')
    run.add_argument('--storage', choices=('mcap', 'sqlite3'), default='mcap',
                     help='storage of the recorded bag (default mcap)')
    run.add_argument('--offline', action='store_true', help='the same loop without ROS '
                     '(no nodes, no topics, no bag): metrics.json only, at the speed of the '
                     'numerics (lockstep only)')
    sub.add_parser('scenarios', help='list the scenarios in config/ with their description')
    _add_bag_commands(sub)
    from mems_control.tools.bench.cli import add_arguments as add_bench_arguments
    add_bench_arguments(sub.add_parser('bench', help='benchmark table (Riccati, ticks, '
                                       'lockstep and realtime loops) beside the baselines'))
    from mems_control.tools.sweep.cli import add_arguments as add_sweep_arguments
    add_sweep_arguments(sub.add_parser('sweep', help='a scenario over a grid or a Monte '
                                       'Carlo of its parameters: table, summary, figures'))
    return parser


def _add_bag_commands(sub):
    """`mems report`, `mems replay`, `mems compare`: the recorded runs (rosbag2 bags)."""
    ns_help = 'namespace of the device in the bag (default: the only one)'
    rep = sub.add_parser('report', help='metrics and figures of a recorded run')
    rep.add_argument('path', metavar='RUN_OR_BAG', help='a run folder, a rosbag2 directory '
                     '(mems or ros2 bag record) or an .mcap/.db3 file')
    rep.add_argument('--out', help='output folder (default: the run folder, else <bag>_report)')
    rep.add_argument('--namespace', help=ns_help)
    rpl = sub.add_parser('replay', help='an estimator offline over a recorded run, scored on '
                         'its true_state')
    rpl.add_argument('bag', metavar='BAG', help='a run folder or a rosbag2 bag')
    rpl.add_argument('--set', action='append', metavar='estimator.PARAM=VALUE',
                     help='override an estimator parameter (VALUE in YAML), e.g. '
                     '--set estimator.theta=0')
    rpl.add_argument('--method', help='estimation method (hinf_kf, ekf, ...)')
    rpl.add_argument('--params', metavar='FILE', help='parameter YAML (default: the run\'s '
                     'params.yaml, else config/<model>.yaml)')
    rpl.add_argument('--namespace', help=ns_help)
    rpl.add_argument('--out', help='folder for the replay figure')
    rpl.add_argument('--json', metavar='FILE', help='write the scores as JSON')
    cmp_ = sub.add_parser('compare', help='several recorded runs side by side')
    cmp_.add_argument('runs', nargs='+', metavar='RUN', help='run folders or bags')
    cmp_.add_argument('--out', help='output folder (default runs/compare-<time>)')
    cmp_.add_argument('--label', action='append', help='a column label per run, in order')
    cmp_.add_argument('--namespace', help=ns_help)


def main(argv=None):
    """Run `mems` with `argv` (default: the command line); return the exit status."""
    argv = sys.argv[1:] if argv is None else list(argv)
    try:
        try:
            code = _main(argv)
        finally:
            sys.stdout.flush()
    except BrokenPipeError:     # `mems scenarios | head -1`: the reader has what it wanted
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 0
    except KeyboardInterrupt:
        print('mems: interrupted', file=sys.stderr)
        return 130
    return code


def _error(exc):
    text = ' '.join(str(exc).split('\n')) or type(exc).__name__
    print(f'mems: error: {text}', file=sys.stderr)


def _main(argv):
    parser = build_parser()
    if not argv:
        parser.print_help()
        return 0
    args = parser.parse_args(argv)
    from mems_control.config.schema import ConfigError
    try:
        return _dispatch(args, argv)
    except BrokenPipeError:
        raise
    except (ConfigError, ValueError, OSError) as exc:
        _error(exc)
        return 2
    except RuntimeError as exc:
        _error(exc)
        return 1


def _dispatch(args, argv):
    if args.command == 'run':
        from mems_control.tools.cli.run import cmd_run
        return cmd_run(args)
    if args.command in ('report', 'replay', 'compare'):
        if args.command == 'replay':      # builds an estimator: its kernels
            from mems_control.tools.kernel_cache import announce_compilation
            announce_compilation()
        import importlib
        module = importlib.import_module(f'mems_control.tools.cli.{args.command}')
        return getattr(module, f'cmd_{args.command}')(args)
    if args.command == 'sweep':
        from mems_control.tools.sweep.cli import cmd_sweep
        return cmd_sweep(args, argv)
    if args.command == 'bench':
        from mems_control.tools.bench.cli import cmd_bench
        return cmd_bench(args)
    if args.command == 'scenarios':
        from mems_control.tools.cli.scenarios import cmd_scenarios
        return cmd_scenarios(args)
    return 1


if __name__ == '__main__':
    sys.exit(main())
