"""The plant's start gate: its loop and a recorder (no ROS)."""
from mems_control.loop.start_gate import (RECORDED_TOPICS, clock_waits_for, full_name,
                                          loop_topic, missing_recorder_topics,
                                          plant_links_missing, unlinked_loop_topics,
                                          unmatched_publishers)


def test_full_names():
    assert full_name('recorder', '/') == '/recorder'
    assert full_name('recorder', '/dev1') == '/dev1/recorder'
    assert full_name('/rec/recorder', '/dev1') == '/rec/recorder'


def test_the_gate_opens_when_the_recorder_has_every_topic():
    graph = {t: {'/dev1/estimator'} for t in RECORDED_TOPICS}
    assert missing_recorder_topics('/dev1/recorder', graph.get) == list(RECORDED_TOPICS)
    for t in RECORDED_TOPICS[:-1]:
        graph[t].add('/dev1/recorder')
    assert missing_recorder_topics('/dev1/recorder', graph.get) == ['/diagnostics']
    graph['/diagnostics'].add('/recorder')          # another device's recorder: not ours
    assert missing_recorder_topics('/dev1/recorder', graph.get) == ['/diagnostics']
    graph['/diagnostics'].add('/dev1/recorder')
    assert missing_recorder_topics('/dev1/recorder', graph.get) == []


def test_unmatched_publishers():
    assert unmatched_publishers({'measurement': (1, 2), 'clock': (2, 2)}) == ['measurement']
    assert unmatched_publishers({'measurement': (2, 2)}) == []


def test_the_estimator_controller_link_is_required_once_an_estimator_publishes():
    """Sample 0 waits for the controller on state_estimate and the estimator on commands."""
    assert unlinked_loop_topics({'state_estimate': (0, 0), 'voltage_command': (1, 1)}) == []
    assert unlinked_loop_topics({'state_estimate': (1, 0), 'voltage_command': (1, 1)}) == [
        'state_estimate', 'voltage_command']
    assert unlinked_loop_topics({'state_estimate': (1, 1), 'voltage_command': (1, 1)}) == [
        'voltage_command']
    assert unlinked_loop_topics({'state_estimate': (1, 0), 'voltage_command': (1, 2)}) == [
        'state_estimate']
    assert unlinked_loop_topics({'state_estimate': (1, 1), 'voltage_command': (1, 2)}) == []


def test_a_recorder_alone_does_not_open_the_plant_gate():
    """With a recorder expected, measurement and clock need the loop's nodes beside it."""
    assert plant_links_missing(1, 0, 1, recorder=False) == []
    assert plant_links_missing(0, 0, 1, recorder=False) == ['measurement']
    assert plant_links_missing(1, 0, 0, recorder=False) == ['voltage_command']
    assert plant_links_missing(1, 1, 1, recorder=True) == ['clock', 'measurement']
    assert plant_links_missing(2, 2, 1, recorder=True) == ['clock']
    assert plant_links_missing(2, 3, 1, recorder=True) == []


def test_a_loop_topic_is_known_by_its_last_name():
    assert [loop_topic(n) for n in ('clock', '/clock', '/dev1/clock', '/diagnostics',
                                    '/dev1/diagnostics', 'other')] == [
        'clock', 'clock', 'clock', '/diagnostics', None, None]


def test_the_clock_waits_only_for_loop_topics_without_a_publisher():
    """Loop topics (any namespace) without a matched publisher hold the clock; others never."""
    matched = {'/dev1/measurement': 1, '/dev1/state_estimate': 0, '/dev1/setpoint': None,
               '/diagnostics': 2, '/dev1/clock': 0, '/never_published': 0, '/other': None}
    assert clock_waits_for(matched) == ['/dev1/setpoint', '/dev1/state_estimate']
    matched.update({'/dev1/state_estimate': 1, '/dev1/setpoint': 3})
    assert clock_waits_for(matched) == []
