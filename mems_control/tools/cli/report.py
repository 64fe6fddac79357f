"""`mems report RUN_OR_BAG`: metrics and figures of a recorded run.

RUN_OR_BAG is a `mems run` folder, a rosbag2 directory (ours, or one of `ros2 bag record` of
the loop topics) or an .mcap/.db3 file. The metrics are `mems_control.loop.metrics.run_metrics` on
the arrays of `mems_control.tools.bag_io.read_run` (rows on the stamps that have a command, as the
live collector), written to `bag_metrics.json`; the figures (`mems_control.tools.report`) as PNGs.
Output goes to --out, else to the run folder around the bag, else beside the bag.
"""
import json
import os

BAG_METRICS = 'bag_metrics.json'


def default_out_dir(bag_path):
    """The run folder (the bag's parent when it holds params.yaml), else `<bag>_report`."""
    bag = os.path.abspath(str(bag_path))
    parent = os.path.dirname(bag)
    if os.path.isfile(os.path.join(parent, 'params.yaml')):
        return parent
    return (os.path.splitext(bag)[0] if os.path.isfile(bag) else bag.rstrip('/')) + '_report'


def write_report(source, out_dir=None, namespace=None):
    """Read the run of `source`, write bag_metrics.json and the PNGs; (metrics, paths)."""
    from mems_control.tools.bag_io import bag_metrics, find_bag, read_run
    from mems_control.tools.report import build_figures, save_figures
    bag = find_bag(source)
    run = read_run(bag, namespace)
    metrics = bag_metrics(run)
    out = out_dir or default_out_dir(bag)
    os.makedirs(out, exist_ok=True)
    path = os.path.join(out, BAG_METRICS)
    with open(path, 'w', encoding='utf-8') as fh:
        json.dump(metrics, fh, indent=2)
    figures = build_figures(run)
    paths = [path] + save_figures(figures, out)
    return metrics, paths


def format_metrics(metrics):
    names = list(metrics['rms_tracking_error'])
    lines = ['', f'{"state":<8}{"RMS tracking":>14}{"RMS estimation":>16}']
    for nm in names:
        lines.append(f'{nm:<8}{metrics["rms_tracking_error"][nm]:>14.5f}'
                     f'{metrics["rms_estimation_error"][nm]:>16.5f}')
    lines += ['', f'ticks {metrics["ticks"]}  max |V| {metrics["max_abs_voltage"]:.4g}  '
              f'infeasible ticks {metrics["infeasible_ticks"]}  rejected inputs '
              f'{metrics["rejected_inputs"]}  contact {metrics["contact"]}  '
              f'stop: {metrics.get("stop_reason")}']
    return '\n'.join(lines)


def cmd_report(args):
    metrics, paths = write_report(args.path, args.out, args.namespace)
    print(format_metrics(metrics))
    print(f'source: {metrics["source"]} (namespace {metrics["namespace"]})')
    for p in paths:
        print(f'  {p}')
    return 0 if metrics['finite'] else 1
