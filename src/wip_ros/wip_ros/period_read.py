"""When the realtime observer reads its sensor topics: once per control period. No ROS import.

Taking each message as it arrives costs the node a wake-up and the build of a Python message
per message, several times its own work on it (docs/measurements.md). Read per period instead,
the messages queue in DDS between control instants (the newest ``ros.sensor_queue_depth`` per
topic), and the node is woken once per control period, by one timer (the observer node's
PeriodReader.read_period, wip_observer_node.reader):

1. ``pre_read_ns`` before control instant t_k, to take the backlog, so that little is left to
   take at t_k, where the estimate waits for it; it then sleeps until shortly before t_k, so
   that a timer late by up to most of pre_read_ns costs the estimate nothing;
2. then to take what queued since, and, while t_k is not estimated, to wait for further
   arrivals, at most until t_k + max_wait (then the front end estimates t_k with what it has,
   ControlClock.due): the estimate goes out when it would have on arrival, and between two
   periods nothing wakes the node.

Each read handles the messages in order of arrival, each with its own arrival time (the DDS
reception stamp), so the fusion front end decides late, out of order and ready exactly as it
would have taking the messages one by one (test/test_period_read.py).

A topic that gives a whole queue in one read may have lost messages to it (DDS drops the
oldest): counted per topic (``full``).
"""
from __future__ import annotations

from collections import Counter

# Past t_k + max_wait, so that the front end's own test (model time) has passed too.
MARGIN_NS = 100_000


class PeriodRead:
    """The read schedule of one observer: wake-up phase, how long to wait, arrival order.

    Times are wall-clock ns on the clock of the arrival stamps.
    """

    def __init__(self, period_ns: int, max_wait_ns: int, depth: int):
        if period_ns <= 0 or max_wait_ns < 0 or depth < 1:
            raise ValueError(f"PeriodRead: period {period_ns} ns, max_wait {max_wait_ns} ns, "
                             f"depth {depth}")
        self.period_ns = period_ns
        self.max_wait_ns = max_wait_ns
        self.depth = depth
        # A read of the backlog this long before each instant, so that the read at the
        # instant, which the estimate waits for, has about a sensor period's messages left.
        self.pre_read_ns = period_ns // 8
        self.full: Counter = Counter()      # role -> reads that found its queue full
        self.last_full: list = []           # the roles whose queue the last read found full
        self.reads = 0                      # reads (a wake-up or a further arrival)
        self.messages = 0

    def wait_ns(self, instant_ns: int | None, now_ns: int) -> int:
        """Return how long to wait now for arrivals towards the instant at instant_ns (0: stop).

        instant_ns: the wall time of the next control instant not yet estimated, None while
        the clock has no anchor. A wake-up more than half a period before it (a timer early,
        or the clock skipped ahead) does not wait: the next one will.
        """
        if instant_ns is None or instant_ns - now_ns > self.period_ns // 2:
            return 0
        return max(0, instant_ns + self.max_wait_ns + MARGIN_NS - now_ns)

    def merged(self, batches: dict) -> list:
        """Return [(arrival_ns, role, message)] of every batch, in order of arrival.

        batches: role -> [(arrival_ns, message)] as taken from its queue (ties keep the order
        of the roles, then of the queue).
        """
        self.reads += 1
        out = []
        self.last_full = [role for role, got in batches.items() if len(got) >= self.depth]
        self.full.update(self.last_full)
        for role, got in batches.items():
            out.extend((ns, role, m) for ns, m in got)
        self.messages += len(out)
        if len(batches) > 1:
            out.sort(key=_arrival)
        return out

    def diagnostics(self, names: dict) -> dict:
        """Return the counters; names: role -> the topic name the keys carry."""
        return {"sensor_reads": self.reads, "sensor_messages_read": self.messages,
                **{f"{names[role]}.queue_full": n for role, n in sorted(self.full.items())}}


def delay_to_phase(at_ns: int, now_ns: int, period_ns: int) -> int:
    """Return the delay (ns, in (0, period]) from now to the next at + k period."""
    return (at_ns - now_ns) % period_ns or period_ns


def _arrival(item) -> int:
    return item[0]
