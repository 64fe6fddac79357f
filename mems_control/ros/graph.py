"""What a loop node asks the ROS graph: are the loop and the recorder there (`loop.start_gate`)."""
from mems_control.loop.start_gate import (full_name, missing_recorder_topics,
                                          unlinked_loop_topics, unmatched_publishers)


def recorder_missing(node, name, own_publishers):
    """Return (the recorder's full name, the sorted topics it or a publisher still lacks).

    `name`: the recorder node's name (in `node`'s namespace, or fully qualified);
    `own_publishers`: {topic: publisher} of `node`, which must have matched every
    subscriber the graph shows on its topic.
    """
    recorder = full_name(name, node.get_namespace())

    def subscribers_of(topic):
        return {full_name(i.node_name, i.node_namespace)
                for i in node.get_subscriptions_info_by_topic(node.resolve_topic_name(topic))}
    missing = missing_recorder_topics(recorder, subscribers_of)
    missing += unmatched_publishers({t: (pub.get_subscription_count(), node.count_subscribers(t))
                                     for t, pub in own_publishers.items()})
    return recorder, sorted(set(missing))


def loop_unlinked(node):
    """Return the estimator/controller links of `node`'s device the graph lacks (sorted)."""
    graph = {t: (node.count_publishers(t), node.count_subscribers(t))
             for t in ('state_estimate', 'voltage_command')}
    return sorted(unlinked_loop_topics(graph))
