"""An in-process listener that keeps every loop message of a run, keyed by stamp.

`mems run` uses it to compute the metrics from what went over the topics (no shortcut around
ROS); rows are aligned on the measurement stamps. A message is only kept as it came (the
subscription's callback is the list's `append`); it is read when `data`, `rejected` or
`arrays()` is asked for: reading each as it came cost ~8 % of a lockstep step.
"""
import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import JointState

from mems_control.loop.rejection import InputRejected
from mems_control.ros import fast_io
from mems_control.ros.ros_io import ThrottledLog, loop_qos


class RunCollector(Node):
    """Subscribes true_state, state_estimate, setpoint and voltage_command."""

    def __init__(self, state_names, node_name='run_collector', reliable=True,
                 estimate_names=None, **kwargs):
        super().__init__(node_name, **kwargs)
        self.state_names = tuple(state_names)
        # an estimate may carry more than the state (the flatness observer's y_ddot, e1_tilde)
        self.estimate_names = tuple(estimate_names or state_names)
        topics = ('true_state', 'state_estimate', 'setpoint', 'voltage_command')
        self._data = {topic: {} for topic in topics}
        self._rejected = {topic: 0 for topic in topics}
        self._received = {topic: [] for topic in topics}      # messages not read yet
        self._readers = {
            topic: fast_io.reader(*(
                (('voltage',), 'effort') if topic == 'voltage_command' else
                (self.estimate_names if topic == 'state_estimate' else self.state_names,
                 'position')))
            for topic in topics}
        self._log = ThrottledLog(self.get_logger())
        qos = loop_qos(reliable, depth=1000)
        for topic in topics:
            self.create_subscription(JointState, topic, self._received[topic].append, qos,
                                     raw=fast_io.raw())

    @property
    def data(self):
        """{topic: {stamp_ns: values}} of every readable message received so far."""
        self._read_received()
        return self._data

    @property
    def rejected(self):
        """{topic: count} of the messages that could not be read (skipped, not rows)."""
        self._read_received()
        return self._rejected

    def _read_received(self):
        n = len(self.state_names)
        for topic, received in self._received.items():
            read, store = self._readers[topic], self._data[topic]
            for msg in received:
                try:
                    stamp, values = read(msg)
                except InputRejected as exc:   # a stray bad message on a loop topic
                    self._rejected[topic] += 1
                    self._log('warning', topic, f'{topic}: ignored {exc}')
                    continue
                store[stamp] = values[:n]
            received.clear()

    def arrays(self):
        """t, x, x_hat, x_d, u on the stamps that have a command (the ticks of the loop)."""
        data = self.data
        stamps = sorted(data['voltage_command'])
        n = len(self.state_names)
        nan = np.full(n, np.nan)
        pick = {topic: np.array([data[topic].get(s, nan) for s in stamps]).reshape(-1, n)
                for topic in ('true_state', 'state_estimate', 'setpoint')}
        return {
            't': np.array(stamps, dtype=float) * 1e-9,
            'x': pick['true_state'], 'x_hat': pick['state_estimate'], 'x_d': pick['setpoint'],
            'u': np.array([data['voltage_command'][s][0] for s in stamps]),
        }
