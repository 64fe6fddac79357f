"""A closed-loop run of a scenario: its parameters, the loop in one process, the run folder.

`LoopSession` brings plant, estimator, controller and a collector up in one process on one
executor; the nodes talk over their topics exactly as separate processes would.
`run_closed_loop` runs it to its end and writes the run folder: the merged parameters
(`params.yaml`, usable with `--params-file`), `metrics.json` and (when recording) the rosbag2
bag `bag/` of a `recorder` node in the same loop, with the report drawn from it.
`run_offline_to` writes the same folder (without bag) for the loop run without ROS.
rclpy is imported only when a session is built.
"""
import json
import os
import sys
import tempfile
import time

import yaml

from mems_control.config.files import load_scenario, set_parameter
from mems_control.loop.metrics import json_values, run_metrics, staircase_of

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
            set_parameter(params, nd, name, value)


def prepare_params(scenario, duration=None, realtime=False, overrides=()):
    """Return the merged parameters of a run of `scenario`: overrides, duration, timing mode."""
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
        from mems_control.ros.runtime import make_executor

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
            if bag_path:      # the `recorder` node: every loop topic into a bag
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
        """Spin until the plant has finished (or `stop.set`).

        RuntimeError after `wall_limit` seconds. The executor dispatches in its own loop
        (`spin_until_future_complete`), no Python call per event as in `spin_until`; the plant's
        `finished_future` ends it, and a timer every `period` s calls `on_progress` and checks
        `stop` and the wall limit (the EventsExecutor does not return at its timeout while events
        keep coming).
        """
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
        """Publish a last /diagnostics from each loop node, then close the bag.

        A no-op when the run is not recorded.
        """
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
        """Dispatch what is still queued (a few short spins)."""
        for _ in range(20):
            self.executor.spin_once(timeout_sec=0.005)

    def metrics(self, wall=None, interrupted=False):
        """(run_metrics of what the collector received, its arrays)."""
        data = self.collector.arrays()
        plant, estimator, ctrl = self.plant, self.estimator, self.controller.ctrl
        rejected = (plant.rejections.total + estimator.rejections.total
                    + self.controller.rejections.total)
        metrics = run_metrics(
            plant.sim.model.state_names, data['t'], data['x'], data['x_hat'], data['x_d'],
            data['u'], infeasible_ticks=getattr(ctrl, 'infeasible_ticks', 0),
            rejected_inputs=rejected,
            contact=plant.finish_reason == 'contact',
            measured=plant.sim.measured, staircase=staircase_of(ctrl),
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
                    record=True, figures=True, storage='mcap', progress=None):
    """Run the loop of a merged parameter dict to its end; returns (metrics, arrays).

    With `out_dir` and `record`, the folder also gets the rosbag2 bag `bag/` of every loop
    topic and (`figures`) the report drawn from it (`mems report`). Unless `quiet`, SIGINT and
    SIGTERM end the run early; `progress(t)` is called with the plant's time as it runs.
    """
    from mems_control.ros.runtime import StopFlag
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
            t0 = time.monotonic()
            session.run_until_finished(
                timeout or max(60.0, 20.0 * duration), stop,
                progress and (lambda: progress(session.plant.sim.t)))
            wall = time.monotonic() - t0
            session.drain()
            session.finish_recording()
            metrics, data = session.metrics(wall, interrupted=stop.set)
    finally:
        if not out_dir:
            os.unlink(params_path)
    if out_dir:
        _write_json(os.path.join(out_dir, 'metrics.json'), metrics)
    if bag_path and figures:
        from mems_control.tools.report import write_report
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


def run_offline_to(params, out_dir):
    """Run the loop without ROS (`offline.run_offline`); returns (metrics, arrays).

    params.yaml and metrics.json are written in `out_dir`.
    """
    from mems_control.tools.offline import run_offline
    metrics, data = run_offline(params)
    os.makedirs(out_dir, exist_ok=True)
    with open(os.path.join(out_dir, 'params.yaml'), 'w', encoding='utf-8') as fh:
        yaml.safe_dump(params, fh, sort_keys=False)
    _write_json(os.path.join(out_dir, 'metrics.json'), metrics)
    return metrics, data


def _write_json(path, data):
    with open(path, 'w', encoding='utf-8') as fh:
        json.dump(data, fh, indent=2)
