"""Sensor subscriptions the node reads itself, per control period (wip_ros.period_read).

They are the node's own rcl subscriptions (wip_ros.rcl_raw: remapped and matched as any
other, listed by ``ros2 node info``), kept out of the executor so that no message wakes the
node: a wait set of their own is waited on only while a control instant waits for its
messages. Each message is
taken as its serialized bytes with its DDS reception stamp, and built by rosbags' generated
CDR deserializer, a third of the cost of rclpy's Python message (benchmarks/bench_receive.py);
a message rosbags refuses is built by rclpy's typesupport instead (counted).
"""
from __future__ import annotations

import time

from rclpy.qos import QoSProfile
from rclpy.serialization import deserialize_message
from rosbags.typesys import Stores, get_typestore

from .rcl_raw import RawSubscription, RawWaitSet


def type_name(msg_type) -> str:
    """Return 'pkg/msg/Name' of an rclpy message class."""
    return f"{msg_type.__module__.split('.')[0]}/msg/{msg_type.__name__}"


class SensorQueues:
    """The subscriptions of roles {role: (message type, topic)} with qos at depth messages."""

    def __init__(self, node, topics: dict, qos: QoSProfile, depth: int):
        q = QoSProfile(history=qos.history, depth=depth, reliability=qos.reliability,
                       durability=qos.durability, deadline=qos.deadline)
        self._subs = []          # (role, RawSubscription, message type, type name)
        self.fallbacks = 0       # messages built by rclpy because rosbags refused them
        for role, (msg_type, topic) in topics.items():
            sub = RawSubscription(node, msg_type, topic, q, fallback=False)
            self._subs.append((role, sub, msg_type, type_name(msg_type)))
        self._ws = RawWaitSet(node, [sub for _role, sub, *_ in self._subs])
        store = get_typestore(Stores.ROS2_JAZZY)
        for *_, name in self._subs:
            # rosbags generates a type's deserializer at its first use, taking longer than a
            # control period: before the first message, not at it.
            store.get_msgdef(name)
        self._deserialize = store.deserialize_cdr

    def take(self) -> dict:
        """Return role -> [(reception stamp ns, message)] of everything queued, oldest first.

        A message neither deserializer can build is returned as the exception it raised.
        """
        out = {}
        build = self._deserialize
        for role, sub, msg_type, name in self._subs:
            got = []
            while (taken := sub.take()) is not None:
                raw, received = taken
                try:
                    msg = build(raw, name)
                except Exception:
                    msg = self._rclpy_message(raw, msg_type)
                # 0 where the middleware gives no reception stamp: taken now, then.
                got.append((received or time.time_ns(), msg))
            if got:
                out[role] = got
        return out

    def _rclpy_message(self, raw: bytes, msg_type):
        try:
            msg = deserialize_message(raw, msg_type)
        except Exception as e:   # noqa: BLE001 (any failure is the message's, reported)
            return e
        self.fallbacks += 1
        return msg

    def publishers(self) -> int:
        """Return the publishers matched on the fewest-matched topic."""
        return min(sub.publisher_count() for _role, sub, *_ in self._subs)

    def wait(self, timeout_ns: int) -> None:
        """Return once a message is queued on any topic, or after timeout_ns."""
        self._ws.wait(timeout_ns)

    def destroy(self) -> None:
        for _role, sub, *_ in self._subs:
            sub.destroy()
        self._ws.destroy()
        self._subs = []
