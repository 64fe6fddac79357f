"""Process entry for the nodes: argument and parameter-file checks, executor, clean shutdown.

EventsExecutor (rclpy.experimental) dispatches a message in ~15 µs against ~100 µs for the
SingleThreadedExecutor; in rclpy 7.1.6 its spin() runs no callbacks, so a node process is
driven by `spin_until_future_complete` on a future that a 20 Hz watch timer completes once
the node has finished or a signal came (the events are dispatched in the executor's own loop,
~10 µs a message less than a Python `spin_once` loop); tests and `mems run` use
`spin_once(timeout_sec=...)` loops. SIGINT and SIGTERM end the loop; nodes are destroyed and
the context shut down, and the process exits 0.

`--rt-priority N` (or `MEMS_RT_PRIORITY=N` in the environment; 0, the default: off) runs the
process, and every thread it starts (the middleware's too), under SCHED_FIFO at priority N,
set before rclpy starts: on a busy machine ordinary processes then no longer delay a tick or
the middleware's liveliness assertions. It needs CAP_SYS_NICE or an rtprio limit
(`ulimit -r`, /etc/security/limits.conf); without one the node says so and runs as usual.
"""
import argparse
import gc
import os
import signal
import sys

os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')

from mems_control.config.files import load_params_file  # noqa: E402

EXECUTORS = ('events', 'single')


def make_executor(kind, context):
    import rclpy.executors
    if kind == 'events':
        from rclpy.experimental import EventsExecutor
        return EventsExecutor(context=context)
    if kind == 'single':
        return rclpy.executors.SingleThreadedExecutor(context=context)
    raise ValueError(f'executor must be one of {EXECUTORS}, got {kind!r}')


def apply_rt_priority(priority):
    """Run this process (and the threads it starts later) under SCHED_FIFO at `priority`.

    Returns None, or the reason it could not (the caller warns and goes on). 0: nothing.
    """
    if priority <= 0:
        return None
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (OSError, AttributeError, ValueError) as exc:
        return (f'cannot run under SCHED_FIFO {priority} ({exc}): needs CAP_SYS_NICE or an '
                'rtprio limit (ulimit -r); running at normal priority')
    return None


def check_params_files(ros_args):
    """Parse every `--params-file` given before rcl does, to fail with a clear message."""
    for i, arg in enumerate(ros_args):
        if arg == '--params-file' and i + 1 < len(ros_args):
            load_params_file(ros_args[i + 1])


def fail(message, code=2):
    print(f'error: {message}', file=sys.stderr)
    sys.exit(code)


class StopFlag:
    """Set by SIGINT/SIGTERM; the spin loops poll it."""

    def __init__(self):
        self.set = False

    def install(self):
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, self._handler)
        return self

    def _handler(self, signum, frame):
        self.set = True


def spin_until_finished(executor, node, stop, context, watch_period=0.05):
    """Dispatch events until the node has finished, `stop` is set or the context ends."""
    from rclpy.task import Future
    done = Future()

    def watch():
        if (stop.set or getattr(node, 'finished', False)) and not done.done():
            done.set_result(True)
    timer = node.create_timer(watch_period, watch)
    try:
        while not done.done() and not stop.set and context.ok() and not getattr(
                node, 'finished', False):
            executor.spin_until_future_complete(done, timeout_sec=1.0)
    finally:
        node.destroy_timer(timer)


def close_ros(executor, nodes, context):
    """Remove `nodes` from `executor`, destroy them, then shut down the executor and `context`.

    `context` is the caller's own (a listener's or a benchmark's). A node whose destruction
    fails does not keep the others, the executor or the context open; its error is raised
    after.
    """
    import rclpy
    failed = None
    try:
        for nd in nodes:
            executor.remove_node(nd)
        for nd in nodes:
            try:
                nd.destroy_node()
            except Exception as exc:      # a recorder's close (disk full): the rest still go
                failed = failed or exc
    finally:
        executor.shutdown()
        if context.ok():
            rclpy.shutdown(context=context)
    if failed is not None:
        raise failed


def freeze_heap():
    """Collect once, then move every object made so far out of the collector's reach.

    `gc.freeze` on the objects of rclpy, numpy, scipy, numba (~10^6): a full collection over
    them took ~55 ms, a stall of 55 ticks at 1 kHz. Objects made later are collected as usual.
    """
    gc.collect()
    gc.freeze()


def main_for(node_factory, description, argv=None, kernels=True):
    """Run one node in its own process: `node_factory(context=...)` builds it.

    `kernels`: load the compiled kernels first (`load_loop_kernels`; not the recorder).
    """
    argv = sys.argv if argv is None else argv
    import rclpy
    from rclpy.utilities import remove_ros_args
    from rclpy.signals import SignalHandlerOptions

    from mems_control.config.schema import ConfigError

    parser = argparse.ArgumentParser(description=description)
    parser.add_argument('--executor', choices=EXECUTORS, default='events',
                        help='rclpy executor (default: events, the fast one)')
    parser.add_argument('--rt-priority', type=int, metavar='N',
                        default=os.environ.get('MEMS_RT_PRIORITY') or '0',
                        help='SCHED_FIFO priority 1-99 of the process (default 0: off; '
                        'MEMS_RT_PRIORITY)')
    ros_args = argv[argv.index('--ros-args'):] if '--ros-args' in argv else []
    try:
        check_params_files(ros_args)
        own_args = remove_ros_args(argv)[1:]
    except ValueError as exc:
        fail(str(exc))
    except Exception as exc:  # rcl's argument parser
        fail(f'invalid ROS arguments: {exc}')
    opts = parser.parse_args(own_args)
    if kernels:      # before SCHED_FIFO: a first start's compilation is no realtime work
        from mems_control.config.factories import load_loop_kernels
        load_loop_kernels()
    refused = apply_rt_priority(opts.rt_priority)
    if refused:
        print(f'warning: {refused}', file=sys.stderr)
    stop = StopFlag().install()
    context = rclpy.context.Context()
    try:
        rclpy.init(args=argv, context=context, signal_handler_options=SignalHandlerOptions.NO)
    except Exception as exc:  # rcl's own argument errors
        fail(f'cannot initialize ROS: {exc}')
    node = None
    try:
        node = node_factory(context=context)
        executor = make_executor(opts.executor, context)
        executor.add_node(node)
        freeze_heap()
        spin_until_finished(executor, node, stop, context)
    except ConfigError as exc:
        fail(str(exc))
    finally:
        if node is not None:
            node.destroy_node()
        if context.ok():
            rclpy.shutdown(context=context)
    return 0
