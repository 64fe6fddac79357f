"""What the controller knows of the estimator's process: the liveliness of `estimator_alive`.

The estimator's writer on that topic never writes; the middleware asserts its liveliness
(`loop_node.liveliness_qos`). The controller's reader of it requests the same lease and hears
the changes as QoS events: liveliness changed (alive count > 0: ALIVE, else LOST) and
subscription matched (the writer left the graph after being matched: LOST). No writer ever
matched: UNKNOWN (an estimator that offers no liveliness, a replayed bag). Each change goes to
`node.on_link(state)` (`loop.watchdog.Watchdog.link`).
"""
from rclpy.event_handler import SubscriptionEventCallbacks
from std_msgs.msg import Empty

from mems_control.loop.watchdog import ALIVE, LOST, UNKNOWN
from mems_control.ros.loop_node import ALIVE_TOPIC, liveliness_qos


class EstimatorLink:
    """The reader of `estimator_alive` on `node`; `state` is UNKNOWN, ALIVE or LOST."""

    def __init__(self, node):
        self.node = node
        self.state = UNKNOWN
        self.changes = 0
        events = SubscriptionEventCallbacks(liveliness=self._on_liveliness,
                                            matched=self._on_matched)
        self.sub = node.create_subscription(Empty, ALIVE_TOPIC, lambda _: None,
                                            liveliness_qos(), event_callbacks=events)

    def _on_liveliness(self, info):
        self._set(ALIVE if info.alive_count > 0 else LOST)

    def _on_matched(self, info):
        if info.current_count == 0 and self.state != UNKNOWN:
            self._set(LOST)

    def _set(self, state):
        if state != self.state:
            self.state = state
            self.changes += 1
            self.node.on_link(state)
