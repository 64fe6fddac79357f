"""An in-process listener that keeps every loop message of a run, keyed by stamp.

`mems run` uses it to compute the metrics from what went over the topics (no shortcut around
ROS); rows are aligned on the measurement stamps.
"""
import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import JointState

from mems_control.ros_io import loop_qos, read_joint_state, stamp_to_ns


class RunCollector(Node):
    """Subscribes true_state, state_estimate, setpoint and voltage_command."""

    def __init__(self, state_names, node_name='run_collector', reliable=True, **kwargs):
        super().__init__(node_name, **kwargs)
        self.state_names = tuple(state_names)
        self.data = {'true_state': {}, 'state_estimate': {}, 'setpoint': {},
                     'voltage_command': {}}
        qos = loop_qos(reliable, depth=1000)
        for topic in ('true_state', 'state_estimate', 'setpoint'):
            self.create_subscription(JointState, topic, self._keeper(topic, self.state_names,
                                                                     'position'), qos)
        self.create_subscription(JointState, 'voltage_command',
                                 self._keeper('voltage_command', ('voltage',), 'effort'), qos)

    def _keeper(self, topic, names, field):
        store = self.data[topic]

        def keep(msg):
            store[stamp_to_ns(msg.header.stamp)] = read_joint_state(msg, names, field)
        return keep

    def arrays(self):
        """t, x, x_hat, x_d, u on the stamps that have a command (the ticks of the loop)."""
        stamps = sorted(self.data['voltage_command'])
        n = len(self.state_names)
        nan = np.full(n, np.nan)
        pick = {topic: np.array([self.data[topic].get(s, nan) for s in stamps]).reshape(-1, n)
                for topic in ('true_state', 'state_estimate', 'setpoint')}
        return {
            't': np.array(stamps, dtype=float) * 1e-9,
            'x': pick['true_state'], 'x_hat': pick['state_estimate'], 'x_d': pick['setpoint'],
            'u': np.array([self.data['voltage_command'][s][0] for s in stamps]),
        }
