"""The plant's start gate for a recorder (no ROS)."""
from mems_control.loop.start_gate import (RECORDED_TOPICS, full_name, missing_recorder_topics,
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
