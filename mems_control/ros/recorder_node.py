"""The `recorder` node: writes the loop's topics to a rosbag2 bag.

Subscribes every topic of `topics` (default: all loop topics — measurement, voltage_command,
state_estimate, setpoint, true_state, /diagnostics, clock). Relative names resolve in the
node's namespace (`--ros-args -r __ns:=/dev1` records /dev1/measurement … /dev1/clock, and the
absolute /diagnostics). The subscriptions are raw (`raw=True`): the CDR bytes are stored as
received, never decoded and re-encoded, with the topic's type, type hash and the QoS profiles
its publishers offer (`offered_qos_profiles`). A topic enters the bag with its first message;
an entry `name:pkg/msg/Type` fixes a type, otherwise another topic is subscribed once the
graph shows its type.

With `clock_last` (the default) `clock` is subscribed only once every other loop topic it
records has a publisher matched (`loop.start_gate.clock_waits_for`; a topic of the user's
that never publishes holds nothing): a lockstep plant waiting for this recorder
(`wait_for_recorder`, which needs the recorder on every loop topic) then starts only once the
recorder has matched the estimator's and the controller's publishers, which on a busy
machine came seconds after the plant saw the recorder on the graph. With use_sim_time rclpy
subscribes `clock` itself, so the plant's gate no longer waits for that (a warning says so).

The bag is rosbag2 metadata version 9 (`mems_control.ros.bag_writer`: MCAP by default,
`storage:=sqlite3` as option), timestamps = receive time of the node's clock (wall time, or
/clock with use_sim_time). Every `flush_period` wall seconds the data go to disk and
metadata.yaml is refreshed: a recorder killed with SIGKILL leaves a bag readable up to that
point; SIGINT/SIGTERM close it completely (summary, metadata).

    ros2 run mems_control mems_recorder --ros-args -p output:=run1 [-p storage:=sqlite3]
"""
import os
import time

from rclpy.clock import Clock, ClockType
from rclpy.node import Node

from mems_control.ros.runtime import main_for
from mems_control.config.schema import ConfigError, Param
from mems_control.ros.parameters import ParameterSet
from mems_control.loop.start_gate import clock_waits_for, loop_topic
from mems_control.ros.recorded_topics import (CLOCK_TYPE, DEFAULT_TOPICS, message_class,
                                              parse_topics, qos_dict)
from mems_control.ros.ros_io import loop_qos

STORAGE_CHOICES = ('mcap', 'sqlite3')


def recorder_params():
    return [
        Param('output', '', 'Bag directory to create (default rosbag2_<date>-<time> in the '
              'working directory); it must not exist.', 'str', read_only=True),
        Param('storage', 'mcap', 'rosbag2 storage plugin.', 'str', choices=STORAGE_CHOICES,
              read_only=True),
        Param('topics', list(DEFAULT_TOPICS), 'Topics to record; relative names resolve in '
              "the node's namespace; 'name:pkg/msg/Type' fixes the type.", 'str_list',
              read_only=True),
        Param('reliable', True, 'Reliable QoS on the subscriptions (else best effort).', 'bool',
              read_only=True),
        Param('depth', 1000, 'Subscription queue depth.', 'int', lo=1, hi=1000000,
              read_only=True),
        Param('clock_last', True, 'Subscribe clock only once every other recorded loop topic '
              'has a publisher (a plant waiting for this recorder then records from sample 0).',
              'bool', read_only=True),
        Param('flush_period', 1.0, 'Wall seconds between checkpoints to disk (0: at close '
              'only, and at every full 1 MiB chunk).', lo=0.0, hi=3600.0, read_only=True),
    ]


class _Topic:
    __slots__ = ('name', 'msgtype', 'sub', 'conn', 'count')

    def __init__(self, name, msgtype):
        self.name, self.msgtype = name, msgtype
        self.sub = self.conn = None
        self.count = 0


class RecorderNode(Node):
    """Raw subscriptions → `BagWriter`; `close()` (or destroy_node) ends the bag."""

    def __init__(self, node_name='recorder', **kwargs):
        # the parameter file's names declared at once: ParameterSet refuses unknown ones
        super().__init__(node_name, automatically_declare_parameters_from_overrides=True,
                         **kwargs)
        self.writer = None
        self.write_errors = 0
        self.params = ParameterSet(self, recorder_params(), self._validate)
        v = self.params.values
        from rosbags.typesys import Stores, get_typestore

        from mems_control.ros.bag_writer import BagWriter
        self.typestore = get_typestore(Stores.ROS2_JAZZY)
        self.qos = loop_qos(v['reliable'], depth=v['depth'])
        self.topics = {}
        for name, msgtype in parse_topics(v['topics']):
            resolved = self.resolve_topic_name(name)
            self.topics[resolved] = _Topic(resolved, msgtype)
        self.bag_path = os.path.abspath(
            v['output'] or time.strftime('rosbag2_%Y_%m_%d-%H_%M_%S'))
        if os.path.exists(self.bag_path):
            raise ConfigError(f'recorder output {self.bag_path} exists already: rosbag2 bags '
                              'are never overwritten')
        try:
            self.writer = BagWriter(self.bag_path, v['storage'], self.typestore)
            self.writer.set_custom_data('recorded_by', 'mems_control mems_recorder')
            self.writer.open()
        except Exception as exc:  # OSError, sqlite3.Error
            raise ConfigError(f'cannot create bag {self.bag_path}: {exc}') from None
        self._held = [t for t in self.topics.values() if v['clock_last'] and len(self.topics) > 1
                      and t.msgtype == CLOCK_TYPE and loop_topic(t.name) == 'clock']
        for topic in self.topics.values():
            if topic.msgtype and topic not in self._held:
                self._subscribe(topic)
        if any(t.msgtype is None for t in self.topics.values()):
            self._discovery = self.create_timer(0.5, self._discover)
        if self._held:      # on a steady clock: ROS time stands still before /clock comes
            self._hold = self.create_timer(0.05, self._release_clock,
                                           clock=Clock(clock_type=ClockType.STEADY_TIME))
            if self.get_parameter('use_sim_time').value:
                self.get_logger().warning('use_sim_time subscribes clock already: a plant '
                                          'waiting for this recorder may start before it has '
                                          "matched the loop's publishers")
        if v['flush_period'] > 0:
            self.create_timer(v['flush_period'], self.checkpoint)
        self.get_logger().info(f'recording {len(self.topics)} topics to {self.bag_path}')

    # -- parameters -------------------------------------------------------------------------
    def _validate(self, v):
        topics = parse_topics(v['topics'])
        for name, msgtype in topics:
            if msgtype:
                self._check_type(msgtype)
        if self.writer is not None:
            raise ValueError('the recorder parameters are fixed once it runs')

    def _check_type(self, msgtype):
        message_class(msgtype)
        from rosbags.typesys import Stores, get_typestore
        store = getattr(self, 'typestore', None) or get_typestore(Stores.ROS2_JAZZY)
        if msgtype not in store.fielddefs:
            raise ValueError(f'message type {msgtype!r} is unknown to the rosbags Jazzy '
                             'typestore: its definition cannot be written to the bag')

    # -- subscriptions ----------------------------------------------------------------------
    def _subscribe(self, topic):
        self._check_type(topic.msgtype)
        topic.sub = self.create_subscription(message_class(topic.msgtype), topic.name,
                                             self._writer_for(topic), self.qos, raw=True)

    def _discover(self):
        known = dict(self.get_topic_names_and_types())
        for topic in self.topics.values():
            if topic.msgtype is None and known.get(topic.name):
                msgtype = known[topic.name][0]
                try:
                    topic.msgtype = msgtype
                    self._subscribe(topic)
                    self.get_logger().info(f'recording {topic.name} ({msgtype})')
                except ValueError as exc:
                    topic.msgtype = ''
                    self.get_logger().error(f'cannot record {topic.name}: {exc}')
        if all(t.msgtype is not None for t in self.topics.values()):
            self.destroy_timer(self._discovery)

    def _release_clock(self):
        """Subscribe the held clock once every other loop topic has a publisher matched."""
        waiting = clock_waits_for({t.name: t.sub and t.sub.get_publisher_count()
                                   for t in self.topics.values() if t not in self._held})
        if waiting:
            self.get_logger().info(f'{", ".join(h.name for h in self._held)} waits for '
                                   f'publishers on {", ".join(waiting)}',
                                   throttle_duration_sec=5.0)
            return
        for topic in self._held:
            self._subscribe(topic)
        self._held = []
        self.destroy_timer(self._hold)

    def _writer_for(self, topic):
        def write(data):
            if self.writer is None:
                return
            try:
                if topic.conn is None:
                    topic.conn = self.writer.add_connection(
                        topic.name, topic.msgtype, self._offered_qos(topic.name))
                self.writer.write(topic.conn, self.get_clock().now().nanoseconds, data)
                topic.count += 1
            except Exception as exc:  # disk full, …: keep the node alive, report it
                self.write_errors += 1
                self.get_logger().error(f'cannot write {topic.name} to the bag: {exc}',
                                        throttle_duration_sec=2.0)
        return write

    def _offered_qos(self, name):
        infos = self.get_publishers_info_by_topic(name)
        if not infos:                     # the publisher left already: our own profile
            return [qos_dict(self.qos)]
        return [qos_dict(i.qos_profile) for i in infos]

    # -- state ------------------------------------------------------------------------------
    def connected(self, publishers=None):
        """Return True when every topic has a subscription matched to its publishers.

        `publishers`: {resolved or given name: minimum count}, default 1 each.
        """
        want = {self.resolve_topic_name(k): n for k, n in (publishers or {}).items()}
        return all(t.sub is not None and t.sub.get_publisher_count() >= want.get(t.name, 1)
                   for t in self.topics.values())

    def counts(self):
        """Messages written per resolved topic name."""
        return {t.name: t.count for t in self.topics.values()}

    def checkpoint(self):
        if self.writer is not None:
            try:
                self.writer.checkpoint()
            except Exception as exc:
                self.write_errors += 1
                self.get_logger().error(f'bag checkpoint failed: {exc}',
                                        throttle_duration_sec=2.0)

    def close(self):
        """Finish the bag (summary, metadata.yaml); later messages are dropped."""
        writer, self.writer = self.writer, None
        if writer is not None:
            writer.close()
            self.get_logger().info(f'bag {self.bag_path} closed: '
                                   f'{sum(self.counts().values())} messages')

    def destroy_node(self):
        self.close()
        return super().destroy_node()


def main(argv=None):
    return main_for(lambda context: RecorderNode(context=context),
                    'MEMS loop recorder node (rosbag2 bags)', argv, kernels=False)


if __name__ == '__main__':
    main()
