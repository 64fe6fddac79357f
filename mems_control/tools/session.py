"""A closed-loop run of a scenario: its parameters, the loop in one process, the run folder.

`LoopSession` brings plant, estimator, controller and a collector up in one process on one
executor; the nodes talk over their topics exactly as separate processes would.
`run_closed_loop` runs it to its end and writes the run folder: the merged parameters
(`params.yaml`, usable with `--params-file`), `metrics.json` and (when recording) the rosbag2
bag `bag/` of a `recorder` node in the same loop, with the report drawn from it.
`run_offline_to` writes the same folder (without bag) for the loop run without ROS.
rclpy is imported only when a session is built.

SIGINT and SIGTERM end a run early (`StopSignal`): what ran is written (params.yaml,
metrics.json with stop_reason `interrupted`, the bag closed). An `exclusive` session (`mems
run`) fails with `ForeignPublisher` when another process publishes on one of its loop topics
(a second run on the same ROS domain): its messages would mix with the run's own.
"""
import json
import os
import signal
import sys
import tempfile
import time

import yaml

from mems_control.config.files import load_scenario, set_parameter
from mems_control.loop.metrics import json_values, run_metrics, staircase_of

NODES = ('plant', 'estimator', 'controller')
BAG_DIR = 'bag'       # the run folder's rosbag2 bag
# each loop topic's one publisher in a session: (node attribute, publisher attribute)
LOOP_PUBLISHERS = (('plant', 'pub_meas'), ('plant', 'pub_true'), ('plant', 'pub_clock'),
                   ('estimator', 'pub_est'), ('controller', 'pub_cmd'), ('controller', 'pub_sp'))


class ForeignPublisher(RuntimeError):
    """Another process publishes on a loop topic of an exclusive session."""


class StopSignal:
    """Set by SIGINT or SIGTERM while installed; `signum` says which came."""

    def __init__(self):
        self.signum = None
        self._previous = {}

    @property
    def set(self):
        """True once a signal came."""
        return self.signum is not None

    def install(self):
        """Catch SIGINT and SIGTERM (the main thread only) until `restore`."""
        for sig in (signal.SIGINT, signal.SIGTERM):
            self._previous[sig] = signal.signal(sig, self._handler)
        return self

    def restore(self):
        """Put the previous handlers back."""
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        self._previous = {}

    def _handler(self, signum, frame):
        self.signum = signum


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
    if plant.get('mode') == 'realtime':   # periodic work on wall time in every node
        for node in NODES:
            params[node]['ros__parameters'].setdefault('diagnostics_clock', 'wall')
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
                 storage='mcap', exclusive=False):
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
        self.nodes, self.executor = [], None
        self.exclusive = exclusive
        try:
            self.executor = make_executor(executor, self.context)
            self.plant = self._add(PlantNode(context=self.context))
            self.estimator = self._add(EstimatorNode(context=self.context))
            self.controller = self._add(ControllerNode(context=self.context))
            self.collector = self._add(RunCollector(
                self.plant.sim.model.state_names, estimate_names=self.estimator.state_names,
                context=self.context, reliable=self.plant.params.values['reliable']))
            self.recorder = None
            if bag_path:      # the `recorder` node: every loop topic into a bag
                from rclpy.parameter import Parameter

                from mems_control.ros.recorder_node import RecorderNode
                self.recorder = self._add(RecorderNode(
                    context=self.context, parameter_overrides=[
                        Parameter('output', value=bag_path), Parameter('storage', value=storage),
                        Parameter('reliable', value=self.plant.params.values['reliable'])]))
            for make in extra_nodes:      # the caller's nodes (clients, listeners) too
                self._add(make(self.context))
        except BaseException:
            self.close()
            raise

    def _add(self, node):
        self.nodes.append(node)
        self.executor.add_node(node)
        return node

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def close(self):
        """Take every node off the executor and destroy it; shut the executor and context down.

        rclpy defers destroying a node an executor still holds: left there, its endpoints
        stayed in the graph of every later session of the process (`_NODE_NAME_UNKNOWN_`).
        """
        import rclpy

        from mems_control.ros.runtime import close_ros
        nodes, executor = self.nodes, self.executor
        self.nodes, self.executor = [], None
        if executor is not None:
            close_ros(executor, nodes, self.context)
        elif self.context.ok():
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

        foreign = []

        def watch():
            if on_progress:
                on_progress()
            if time.monotonic() - t0 > wall_limit:
                over.append(True)
            if self.exclusive and not foreign:
                foreign.extend(self.foreign_publishers())
            if (over or foreign or (stop is not None and stop.set)) and not done.done():
                done.set_result(True)
        self.plant.finished_future.add_done_callback(
            lambda _: done.done() or done.set_result(True))
        timer = self.collector.create_timer(period, watch)
        try:
            while not done.done():
                self.executor.spin_until_future_complete(done, timeout_sec=period)
        finally:
            self.collector.destroy_timer(timer)
        if foreign:
            raise ForeignPublisher(self._foreign_message(foreign))
        if over:
            raise RuntimeError(f'run exceeded {wall_limit:.0f} s of wall time')

    def start(self, stop=None, settle=0.3):
        """Wait for every loop topic to connect, then let the plant publish sample 0.

        An exclusive session first waits for its own topics to match without dispatching
        anything (no node answers a foreign message yet), `settle` s more for discovery, and
        raises ForeignPublisher if another process publishes on a loop topic. Returns False
        (the plant not started) if `stop` is set meanwhile.
        """
        rec = self.recorder
        extra = 1 if rec else 0
        stopped = (lambda: stop is not None and stop.set)
        matched = (lambda: _connected(self.plant, self.estimator, self.controller,
                                      self.collector, extra=extra))
        if self.exclusive:
            t0 = time.monotonic()
            while not (matched() or stopped()):
                if time.monotonic() - t0 > 30.0:
                    raise RuntimeError('the loop topics did not connect within 30 s')
                time.sleep(0.02)
            time.sleep(settle)
            self._check_foreign()
        self.spin_until(lambda: stopped() or matched()
                        and (rec is None or rec.connected({'/diagnostics': 3})), 30.0)
        if self.exclusive:
            self.drain()
            self._check_foreign()
            early = {topic: len(rows) for topic, rows in self.collector.data.items() if rows}
            if early:           # the plant has not published yet: these came from elsewhere
                raise ForeignPublisher(
                    f'loop messages {early} arrived from another publisher before this run '
                    f'started, on ROS domain {self.context.get_domain_id()}: '
                    + self._foreign_hint())
        if stopped():
            return False
        self.plant.start()
        return True

    def foreign_publishers(self):
        """Return [(topic, publisher count)] of the loop topics with more than their own."""
        out = []
        for node_attr, pub_attr in LOOP_PUBLISHERS:
            pub = getattr(getattr(self, node_attr, None), pub_attr, None)
            if pub is not None:
                count = self.collector.count_publishers(pub.topic_name)
                if count > 1:
                    out.append((pub.topic_name, count))
        return out

    def _check_foreign(self):
        foreign = self.foreign_publishers()
        if foreign:
            raise ForeignPublisher(self._foreign_message(foreign))

    def _foreign_message(self, foreign):
        topics = ', '.join(f'{topic} ({count} publishers)' for topic, count in foreign)
        return (f'another publisher on the loop topics {topics} of ROS domain '
                f'{self.context.get_domain_id()}: ' + self._foreign_hint())

    @staticmethod
    def _foreign_hint():
        return ('a second run or node there would mix its messages with this run\'s; run '
                'without --domain (a private domain each) or give each run its own --domain')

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
                   'mode': plant.params.values['mode'],
                   'ros_domain': self.context.get_domain_id()})
        return metrics, data


def run_closed_loop(params, out_dir=None, executor='events', timeout=None, quiet=False,
                    record=True, figures=True, storage='mcap', progress=None, status=None,
                    exclusive=False):
    """Run the loop of a merged parameter dict to its end; returns (metrics, arrays).

    With `out_dir` and `record`, the folder also gets the rosbag2 bag `bag/` of every loop
    topic and (`figures`) the report drawn from it (`mems report`). Unless `quiet`, SIGINT and
    SIGTERM end the run early (metrics['stop_reason'] 'interrupted', `metrics['signal']` the
    signal's number); `progress(t)` is called with the plant's time as it runs, `status(text)`
    with what comes next after the run ('drawing figures ...'). `exclusive`: see
    `LoopSession.start` (ForeignPublisher).
    """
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
    stop = StopSignal()
    if not quiet:
        stop.install()
    try:
        with LoopSession(params, params_path, executor, bag_path=bag_path,
                         storage=storage, exclusive=exclusive) as session:
            started = session.start(stop)
            duration = session.plant.params.values['duration']
            t0 = time.monotonic()
            try:
                if started:
                    session.run_until_finished(
                        timeout or max(60.0, 20.0 * duration), stop,
                        progress and (lambda: progress(session.plant.sim.t)))
            finally:        # the bag closed whatever ended the run
                wall = time.monotonic() - t0
                session.drain()
                session.finish_recording()
            if stop.set and not session.collector.data['voltage_command']:
                raise KeyboardInterrupt('interrupted before the first tick')
            metrics, data = session.metrics(wall, interrupted=stop.set)
    finally:
        stop.restore()      # a second Ctrl-C now interrupts the figures
        if not out_dir:
            os.unlink(params_path)
    if stop.set:
        metrics['signal'] = stop.signum
    if out_dir:
        write_metrics(os.path.join(out_dir, 'metrics.json'), metrics)
    if bag_path and figures:
        from mems_control.tools.report import write_report
        if status:
            status('drawing figures ...')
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


def run_offline_to(params, out_dir, progress=None, quiet=True):
    """Run the loop without ROS (`offline.run_offline`); returns (metrics, arrays).

    params.yaml and metrics.json are written in `out_dir`, params.yaml before the run. Unless
    `quiet`, SIGINT and SIGTERM end the run early, and metrics.json holds what ran.
    """
    from mems_control.tools.offline import run_offline
    os.makedirs(out_dir, exist_ok=True)
    with open(os.path.join(out_dir, 'params.yaml'), 'w', encoding='utf-8') as fh:
        yaml.safe_dump(params, fh, sort_keys=False)
    stop = StopSignal()
    if not quiet:
        stop.install()
    try:
        metrics, data = run_offline(params, progress=progress, stop=stop)
    finally:
        stop.restore()
    if stop.set:
        metrics['signal'] = stop.signum
    write_metrics(os.path.join(out_dir, 'metrics.json'), metrics)
    return metrics, data


def write_metrics(path, metrics):
    """Write metrics.json, with the version of mems_control that computed it."""
    import mems_control
    metrics.setdefault('version', mems_control.__version__)
    with open(path, 'w', encoding='utf-8') as fh:
        json.dump(metrics, fh, indent=2)
