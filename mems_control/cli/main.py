"""The `mems` command line: `mems run SCENARIO`, `mems scenarios`."""
import argparse
import os
import sys

os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')


def build_parser():
    from mems_control.nodes.runtime import EXECUTORS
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
    sub.add_parser('scenarios', help='list the scenarios in config/')
    return parser


def main(argv=None):
    args = build_parser().parse_args(argv)
    try:
        if args.command == 'run':
            from mems_control.cli.run import cmd_run
            return cmd_run(args)
        if args.command == 'scenarios':
            from mems_control.config_files import config_dir, scenario_names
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
