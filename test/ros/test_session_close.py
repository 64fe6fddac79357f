"""A closed LoopSession leaves nothing in the ROS graph of the process's later sessions."""
import time

import pytest

from mems_control.tools.session import LoopSession, prepare_params

pytestmark = pytest.mark.ros
SETTLE = 1.5        # wall seconds for stale endpoints to show (they show at once with a leak)
LOOP_SUBSCRIBERS = 4      # of voltage_command: plant, estimator, the run's collector, listener


def _graph_count(session):
    """Count the subscribers of voltage_command the plant sees, once the loop's show."""
    plant = session.plant
    end = time.monotonic() + 60.0
    while plant.count_subscribers('voltage_command') < LOOP_SUBSCRIBERS:
        assert time.monotonic() < end, 'the session did not connect'
        session.executor.spin_once(timeout_sec=0.02)
    settle = time.monotonic() + SETTLE
    while time.monotonic() < settle:
        session.executor.spin_once(timeout_sec=0.02)
    return plant.count_subscribers('voltage_command')


def test_sessions_in_a_row_see_only_their_own_endpoints(tmp_path):
    """Three sessions one after another in one process and domain: the same graph each time.

    The caller's extra node is closed with the session too (a listener here).
    """
    params = prepare_params('vdp_duffing', 0.5)
    counts = []
    for k in range(3):
        made = []

        def listener(context):
            from rclpy.node import Node
            from sensor_msgs.msg import JointState
            made.append(Node(f'listener{k}', context=context))
            made[-1].create_subscription(JointState, 'voltage_command', lambda m: None, 10)
            return made[-1]
        with LoopSession(params, str(tmp_path / f'p{k}.yaml'), extra_nodes=[listener]) as s:
            counts.append(_graph_count(s))
            s.start()
            s.run_until_finished(120.0)
        assert not list(made[-1].subscriptions)      # the listener was destroyed too
    assert counts == [LOOP_SUBSCRIBERS] * 3, counts


def test_close_ros_goes_on_past_a_node_that_fails_to_close():
    """A node whose destruction raises: the others destroyed, the context shut, error raised."""
    import rclpy
    from rclpy.node import Node
    from std_msgs.msg import Empty

    from mems_control.ros.runtime import close_ros, make_executor

    class Failing(Node):
        def destroy_node(self):
            super().destroy_node()
            raise OSError('disk full')
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx)
    ex = make_executor('events', ctx)
    nodes = [Failing('failing', context=ctx), Node('other', context=ctx)]
    nodes[1].create_subscription(Empty, 'x', lambda m: None, 1)
    for nd in nodes:
        ex.add_node(nd)
    with pytest.raises(OSError, match='disk full'):
        close_ros(ex, nodes, ctx)
    assert not list(nodes[1].subscriptions) and not ctx.ok()
