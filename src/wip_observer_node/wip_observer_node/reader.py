"""The realtime observer's read per control period (ros.sensor_read 'period'), without rclpy.

wip_ros.period_read says when and how long to read; PeriodReader is the loop that follows it
over the node's queues (wip_ros.sensor_queues: take() gives each topic's messages with their
DDS reception stamps, wait(ns) blocks until one arrives). The node calls ``read_period`` and,
for a Kalman filter, ``read_ahead`` from timers in the control instants' phase (``phases``),
and ``read_sensors`` from an unphased one until the first message anchors the instants.
test/test_period_read.py runs it on a simulated stream against reading on arrival.
"""
from __future__ import annotations

import time

from wip_ros import topics

# The read per period sleeps until this long before the instant (time.sleep overshoots by
# 0.15 ms typically, 0.9 ms at p99 here).
WAKE_EARLY_NS = 1_000_000


class PeriodReader:
    """The loop over the queues, handing each message over at its arrival.

    take_sensor(role, msg, now) and take_command(msg, now) hand over one message each;
    estimate_due(now) estimates what is due; now_ns() is the clock of the reception stamps.
    """

    def __init__(self, bridge, period_read, queues, command_queue, take_sensor, take_command,
                 estimate_due, now_ns, rejects, names: dict, sleep=time.sleep):
        self.bridge, self.pr, self.queues, self.command_queue = (bridge, period_read, queues,
                                                                 command_queue)
        self.take_sensor, self.take_command = take_sensor, take_command
        self.estimate_due, self.now_ns, self.sleep = estimate_due, now_ns, sleep
        self.rejects, self.names = rejects, names

    def stop(self) -> None:
        """Forget the queues (deactivated): a timer that still fires reads nothing."""
        self.queues = self.command_queue = None

    def phases(self) -> list:
        """Return (at_ns, callback) of each timer once per control period, from first_ns on.

        read_period, period_read.pre_read_ns before each instant, and for a Kalman filter
        read_ahead half a period before: its work grows with the samples, half of it is done
        mid-period.
        """
        b = self.bridge
        out = [(b.first_ns - self.pr.pre_read_ns, self.read_period)]
        if b.fuses_ahead:
            out.append((b.first_ns - b.period_ns // 2, self.read_ahead))
        return out

    def read_sensors(self) -> None:
        """Read the queued messages at a control instant, then wait for its own.

        wip_ros.period_read says how long; each message is handled at its arrival time.
        """
        b, pr = self.bridge, self.pr
        while self.queues is not None:
            self.read_queued()
            now = self.now_ns()
            self.estimate_due(now)
            wait = pr.wait_ns(b.next_instant_ns(), now)
            if not wait:
                break
            self.queues.wait(wait)

    def read_ahead(self) -> bool:
        """Read and fuse the backlog without waiting; False if the node was deactivated."""
        if self.queues is None:
            return False
        self.read_queued()
        now = self.now_ns()
        self.estimate_due(now)
        self.bridge.fuse_ready(now)
        return True

    def read_period(self) -> None:
        """Read and fuse the backlog pre_read_ns before a control instant, then the instant's.

        Between the two it sleeps until WAKE_EARLY_NS before the instant: one timer per period,
        whose call may be late by up to pre_read_ns - WAKE_EARLY_NS at no cost to the latency.
        """
        if not self.read_ahead():
            return
        rest = self.bridge.next_instant_ns() - WAKE_EARLY_NS - self.now_ns()
        if 0 < rest <= self.pr.pre_read_ns:
            self.sleep(rest * 1e-9)
        self.read_sensors()

    def read_queued(self) -> None:
        """Hand over every queued message in order of arrival, estimating as they make due."""
        b, pr, take = self.bridge, self.pr, self.take_sensor
        batches = self.queues.take()
        if self.command_queue is not None:
            batches.update(self.command_queue.take())
        for now, role, msg in pr.merged(batches):
            if role == "command":
                self.take_command(msg, now)
                continue
            take(role, msg, now)
            if now >= b.due_from_ns:
                self.estimate_due(now)
        for role in pr.last_full:
            self.rejects.reject("sensor_queue_full", f"{self.names.get(role, topics.COMMAND)}: "
                                f"{pr.depth} messages in one read, older ones may be lost "
                                "(ros.sensor_queue_depth)")
