"""When the plant may publish sample 0: every subscriber it must not miss is there (no ROS).

Without a recorder the plant starts once its loop is connected (an estimator subscribes
`measurement`, a controller publishes `voltage_command`). With `wait_for_recorder` it also
waits until that node subscribes every recorded loop topic (`RECORDED_TOPICS`, as the graph
shows them) and the plant's own publishers have matched every subscriber the graph shows, so
that a recorder started after the plant still records from sample 0.
"""
RECORDED_TOPICS = ('measurement', 'true_state', 'clock', 'state_estimate', 'setpoint',
                   'voltage_command', '/diagnostics')


def full_name(name, namespace):
    """Return the fully qualified node name of `name` ('rec' in '/dev1': '/dev1/rec')."""
    if name.startswith('/'):
        return name
    return f'{namespace.rstrip("/")}/{name}'


def missing_recorder_topics(recorder, subscribers_of, topics=RECORDED_TOPICS):
    """Return the topics that `recorder` (fully qualified) does not subscribe yet.

    `subscribers_of(topic)` gives the fully qualified names of a topic's subscribing nodes.
    """
    return [t for t in topics if recorder not in subscribers_of(t)]


def unmatched_publishers(counts):
    """Return the topics whose publisher has matched fewer subscribers than the graph shows.

    `counts`: {topic: (matched subscriptions, subscriptions in the graph)}.
    """
    return [t for t, (matched, seen) in counts.items() if matched < seen]
