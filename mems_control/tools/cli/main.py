"""The `mems` command line.

Subcommands: `mems run SCENARIO`, `report`, `replay`, `compare`, `bench`, `sweep`,
`scenarios`.
"""
import argparse
import os
import sys

os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')


def build_parser():
    from mems_control.ros.runtime import EXECUTORS
    parser = argparse.ArgumentParser(prog='mems', description='MEMS control over ROS 2')
    sub = parser.add_subparsers(dest='command', required=True)
    run = sub.add_parser('run', help='closed-loop run of a scenario with metrics')
    run.add_argument('scenario', help='a scenario name in config/ (e.g. vdp_duffing) or a YAML')
    run.add_argument('--out', help='run folder (default runs/<scenario>-<time>)')
    run.add_argument('--realtime', action='store_true', help='wall-clock timing (default '
                     'lockstep)')
    run.add_argument('--duration', type=float, help='simulated time units to run')
    run.add_argument('--executor', choices=EXECUTORS, default='events')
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
    sub.add_parser('scenarios', help='list the scenarios in config/')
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
    args = build_parser().parse_args(argv)
    try:
        if args.command == 'run':
            from mems_control.tools.cli.run import cmd_run
            return cmd_run(args)
        if args.command in ('report', 'replay', 'compare'):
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
            from mems_control.config.files import config_dir, scenario_names
            print(f'{config_dir()}:')
            for name in scenario_names():
                print(f'  {name}')
            return 0
    except (ValueError, RuntimeError, FileNotFoundError) as exc:
        print(f'error: {exc}', file=sys.stderr)
        return 2
    return 1


if __name__ == '__main__':
    sys.exit(main())
