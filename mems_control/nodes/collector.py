"""An in-process listener that keeps every loop message of a run, keyed by stamp.

`mems run` uses it to compute the metrics from what went over the topics (no shortcut around
ROS); rows are aligned on the measurement stamps.
"""
import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import JointState

from mems_control import fast_io
from mems_control.ros_io import InputRejected, ThrottledLog, loop_qos


class RunCollector(Node):
    """Subscribes true_state, state_estimate, setpoint and voltage_command."""

    def __init__(self, state_names, node_name='run_collector', reliable=True,
                 estimate_names=None, **kwargs):
        super().__init__(node_name, **kwargs)
        self.state_names = tuple(state_names)
        # an estimate may carry more than the state (the flatness observer's y_ddot, e1_tilde)
        self.estimate_names = tuple(estimate_names or state_names)
        self.data = {'true_state': {}, 'state_estimate': {}, 'setpoint': {},
                     'voltage_command': {}}
        self.rejected = {topic: 0 for topic in self.data}
        self._log = ThrottledLog(self.get_logger())
        qos = loop_qos(reliable, depth=1000)
        for topic in ('true_state', 'state_estimate', 'setpoint'):
            names = self.estimate_names if topic == 'state_estimate' else self.state_names
            self.create_subscription(JointState, topic, self._keeper(topic, names, 'position'),
                                     qos, raw=fast_io.raw())
        self.create_subscription(JointState, 'voltage_command',
                                 self._keeper('voltage_command', ('voltage',), 'effort'), qos,
                                 raw=fast_io.raw())

    def _keeper(self, topic, names, field):
        store = self.data[topic]
        read = fast_io.reader(names, field)

        def keep(msg):
            try:
                stamp, values = read(msg)
            except InputRejected as exc:   # a stray bad message on a loop topic: not a row
                self.rejected[topic] += 1
                self._log('warning', topic, f'{topic}: ignored {exc}')
                return
            store[stamp] = values[:len(self.state_names)]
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
