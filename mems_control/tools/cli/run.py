"""`mems run SCENARIO`: plant, estimator and controller nodes in one process on one executor.

The nodes talk over their topics exactly as separate processes would; the run folder gets the
merged parameters (`params.yaml`, usable with `--params-file`) and `metrics.json`, and (unless
--no-record) the rosbag2 bag `bag/` written by a `recorder` node in the same loop and the
figures and `bag_metrics.json` of `mems report` drawn from it.
"""
import json
import os
import sys
import time

import yaml

from mems_control.config.files import load_scenario
from mems_control.loop.metrics import json_values, run_metrics
from mems_control.ros.runtime import StopFlag, make_executor


NODES = ('plant', 'estimator', 'controller')
BAG_DIR = 'bag'       # the run folder's rosbag2 bag


def apply_overrides(params, assignments):
    """Apply `NODE.PARAM=VALUE` strings (VALUE in YAML; NODE `*` sets it in every node)."""
    for item in assignments or ():
        key, sep, text = item.partition('=')
        node, dot, name = key.partition('.')
        if not (sep and dot and name):
            raise ValueError(f'--set expects NODE.PARAM=VALUE, got {item!r}')
        try:
            value = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            raise ValueError(f'--set {key}: malformed value {text!r}: {exc}') from None
        targets = NODES if node == '*' else (node,)
        for nd in targets:
            if nd not in params:
                raise ValueError(f'--set {item!r}: no node section {nd!r}')
            section = params[nd]['ros__parameters']
            *path, leaf = name.split('.')
            for part in path:
                section = section.setdefault(part, {})
            section[leaf] = value


def prepare_params(scenario, duration=None, realtime=False, overrides=()):
    params = load_scenario(scenario)
    for node in NODES:
        if node not in params:
            raise ValueError(f'scenario {scenario!r} has no {node!r} section')
    apply_overrides(params, overrides)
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


class LoopSession:
    """Plant, estimator, controller and a collector in one process on one executor.

    `with LoopSession(params) as s: s.start(); s.run_until_finished(wall_limit)`; tests
    drive it step by step with `spin_until` (and call the parameter services in between).
    """

    def __init__(self, params, params_path, executor='events', extra_nodes=(), bag_path=None,
                 storage='mcap'):
        import rclpy
        from rclpy.signals import SignalHandlerOptions

        from mems_control.ros.collector import RunCollector
        from mems_control.ros.controller_node import ControllerNode
        from mems_control.ros.estimator_node import EstimatorNode
        from mems_control.ros.plant_node import PlantNode

        with open(params_path, 'w', encoding='utf-8') as fh:
            yaml.safe_dump(params, fh, sort_keys=False)
        self.context = rclpy.context.Context()
        rclpy.init(args=['--ros-args', '--params-file', params_path], context=self.context,
                   signal_handler_options=SignalHandlerOptions.NO)
        self.nodes = []
        try:
            self.plant = PlantNode(context=self.context)
            self.estimator = EstimatorNode(context=self.context)
            self.controller = ControllerNode(context=self.context)
            self.collector = RunCollector(self.plant.sim.model.state_names,
                                          estimate_names=self.estimator.state_names,
                                          context=self.context,
                                          reliable=self.plant.params.values['reliable'])
            self.nodes = [self.plant, self.estimator, self.controller, self.collector]
            self.recorder = None
            if bag_path:      # the `recorder` node: every §5 topic into a rosbag2 bag
                from rclpy.parameter import Parameter

                from mems_control.ros.recorder_node import RecorderNode
                self.recorder = RecorderNode(context=self.context, parameter_overrides=[
                    Parameter('output', value=bag_path), Parameter('storage', value=storage),
                    Parameter('reliable', value=self.plant.params.values['reliable'])])
                self.nodes.append(self.recorder)
            self.executor = make_executor(executor, self.context)
            for nd in self.nodes + [f(self.context) for f in extra_nodes]:
                self.executor.add_node(nd)
        except BaseException:
            self.close()
            raise

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def close(self):
        import rclpy
        for nd in self.nodes:
            nd.destroy_node()
        self.nodes = []
        if self.context.ok():
            rclpy.shutdown(context=self.context)

    def spin_until(self, done, wall_limit):
        """Spin event by event until `done()`; RuntimeError after `wall_limit` seconds."""
        t0 = time.monotonic()
        while not done():
            self.executor.spin_once(timeout_sec=0.05)
            if time.monotonic() - t0 > wall_limit:
                raise RuntimeError(f'run exceeded {wall_limit:.0f} s of wall time')

    def run_until_finished(self, wall_limit, stop=None, on_progress=None, period=0.1):
        """Spin until the plant has finished (or `stop.set`); RuntimeError after `wall_limit`
        seconds. The executor dispatches in its own loop (`spin_until_future_complete`), no
        Python call per event as in `spin_until`; the plant's `finished_future` ends it, and a
        timer every `period` s calls `on_progress` and checks `stop` and the wall limit (the
        EventsExecutor does not return at its timeout while events keep coming)."""
        from rclpy.task import Future
        done = Future()
        t0 = time.monotonic()
        over = []

        def watch():
            if on_progress:
                on_progress()
            if time.monotonic() - t0 > wall_limit:
                over.append(True)
            if (over or (stop is not None and stop.set)) and not done.done():
                done.set_result(True)
        self.plant.finished_future.add_done_callback(
            lambda _: done.done() or done.set_result(True))
        timer = self.collector.create_timer(period, watch)
        try:
            while not done.done():
                self.executor.spin_until_future_complete(done, timeout_sec=period)
        finally:
            self.collector.destroy_timer(timer)
        if over:
            raise RuntimeError(f'run exceeded {wall_limit:.0f} s of wall time')

    def start(self):
        """Wait for every loop topic to connect, then let the plant publish sample 0."""
        rec = self.recorder
        self.spin_until(lambda: _connected(self.plant, self.estimator, self.controller,
                                           self.collector, extra=1 if rec else 0)
                        and (rec is None or rec.connected({'/diagnostics': 3})), 30.0)
        self.plant.start()

    def finish_recording(self):
        """A last /diagnostics from each loop node, then the bag is closed (no-op unrecorded)."""
        rec = self.recorder
        if rec is None or rec.writer is None:
            return
        loop = (self.plant, self.estimator, self.controller)
        for nd in loop:       # the run is over: no periodic message may miss the bag's close
            for timer in list(nd.timers):
                timer.cancel()
        self.drain()
        before = rec.counts()['/diagnostics']
        for nd in loop:
            nd.publish_diagnostics()
        self.spin_until(lambda: rec.counts()['/diagnostics'] >= before + 3, 10.0)
        self.drain()
        rec.close()

    def drain(self):
        for _ in range(20):
            self.executor.spin_once(timeout_sec=0.005)

    def metrics(self, wall=None, interrupted=False):
        data = self.collector.arrays()
        plant, estimator, ctrl = self.plant, self.estimator, self.controller.ctrl
        rejected = (plant.rejections.total + estimator.rejections.total
                    + self.controller.rejections.total)
        metrics = run_metrics(
            plant.sim.model.state_names, data['t'], data['x'], data['x_hat'], data['x_d'],
            data['u'], infeasible_ticks=getattr(ctrl, 'infeasible_ticks', 0),
            rejected_inputs=rejected,
            contact=plant.finish_reason == 'contact',
            extra={'stop_reason': 'interrupted' if interrupted else plant.finish_reason,
                   'command_misses': plant.misses,
                   'missing_commands': estimator.missing_commands,
                   'estimator_diagnostics': json_values(estimator.est.diagnostics()),
                   'controller_diagnostics': json_values(ctrl.diagnostics()),
                   'wall_time_s': wall,
                   'steps_per_second': data['t'].size / wall if wall else None,
                   'mode': plant.params.values['mode']})
        return metrics, data


def run_closed_loop(params, out_dir=None, executor='events', timeout=None, quiet=False,
                    record=True, figures=True, storage='mcap'):
    """Run the loop of a merged parameter dict to its end; returns (metrics, arrays).

    With `out_dir` and `record`, the folder also gets the rosbag2 bag `bag/` of every §5
    topic and (`figures`) the report figures drawn from it (`mems report`)."""
    import tempfile
    bag_path = None
    if out_dir:
        os.makedirs(out_dir, exist_ok=True)
        params_path = os.path.join(out_dir, 'params.yaml')
        if record:
            bag_path = os.path.join(out_dir, BAG_DIR)
            if os.path.exists(bag_path):
                raise ValueError(f'{out_dir} holds a recorded run already ({bag_path}): '
                                 'choose another --out')
    else:
        fd, params_path = tempfile.mkstemp(suffix='.yaml')
        os.close(fd)
    stop = StopFlag()
    if not quiet:
        stop.install()
    try:
        with LoopSession(params, params_path, executor, bag_path=bag_path,
                         storage=storage) as session:
            session.start()
            duration = session.plant.params.values['duration']
            progress = Progress(0 if quiet else duration)
            t0 = time.monotonic()
            session.run_until_finished(timeout or max(60.0, 20.0 * duration), stop,
                                       lambda: progress.update(session.plant.sim.t))
            wall = time.monotonic() - t0
            session.drain()
            progress.close()
            session.finish_recording()
            metrics, data = session.metrics(wall, interrupted=stop.set)
    finally:
        if not out_dir:
            os.unlink(params_path)
    if out_dir:
        with open(os.path.join(out_dir, 'metrics.json'), 'w', encoding='utf-8') as fh:
            json.dump(metrics, fh, indent=2)
    if bag_path and figures:
        from mems_control.tools.cli.report import write_report
        try:
            write_report(bag_path, out_dir)
        except (ValueError, OSError) as exc:
            print(f'warning: no report figures: {exc}', file=sys.stderr)
    return metrics, data


def _connected(plant, estimator, controller, collector, extra=0):
    """Every loop topic matched; `extra` more subscribers on each (the recorder)."""
    return (plant.pub_meas.get_subscription_count() >= 1 + extra
            and controller.pub_cmd.get_subscription_count() >= 3 + extra
            and estimator.pub_est.get_subscription_count() >= 2 + extra
            and controller.pub_sp.get_subscription_count() >= 1 + extra
            and plant.pub_true.get_subscription_count() >= 1 + extra
            and (not extra or plant.pub_clock.get_subscription_count() >= extra))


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


def run_offline_to(params, out_dir):
    """`mems run --offline`: `offline.run_offline`, with params.yaml and metrics.json in
    `out_dir`."""
    from mems_control.tools.offline import run_offline
    metrics, data = run_offline(params)
    os.makedirs(out_dir, exist_ok=True)
    with open(os.path.join(out_dir, 'params.yaml'), 'w', encoding='utf-8') as fh:
        yaml.safe_dump(params, fh, sort_keys=False)
    with open(os.path.join(out_dir, 'metrics.json'), 'w', encoding='utf-8') as fh:
        json.dump(metrics, fh, indent=2)
    return metrics, data


def cmd_run(args):
    if getattr(args, 'offline', False) and args.realtime:
        raise ValueError('--offline runs in lockstep: it cannot be --realtime')
    params = prepare_params(args.scenario, args.duration, args.realtime, args.set)
    name = os.path.splitext(os.path.basename(args.scenario))[0]
    out = args.out or os.path.join('runs', f'{name}-{time.strftime("%Y%m%d-%H%M%S")}')
    if getattr(args, 'offline', False):
        metrics, _ = run_offline_to(params, out)
        print(format_summary(metrics, out))
        return 0 if metrics['finite'] else 1
    metrics, _ = run_closed_loop(params, out, executor=args.executor,
                                 record=not getattr(args, 'no_record', False),
                                 storage=getattr(args, 'storage', None) or 'mcap')
    print(format_summary(metrics, out))
    return 0 if metrics['finite'] else 1
