"""The loop's messaging alone, in plain rclpy: the floor of a lockstep step's cost."""
import time

import rclpy
from rclpy.qos import QoSProfile
from rclpy.task import Future
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from mems_control.ros import fast_io
from mems_control.ros.ros_io import loop_qos
from mems_control.ros.runtime import close_ros, make_executor


def bench_messaging_floor(steps=20000, collector=True, reliable=True, depth=10):
    """Measure the steps per second of the loop's messaging alone, in plain rclpy.

    The topics, publications and deliveries of a lockstep step (plant: measurement,
    true_state, /clock; estimator: measurement, /clock, voltage_command in, state_estimate
    out; controller: state_estimate, /clock in, voltage_command, setpoint out; with
    `collector`: true_state, state_estimate, setpoint, voltage_command into a fourth node)
    with callbacks that only publish the next message (prebuilt CDR bytes), on one
    EventsExecutor as `mems run` dispatches. No node of ours can step faster through these
    topics; with the compute of the offline loop added, this bounds the lockstep rate
    through the topics from above.
    """
    qos = loop_qos(reliable, depth)
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx)
    try:
        names = ('plant', 'estimator', 'controller', 'collector')
        nodes = {n: rclpy.create_node(f'floor_{n}', context=ctx) for n in names}
        P, E, C, K = (nodes[n] for n in names)
        y, x = fast_io.writer(('x1', 'x3'))(0, [0.1, 0.2]), fast_io.writer(
            ('x1', 'x2', 'x3', 'x4'))(0, [0.1] * 4)
        u, clk = fast_io.writer(('voltage',), 'effort')(0, [0.5]), fast_io.encode_clock(0)
        pub = {t: fast_io.publish_function(nd.create_publisher(
                   JointState if t != '/clock' else Clock, t, qos))
               for nd, t in ((P, 'measurement'), (P, 'true_state'), (P, '/clock'),
                             (E, 'state_estimate'), (C, 'voltage_command'), (C, 'setpoint'))}
        done, count = Future(), [0]

        def sample():
            pub['measurement'](y)
            pub['true_state'](x)
            pub['/clock'](clk)

        def on_command(_):
            count[0] += 1
            if count[0] >= steps:
                if not done.done():
                    done.set_result(True)
                return
            sample()

        def on_estimate(_):
            pub['voltage_command'](u)
            pub['setpoint'](x)
        subs = [(P, JointState, 'voltage_command', on_command),
                (E, JointState, 'measurement', lambda _: pub['state_estimate'](x)),
                (E, JointState, 'voltage_command', lambda _: None),
                (E, Clock, '/clock', lambda _: None),
                (C, JointState, 'state_estimate', on_estimate),
                (C, Clock, '/clock', lambda _: None)]
        if collector:
            subs += [(K, JointState, t, lambda _: None) for t in (
                'true_state', 'state_estimate', 'setpoint', 'voltage_command')]
        for nd, kind, topic, cb in subs:
            nd.create_subscription(kind, topic, cb, QoSProfile(depth=1000) if nd is K else qos,
                                   raw=True)
        ex = make_executor('events', ctx)
        for nd in nodes.values():
            ex.add_node(nd)
        want = {'measurement': 1, 'state_estimate': 1 + collector, 'voltage_command':
                2 + collector, 'true_state': int(collector), 'setpoint': int(collector)}
        end = time.monotonic() + 30.0
        while time.monotonic() < end and not all(
                P.count_subscribers(t) >= n for t, n in want.items()):
            ex.spin_once(timeout_sec=0.01)
        t0 = time.perf_counter()
        sample()
        while not done.done() and time.perf_counter() - t0 < 120.0:
            ex.spin_until_future_complete(done, timeout_sec=1.0)
        wall = time.perf_counter() - t0
        close_ros(ex, nodes.values(), ctx)
    finally:
        if ctx.ok():
            rclpy.shutdown(context=ctx)
    return {'steps': count[0], 'wall_s': wall, 'steps_per_s': count[0] / wall,
            'collector': collector, 'us_per_step': wall / max(count[0], 1) * 1e6}
