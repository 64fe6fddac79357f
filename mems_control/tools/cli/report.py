"""`mems report RUN_OR_BAG`: metrics and figures of a recorded run.

RUN_OR_BAG is a `mems run` folder, a rosbag2 directory (ours, or one of `ros2 bag record` of
the loop topics) or an .mcap/.db3 file. The metrics are `run_metrics` on the arrays of
`bag_io.read_run` (rows on the stamps that have a command, as the live collector), written to
`bag_metrics.json`; the figures as PNGs (`mems_control.tools.report.write_report`). Output
goes to --out, else to the run folder around the bag, else beside the bag.
"""
import sys

from mems_control.tools.report import write_report
from mems_control.tools.summary import format_summary


def format_metrics(metrics):
    """Format the metrics of a recorded run as a small table."""
    return format_summary(metrics)


def cmd_report(args):
    """`mems report`: 0 when the run's values are finite (a truncated bag: with warnings)."""
    metrics, paths = write_report(args.path, args.out, args.namespace)
    for warning in metrics.get('warnings', ()):     # a truncated bag: what is missing
        print(f'warning: {warning}', file=sys.stderr)
    print(format_metrics(metrics))
    print(f'source: {metrics["source"]} (namespace {metrics["namespace"]})')
    for p in paths:
        print(f'  {p}')
    return 0 if metrics['finite'] else 1
