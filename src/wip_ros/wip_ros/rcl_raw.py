"""Subscriptions a node takes from itself, outside its executor: the one use of rclpy.impl.

rclpy has no public way to wait on a subscription or take a message from it outside an
executor; its implementation module (``rclpy.impl.implementation_singleton``) has both, and
the observer's period read (wip_ros.sensor_queues), wip-foxglove's forwarding and wip-record's
draining use them through this module only.

``RawSubscription`` is the node's own rcl subscription (remapped, matched and listed by
``ros2 node info`` as any other), not handed to the executor, so that no message wakes the
node; ``take()`` gives the next message's CDR bytes with its DDS reception stamp, and
``RawWaitSet`` waits until one of them has a message. Where rclpy's implementation module
lacks them (``available()`` False: another rclpy), a RawSubscription falls back to a public
``create_subscription(raw=True)`` whose callback queues each message stamped with the time the
executor ran it; there is no RawWaitSet then, and the observer takes each message as it
arrives instead (test/test_rcl_raw.py runs both).
"""
from __future__ import annotations

import time
from collections import deque

try:
    from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
    _IMPL = hasattr(_rclpy, "Subscription") and hasattr(_rclpy, "WaitSet")
except ImportError:          # pragma: no cover (an rclpy without it)
    _rclpy, _IMPL = None, False


def available() -> bool:
    """Return whether subscriptions can be taken from outside the executor."""
    return _IMPL


class RawSubscription:
    """The subscription of msg_type on topic with qos, its messages taken as CDR bytes."""

    def __init__(self, node, msg_type, topic: str, qos, fallback: bool | None = None):
        """fallback: take the messages from the executor (default: where nothing else can)."""
        fallback = not _IMPL if fallback is None else fallback
        self.node, self.msg_type = node, msg_type
        self.fallback = fallback
        self._queue: deque | None = None
        self._sub = self._handle = None
        if fallback:
            self._queue = deque(maxlen=qos.depth or None)
            self._sub = node.create_subscription(
                msg_type, topic, lambda raw: self._queue.append((raw, time.time_ns())), qos,
                raw=True)
            return
        msg_type.__class__.__import_type_support__()
        with node.handle:
            self._handle = _rclpy.Subscription(node.handle, msg_type, topic,
                                               qos.get_c_qos_profile())

    def take(self) -> tuple[bytes, int] | None:
        """Return (CDR bytes, reception stamp ns; 0: none given) of the oldest message, or None."""
        if self._queue is not None:
            return self._queue.popleft() if self._queue else None
        taken = self._handle.take_message(self.msg_type, True)
        return None if taken is None else (taken[0], taken[1]["received_timestamp"])

    def publisher_count(self) -> int:
        return (self._sub or self._handle).get_publisher_count()

    def destroy(self) -> None:
        if self._sub is not None:
            self.node.destroy_subscription(self._sub)
        elif self._handle is not None:
            self._handle.destroy_when_not_in_use()
        self._sub = self._handle = None


class RawWaitSet:
    """A wait set of RawSubscriptions (none of them a fallback)."""

    def __init__(self, node, subs: list):
        if not subs or any(s.fallback for s in subs):
            raise ValueError("RawWaitSet: subscriptions taken outside the executor only")
        self._handles = [s._handle for s in subs]
        self._ws = _rclpy.WaitSet(len(subs), 0, 0, 0, 0, 0, node.context.handle)

    def wait(self, timeout_ns: int) -> None:
        """Return once any of the subscriptions has a message, or after timeout_ns."""
        ws = self._ws
        ws.clear_entities()
        for h in self._handles:
            ws.add_subscription(h)
        ws.wait(timeout_ns)

    def destroy(self) -> None:
        self._ws.destroy_when_not_in_use()


def take_queued(sub, msg_type) -> bytes | None:
    """Return the CDR bytes of the next message queued on an executor's raw subscription.

    A callback that drains its subscription saves an executor pass per message; None where
    that cannot be had (then each message comes in its own callback).
    """
    if not _IMPL:
        return None
    with sub.handle:
        taken = sub.handle.take_message(msg_type, True)
    return None if taken is None else taken[0]
