"""What the recorder records: the loop topics' types, the `topics` entries, QoS as metadata.

`parse_topics` reads the recorder's `topics` parameter; a loop topic is known by its last
name (`loop.start_gate.loop_topic`, where the rule of the recorder's `clock_last` is too).
"""
import importlib

from mems_control.loop.start_gate import loop_topic
from mems_control.ros.ros_io import NS_PER_S

# Topic (as the loop nodes name it) -> message type: the topics of start_gate.RECORDED_TOPICS.
LOOP_TOPIC_TYPES = {
    'measurement': 'sensor_msgs/msg/JointState',
    'voltage_command': 'sensor_msgs/msg/JointState',
    'state_estimate': 'sensor_msgs/msg/JointState',
    'setpoint': 'sensor_msgs/msg/JointState',
    'true_state': 'sensor_msgs/msg/JointState',
    '/diagnostics': 'diagnostic_msgs/msg/DiagnosticArray',
    'clock': 'rosgraph_msgs/msg/Clock',
}
DEFAULT_TOPICS = tuple(LOOP_TOPIC_TYPES)
CLOCK_TYPE = LOOP_TOPIC_TYPES['clock']


def parse_topics(entries):
    """[(topic, type or None)] from 'topic' / 'topic:pkg/msg/Type' entries; ValueError if bad.

    A loop topic's type is known by its last name, in any namespace ('/clock', '/dev1/clock').
    """
    out, seen = [], set()
    for entry in entries:
        name, sep, msgtype = entry.partition(':')
        name = name.strip()
        if not name:
            raise ValueError(f'topics: empty topic name in {entry!r}')
        if sep and msgtype.count('/') != 2:
            raise ValueError(f'topics: type of {entry!r} must read pkg/msg/Type')
        if name in seen:
            raise ValueError(f'topics: {name!r} listed twice')
        seen.add(name)
        known = LOOP_TOPIC_TYPES.get(loop_topic(name))
        out.append((name, msgtype.strip() if sep else known))
    return out


def message_class(msgtype):
    """Return the rclpy message class of 'pkg/msg/Type'."""
    pkg, _, name = msgtype.split('/')
    try:
        return getattr(importlib.import_module(f'{pkg}.msg'), name)
    except (ImportError, AttributeError):
        raise ValueError(f'message type {msgtype!r} is not installed') from None


def qos_dict(profile):
    """Return an rclpy QoSProfile as the rosbag2 (version 9) metadata lists offered profiles."""
    def dur(d):
        ns = d.nanoseconds
        return {'sec': ns // NS_PER_S, 'nsec': ns % NS_PER_S}

    def name(policy):
        return getattr(policy, 'name', 'unknown').lower()

    return {'history': name(profile.history), 'depth': int(profile.depth),
            'reliability': name(profile.reliability), 'durability': name(profile.durability),
            'deadline': dur(profile.deadline), 'lifespan': dur(profile.lifespan),
            'liveliness': name(profile.liveliness),
            'liveliness_lease_duration': dur(profile.liveliness_lease_duration),
            'avoid_ros_namespace_conventions': bool(profile.avoid_ros_namespace_conventions)}
