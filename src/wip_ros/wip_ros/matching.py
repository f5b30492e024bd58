"""The lockstep start-up rule every publisher of the loop follows; no ROS import.

A reliable VOLATILE publisher does not resend what it published before a reader matched, so
in lockstep each node waits, before the loop can start, until its publishers have matched
every subscription the graph shows for their topics: a recorder started before the run (in
another shell, without ros.recorders) then gets every message, t = 0 included. The plant waits
for its own topics; the observer and the PID subscribe to their inputs only then, and the
plant waits for those subscriptions. test/test_matching.py checks the rule alone;
test/test_recipes.py runs it over DDS.
"""
from __future__ import annotations


def unmatched(topics) -> str | None:
    """Return the first topic with a subscription on the graph its publisher has not matched.

    topics: (name, subscriptions on the graph, subscriptions matched) per published topic.
    """
    for name, seen, matched in topics:
        if matched < seen:
            return f"{seen - matched} subscription(s) of {name} seen on the graph (a recorder)"
    return None


def graph_counts(node, publishers) -> list:
    """(name, subscriptions on node's graph, matched) of each publisher (None ones left out)."""
    return [(p.topic_name, node.count_subscribers(p.topic_name), p.get_subscription_count())
            for p in publishers if p is not None]
