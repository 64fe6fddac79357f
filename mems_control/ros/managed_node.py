"""The lifecycle of a loop node: a managed node with the standard lifecycle_msgs services.

Each loop node is a managed (lifecycle) node with the standard `lifecycle_msgs` services
(`ros2 lifecycle set /controller configure|activate|deactivate|cleanup|shutdown`):

* configure: validates the parameters and builds the node's objects through the
  `mems_control.config` factories, its topics and timers (refused: the transition fails, the
  node stays unconfigured and the reason is logged and kept in `configure_error`);
* activate: the loop runs; deactivate: it stops (each node says what it does while inactive);
* cleanup: the objects, topics and timers are released (the parameters are kept; while
  unconfigured a change is only checked for type and range, the rest at the next configure);
* shutdown: as cleanup, and the node's process ends.

`autostart` (default true) configures and activates the node as it is built; false leaves it
inactive, configured at once so that refused parameters fail the start
(`ros2 lifecycle set <node> activate` or `PlantNode.start` go on from there). The loop topics
are plain publishers, written the fast way (`fast_io`), gated by the node's state.
"""
from rclpy.lifecycle import LifecycleNode, TransitionCallbackReturn
from rclpy.publisher import Publisher
from rclpy.subscription import Subscription

from mems_control.config.schema import ConfigError

SUCCESS, FAILURE = TransitionCallbackReturn.SUCCESS, TransitionCallbackReturn.FAILURE


class ManagedNode(LifecycleNode):
    """A lifecycle node whose configure makes its topics and timers, and cleanup drops them.

    A subclass builds in `configure_node`, starts and stops in `activate_node` and
    `deactivate_node`, drops its objects in `release_objects`; `active` gates its callbacks.
    """

    def __init__(self, node_name, **kwargs):
        super().__init__(node_name, **kwargs)
        self.finished = False
        self.lifecycle_state = 'unconfigured'
        self.configure_error = None     # the reason the last configure failed
        self.active = False
        self._owned = None              # topics and timers made while configuring
        self._made = []                 # ... and kept until cleanup

    def bring_up(self, activate=True):
        """Configure if unconfigured (ConfigError with the reason if refused); activate."""
        if self.lifecycle_state == 'unconfigured':
            if self.trigger_configure() != SUCCESS:
                raise ConfigError(self.configure_error or f'{self.get_name()}: configure failed')
        if activate and self.lifecycle_state == 'inactive':
            self.trigger_activate()

    # -- lifecycle --------------------------------------------------------------------------
    def on_configure(self, state):
        self._owned = []
        try:
            self.configure_node()
        except Exception as exc:     # ConfigError, ValueError from a factory, anything else
            self.configure_error = str(exc)
            self.get_logger().error(f'configure refused: {exc}')
            self._release()
            return FAILURE
        finally:
            owned, self._owned = self._owned, None
        self._made = owned
        self.configure_error = None
        self.lifecycle_state = 'inactive'
        return super().on_configure(state)

    def on_activate(self, state):
        self.active = True
        self.lifecycle_state = 'active'
        self.activate_node()
        return super().on_activate(state)

    def on_deactivate(self, state):
        self.active = False
        self.lifecycle_state = 'inactive'
        self.deactivate_node()
        return super().on_deactivate(state)

    def on_cleanup(self, state):
        self._release()
        return super().on_cleanup(state)

    def on_shutdown(self, state):
        self.active = False
        self._release()
        self.lifecycle_state = 'finalized'
        self.finish('shutdown')
        return super().on_shutdown(state)

    def configure_node(self):
        """Declare or re-check the parameters, build the objects, topics, timers (override)."""

    def activate_node(self):
        """Start the loop (override)."""

    def deactivate_node(self):
        """Stop the loop (override)."""

    def release_objects(self):
        """Drop the objects built by `configure_node` (override)."""

    def finish(self, reason):
        """End the node's run (the process exits): shutdown (override to say more)."""
        self.finished = True

    def released(self):
        """Forget what the released objects left behind (override)."""

    def _release(self):
        for entity in self._made + (self._owned or []):
            if isinstance(entity, Publisher):
                self.destroy_publisher(entity)
            elif isinstance(entity, Subscription):
                self.destroy_subscription(entity)
            else:
                self.destroy_timer(entity)
        self._made, self._owned = [], None
        self.release_objects()
        self.released()
        self.active = False
        if self.lifecycle_state != 'finalized':
            self.lifecycle_state = 'unconfigured'

    def _track(self, entity):
        if getattr(self, '_owned', None) is not None:
            self._owned.append(entity)
        return entity

    def create_publisher(self, *args, **kwargs):
        """Create a publisher (released by cleanup when made by configure)."""
        return self._track(super().create_publisher(*args, **kwargs))

    def create_subscription(self, *args, **kwargs):
        """Create a subscription (released by cleanup when made by configure)."""
        return self._track(super().create_subscription(*args, **kwargs))

    def create_timer(self, *args, **kwargs):
        """Create a timer (released by cleanup when made by configure)."""
        return self._track(super().create_timer(*args, **kwargs))
