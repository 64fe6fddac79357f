"""The recorder knows the loop topics' types by name, in any namespace."""
import pytest

from mems_control.ros.recorder_node import parse_topics


def test_loop_topic_types_are_known_by_their_last_name():
    """'/clock' and '/dev1/clock' are the loop's Clock; an unknown name waits for the graph."""
    got = dict(parse_topics(['clock', '/clock', '/dev1/measurement', '/diagnostics', 'other',
                             'x:std_msgs/msg/String']))
    assert got['clock'] == got['/clock'] == 'rosgraph_msgs/msg/Clock'
    assert got['/dev1/measurement'] == 'sensor_msgs/msg/JointState'
    assert got['/diagnostics'] == 'diagnostic_msgs/msg/DiagnosticArray'
    assert got['other'] is None and got['x'] == 'std_msgs/msg/String'


def test_a_topic_listed_twice_is_refused():
    """The same name twice is a configuration error, not two subscriptions."""
    with pytest.raises(ValueError, match='listed twice'):
        parse_topics(['clock', 'clock'])
