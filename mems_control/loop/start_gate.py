"""When the plant may publish sample 0: every subscriber it must not miss is there (no ROS).

Without a recorder the plant starts once its loop is connected (`plant_links_missing`): an
estimator subscribes `measurement` and a controller publishes `voltage_command`; once the
graph shows an estimator publishing `state_estimate`, a controller must subscribe it and the
estimator `voltage_command` too (`unlinked_loop_topics`), else the first estimate could go
out before the controller is there and sample 0 would wait `lockstep_timeout` and be held.

With `wait_for_recorder` the recorder alone must not open the gate: `measurement` needs the
estimator beside it and `clock` the estimator and the controller; the plant also waits until
that node subscribes every recorded loop topic (`RECORDED_TOPICS`, as the graph shows them)
and its own publishers have matched every subscriber the graph shows, so that a recorder
started after the plant still records from sample 0. The graph cannot show whether the
recorder has matched the estimator's and the controller's publishers: `mems_recorder` takes
`clock` only once it has (its `clock_last`), so waiting for it on `clock` waits for that.
"""
RECORDED_TOPICS = ('measurement', 'true_state', 'clock', 'state_estimate', 'setpoint',
                   'voltage_command', '/diagnostics')


def full_name(name, namespace):
    """Return the fully qualified node name of `name` ('rec' in '/dev1': '/dev1/rec')."""
    if name.startswith('/'):
        return name
    return f'{namespace.rstrip("/")}/{name}'


def loop_topic(name):
    """Return the loop topic a resolved or given name is ('/dev1/clock': 'clock'), or None."""
    if name in RECORDED_TOPICS:
        return name
    last = name.rsplit('/', 1)[-1]
    return last if last in RECORDED_TOPICS else None


def clock_waits_for(matched):
    """Return the loop topics a recorder's clock still waits for (sorted names).

    The recorder's side of the gate: it subscribes `clock` last, once each other loop topic
    it records has a publisher matched. `matched`: {resolved name: publishers its
    subscription has matched, None without one}. Only the loop's own topics count (a topic
    of the user's that never publishes holds nothing), the clock itself excepted.
    """
    return sorted(name for name, n in matched.items()
                  if loop_topic(name) not in (None, 'clock') and not n)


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


def unlinked_loop_topics(graph):
    """Return the links between estimator and controller the graph does not show yet.

    `graph`: {topic: (publishers, subscribers)} as the ROS graph counts them, the plant's own
    `voltage_command` subscription included. Nothing is required before an estimator
    publishes `state_estimate` (a plant driven by another node, as in tests).
    """
    if graph['state_estimate'][0] == 0:
        return []
    missing = []
    if graph['state_estimate'][1] == 0:
        missing.append('state_estimate')
    if graph['voltage_command'][1] < 2:        # the plant and the estimator
        missing.append('voltage_command')
    return missing


def plant_links_missing(measurement_matched, clock_matched, command_publishers, recorder):
    """Return the plant's own links that are not matched yet (sorted topic names).

    `measurement_matched`, `clock_matched`: subscriptions the plant's publishers have
    matched; `command_publishers`: publishers its `voltage_command` subscription has matched;
    `recorder`: a recorder is expected. Without one a single estimator on `measurement` opens
    the gate (a test may drive the plant with one node); with one, the estimator and the
    controller on `clock` and the estimator on `measurement` are needed beside it.
    """
    need = {'measurement': 2, 'clock': 3} if recorder else {'measurement': 1, 'clock': 0}
    missing = [t for t, n in (('measurement', measurement_matched), ('clock', clock_matched))
               if n < need[t]]
    if command_publishers < 1:
        missing.append('voltage_command')
    return sorted(missing)
