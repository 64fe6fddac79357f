"""A recorder started after the plant records every sample (`wait_for_recorder`)."""
import time

import pytest
import rclpy
import yaml
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter

from mems_control.ros.controller_node import ControllerNode
from mems_control.ros.estimator_node import EstimatorNode
from mems_control.ros.plant_node import PlantNode
from mems_control.ros.recorded_topics import DEFAULT_TOPICS
from mems_control.ros.recorder_node import RecorderNode
from mems_control.ros.runtime import close_ros
from mems_control.tools.bag_io import read_messages
from mems_control.tools.session import prepare_params

pytestmark = pytest.mark.ros
DURATION = 0.5     # 50 samples of Ts = 0.01
LOOP_TOPICS = ('/measurement', '/true_state', '/clock', '/state_estimate', '/setpoint',
               '/voltage_command')


def test_a_late_recorder_records_from_the_first_sample(tmp_path):
    """Plant waits (its loop connected) until the recorder comes; the bag has every tick.

    Each loop topic holds exactly one message per tick (50), the first stamped 0; the plant
    had not started while the recorder was missing (its loop connected for >= 1 s).
    """
    params = prepare_params('vdp_duffing', DURATION)
    plant_section = params['plant']['ros__parameters']
    plant_section.update({'autostart': True, 'wait_for_recorder': 'recorder',
                          'start_delay': 0.05})
    path = tmp_path / 'params.yaml'
    path.write_text(yaml.safe_dump(params, sort_keys=False))
    ctx = rclpy.context.Context()
    rclpy.init(args=['--ros-args', '--params-file', str(path)], context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    nodes = []
    try:
        for cls in (PlantNode, EstimatorNode, ControllerNode):
            nodes.append(cls(context=ctx))
            ex.add_node(nodes[-1])
        plant, est, ctrl = nodes
        end = time.monotonic() + 60.0

        def spin_until(cond):
            while not cond():
                assert time.monotonic() < end, 'timed out'
                ex.spin_once(timeout_sec=0.01)
        spin_until(lambda: plant.pub_meas.get_subscription_count() >= 1
                   and plant.sub_cmd.get_publisher_count() >= 1
                   and ctrl.pub_cmd.get_subscription_count() >= 2)
        connected_at = time.monotonic()
        spin_until(lambda: time.monotonic() > connected_at + 1.0)
        assert not plant.pacing.started            # waiting for the recorder
        bag = tmp_path / 'bag'
        rec = RecorderNode(context=ctx, parameter_overrides=[Parameter('output', value=str(bag))])
        nodes.append(rec)
        ex.add_node(rec)
        spin_until(lambda: plant.finished)
        steps = int(round(DURATION / 0.01))
        assert plant.sim.k == steps
        # the last tick's estimate, command and setpoint may still be on their way
        spin_until(lambda: all(rec.counts().get(t, 0) >= steps for t in LOOP_TOPICS))
        rec.close()
        msgs, counts = read_messages(str(bag), topics=LOOP_TOPICS)
        for topic in LOOP_TOPICS:
            assert counts[topic] == steps, (topic, counts)
            first = msgs[topic][0][1]
            stamp = (first.stamp_ns if hasattr(first, 'stamp_ns') else
                     first.clock.sec * 10 ** 9 + first.clock.nanosec)
            assert stamp == 0, topic
    finally:
        close_ros(ex, nodes, ctx)


def test_the_recorder_takes_clock_only_once_the_whole_loop_publishes(tmp_path):
    """With only the plant's topics published, the graph shows no recorder on /clock.

    So a plant waiting for the recorder (it needs the recorder on every loop topic) cannot
    start before the recorder has matched the estimator's and the controller's publishers;
    once those publish, the recorder subscribes /clock (a recorded topic of the user's that
    never publishes holds nothing). `clock_last:=false` takes it at once.
    """
    from diagnostic_msgs.msg import DiagnosticArray
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    nodes = []
    try:
        loop = rclpy.create_node('loop_publishers', context=ctx)
        rec = RecorderNode(context=ctx, parameter_overrides=[      # + a topic of the user's
            Parameter('output', value=str(tmp_path / 'bag')),
            Parameter('topics', value=[*DEFAULT_TOPICS, 'never_published:std_msgs/msg/Empty'])])
        nodes += [loop, rec]
        for nd in nodes:
            ex.add_node(nd)
        end = time.monotonic() + 60.0

        def spin_until(cond):
            while not cond():
                assert time.monotonic() < end, 'timed out'
                ex.spin_once(timeout_sec=0.01)
        plant_side = [loop.create_publisher(JointState, t, 10)
                      for t in ('measurement', 'true_state')]
        plant_side.append(loop.create_publisher(DiagnosticArray, '/diagnostics', 10))
        spin_until(lambda: all(p.get_subscription_count() >= 1 for p in plant_side))
        waited = time.monotonic()
        spin_until(lambda: time.monotonic() > waited + 1.0)
        assert loop.count_subscribers('/clock') == 0
        loop.create_publisher(Clock, '/clock', 10)          # the plant's clock changes nothing
        spin_until(lambda: time.monotonic() > waited + 1.5)
        assert loop.count_subscribers('/clock') == 0
        for topic in ('state_estimate', 'setpoint', 'voltage_command'):
            loop.create_publisher(JointState, topic, 10)
        spin_until(lambda: loop.count_subscribers('/clock') == 1)
        eager = RecorderNode(node_name='eager', context=ctx, parameter_overrides=[
            Parameter('output', value=str(tmp_path / 'eager')),
            Parameter('clock_last', value=False)])
        nodes.append(eager)
        assert eager.topics['/clock'].sub is not None
    finally:
        close_ros(ex, nodes, ctx)
