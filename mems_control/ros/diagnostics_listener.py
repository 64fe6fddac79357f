"""A node that keeps the newest /diagnostics values of each loop node (for the bench)."""
import time

import rclpy
import rclpy.context
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.experimental import EventsExecutor

from mems_control.ros.runtime import close_ros


class DiagnosticsListener:
    """The newest /diagnostics values of each node, heard on ROS domain `domain`.

    Keyed by component: plant, estimator, controller.
    """

    def __init__(self, domain):
        self.ctx = rclpy.context.Context()
        rclpy.init(context=self.ctx, domain_id=int(domain))
        self.node = rclpy.create_node('bench_diagnostics', context=self.ctx)
        self.latest = {}
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diagnostics, 10)
        self.executor = EventsExecutor(context=self.ctx)
        self.executor.add_node(self.node)

    def _on_diagnostics(self, msg):
        for status in msg.status:
            self.latest[status.name.rpartition(': ')[2]] = {
                kv.key: diagnostic_value(kv.value) for kv in status.values}

    def spin_for(self, seconds):
        """Spin the listener for `seconds` of wall time."""
        end = time.monotonic() + seconds
        while (left := end - time.monotonic()) > 0:
            self.executor.spin_once(timeout_sec=min(left, 0.05))

    def close(self):
        """Destroy the node, the executor and the context."""
        close_ros(self.executor, [self.node], self.ctx)


def diagnostic_value(text):
    """Return a /diagnostics value string as the number or bool it was published from."""
    if text in ('True', 'False'):
        return text == 'True'
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text
