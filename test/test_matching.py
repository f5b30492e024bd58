"""wip_ros.matching: the lockstep start-up rule of every publisher of the loop, without DDS."""
from wip_ros.matching import graph_counts, unmatched


class Pub:
    def __init__(self, topic, matched):
        self.topic_name, self.matched = topic, matched

    def get_subscription_count(self):
        return self.matched


class Graph:
    def __init__(self, subscriptions):
        self.subscriptions = subscriptions

    def count_subscribers(self, topic):
        return self.subscriptions[topic]


def test_a_subscription_seen_but_not_matched_holds_the_start():
    node = Graph({"/wip/estimate": 2, "/wip/estimate/covariance": 1})
    # The PID matched, a recorder on the graph not yet: wait, naming the topic.
    counts = graph_counts(node, [Pub("/wip/estimate", 1), Pub("/wip/estimate/covariance", 1),
                                 None])
    assert counts == [("/wip/estimate", 2, 1), ("/wip/estimate/covariance", 1, 1)]
    assert unmatched(counts) == "1 subscription(s) of /wip/estimate seen on the graph (a recorder)"
    # Matched every one (matching may run ahead of the graph's count): go.
    assert unmatched(graph_counts(node, [Pub("/wip/estimate", 2),
                                         Pub("/wip/estimate/covariance", 2)])) is None
    assert unmatched([]) is None
