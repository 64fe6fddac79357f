"""The recorder knows the loop topics' types by name, in any namespace."""
import pytest

from mems_control.ros.recorded_topics import clock_waits_for, parse_topics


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


def test_the_clock_waits_only_for_loop_topics_without_a_publisher():
    """Loop topics (any namespace) without a matched publisher hold the clock; others never."""
    matched = {'/dev1/measurement': 1, '/dev1/state_estimate': 0, '/dev1/setpoint': None,
               '/diagnostics': 2, '/dev1/clock': 0, '/never_published': 0, '/other': None}
    assert clock_waits_for(matched) == ['/dev1/setpoint', '/dev1/state_estimate']
    matched.update({'/dev1/state_estimate': 1, '/dev1/setpoint': 3})
    assert clock_waits_for(matched) == []
