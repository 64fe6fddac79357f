"""A closed LoopSession leaves nothing in the ROS graph of the process's later sessions."""
import time

import pytest

from mems_control.tools.session import LoopSession, prepare_params

pytestmark = pytest.mark.ros
SETTLE = 1.5        # wall seconds for stale endpoints to show (they show at once with a leak)


def _graph_count(session):
    """Count the subscribers of voltage_command the plant sees, once the loop's show."""
    plant = session.plant
    end = time.monotonic() + 60.0
    while plant.count_subscribers('voltage_command') < 2:       # the plant and the estimator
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
    # the plant, the estimator, the run's collector and the listener
    assert counts == [4, 4, 4], counts
