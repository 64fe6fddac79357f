"""`mems run SCENARIO`: plant, estimator and controller nodes in one process on one executor.

The nodes talk over their topics exactly as separate processes would; the run folder gets the
merged parameters (`params.yaml`, usable with `--params-file`) and `metrics.json`.
"""
import json
import os
import sys
import time

import yaml

from mems_control.config_files import load_scenario
from mems_control.metrics import run_metrics
from mems_control.nodes.runtime import StopFlag, make_executor


def prepare_params(scenario, duration=None, realtime=False):
    params = load_scenario(scenario)
    for node in ('plant', 'estimator', 'controller'):
        if node not in params:
            raise ValueError(f'scenario {scenario!r} has no {node!r} section')
    plant = params['plant']['ros__parameters']
    if duration is not None:
        plant['duration'] = float(duration)
    if realtime:
        plant['mode'] = 'realtime'
    if not plant.get('duration'):
        raise ValueError('a run needs a finite duration: set plant duration or --duration')
    plant['autostart'] = False
    return params


class Progress:
    """A one-line progress bar on a terminal; silent otherwise."""

    def __init__(self, total, stream=sys.stderr):
        self.total, self.stream = total, stream
        self.enabled = stream.isatty() and total > 0
        self.last = -1

    def update(self, done):
        if not self.enabled:
            return
        pct = int(100 * min(done / self.total, 1.0))
        if pct != self.last:
            self.last = pct
            bar = '#' * (pct // 4)
            self.stream.write(f'\r[{bar:<25}] {pct:3d}%')
            self.stream.flush()

    def close(self):
        if self.enabled:
            self.stream.write('\n')


def run_closed_loop(params, out_dir=None, executor='events', timeout=None, quiet=False):
    """Run the loop of a merged parameter dict; returns (metrics, collector arrays)."""
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    from mems_control.nodes.collector import RunCollector
    from mems_control.nodes.controller_node import ControllerNode
    from mems_control.nodes.estimator_node import EstimatorNode
    from mems_sim.plant_node import PlantNode

    if out_dir:
        os.makedirs(out_dir, exist_ok=True)
        params_path = os.path.join(out_dir, 'params.yaml')
    else:
        import tempfile
        fd, params_path = tempfile.mkstemp(suffix='.yaml')
        os.close(fd)
    with open(params_path, 'w', encoding='utf-8') as fh:
        yaml.safe_dump(params, fh, sort_keys=False)
    context = rclpy.context.Context()
    rclpy.init(args=['--ros-args', '--params-file', params_path], context=context,
               signal_handler_options=SignalHandlerOptions.NO)
    nodes = []
    stop = StopFlag()
    if not quiet:
        stop.install()
    try:
        plant = PlantNode(context=context)
        estimator = EstimatorNode(context=context)
        controller = ControllerNode(context=context)
        collector = RunCollector(plant.sim.model.state_names, context=context,
                                 reliable=plant.params.values['reliable'])
        nodes = [plant, estimator, controller, collector]
        ex = make_executor(executor, context)
        for nd in nodes:
            ex.add_node(nd)
        duration = plant.params.values['duration']
        wall_limit = timeout or max(60.0, 20.0 * duration)
        t_start = time.monotonic()
        while not _connected(plant, estimator, controller, collector):
            ex.spin_once(timeout_sec=0.01)
            if time.monotonic() - t_start > 30.0:
                raise RuntimeError('the loop topics did not connect within 30 s')
        plant.start()
        progress = Progress(duration) if not quiet else Progress(0)
        t_loop = time.monotonic()
        while not plant.finished and not stop.set:
            ex.spin_once(timeout_sec=0.05)
            progress.update(plant.sim.t)
            if time.monotonic() - t_start > wall_limit:
                raise RuntimeError(f'run exceeded {wall_limit:.0f} s of wall time')
        wall = time.monotonic() - t_loop
        # let the last messages in flight arrive
        for _ in range(20):
            ex.spin_once(timeout_sec=0.005)
        progress.close()
        data = collector.arrays()
        ctrl = controller.ctrl
        rejected = (plant.rejections.total + estimator.rejections.total
                    + controller.rejections.total)
        metrics = run_metrics(
            plant.sim.model.state_names, data['t'], data['x'], data['x_hat'], data['x_d'],
            data['u'], infeasible_ticks=ctrl.infeasible_ticks, rejected_inputs=rejected,
            contact=plant.finish_reason == 'contact',
            extra={'stop_reason': 'interrupted' if stop.set else plant.finish_reason,
                   'command_misses': plant.misses,
                   'missing_commands': estimator.missing_commands,
                   'estimator_diagnostics': _jsonable(estimator.est.diagnostics()),
                   'controller_diagnostics': _jsonable(ctrl.diagnostics()),
                   'wall_time_s': wall,
                   'steps_per_second': data['t'].size / wall if wall > 0 else None,
                   'mode': plant.params.values['mode']})
    finally:
        for nd in nodes:
            nd.destroy_node()
        if context.ok():
            rclpy.shutdown(context=context)
        if not out_dir:
            os.unlink(params_path)
    if out_dir:
        with open(os.path.join(out_dir, 'metrics.json'), 'w', encoding='utf-8') as fh:
            json.dump(metrics, fh, indent=2)
    return metrics, data


def _connected(plant, estimator, controller, collector):
    return (plant.pub_meas.get_subscription_count() >= 1
            and controller.pub_cmd.get_subscription_count() >= 3
            and estimator.pub_est.get_subscription_count() >= 2
            and controller.pub_sp.get_subscription_count() >= 1
            and plant.pub_true.get_subscription_count() >= 1)


def _jsonable(d):
    out = {}
    for k, v in d.items():
        if hasattr(v, 'item'):
            v = v.item()
        out[k] = v if isinstance(v, (int, float, str, bool)) or v is None else str(v)
    return out


def format_summary(metrics, out_dir=None):
    names = list(metrics['rms_tracking_error'])
    lines = ['', f'{"state":<8}{"RMS tracking":>14}{"RMS estimation":>16}']
    for nm in names:
        lines.append(f'{nm:<8}{metrics["rms_tracking_error"][nm]:>14.5f}'
                     f'{metrics["rms_estimation_error"][nm]:>16.5f}')
    lines += ['',
              f'ticks {metrics["ticks"]}  max |V| {metrics["max_abs_voltage"]:.4g}  '
              f'infeasible ticks {metrics["infeasible_ticks"]}  rejected inputs '
              f'{metrics["rejected_inputs"]}  contact {metrics["contact"]}',
              f'stop: {metrics["stop_reason"]}  mode: {metrics["mode"]}  '
              f'{metrics["steps_per_second"] or 0:.0f} steps/s']
    if out_dir:
        lines.append(f'run folder: {out_dir}')
    return '\n'.join(lines)


def cmd_run(args):
    params = prepare_params(args.scenario, args.duration, args.realtime)
    name = os.path.splitext(os.path.basename(args.scenario))[0]
    out = args.out or os.path.join('runs', f'{name}-{time.strftime("%Y%m%d-%H%M%S")}')
    metrics, _ = run_closed_loop(params, out, executor=args.executor)
    print(format_summary(metrics, out))
    return 0 if metrics['finite'] else 1
