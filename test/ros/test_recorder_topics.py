"""The recorder knows the loop topics' types by name, in any namespace."""
import pytest

from mems_control.loop.start_gate import RECORDED_TOPICS
from mems_control.ros.recorded_topics import LOOP_TOPIC_TYPES, parse_topics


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


def test_the_types_cover_the_loop_topics_the_plant_waits_for():
    """One list of the loop's topics: every one the plant's gate needs has its type here."""
    assert set(LOOP_TOPIC_TYPES) == set(RECORDED_TOPICS)
