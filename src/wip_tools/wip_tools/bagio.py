"""rosbag2 plumbing shared by wip-record, wip-play and wip-bag-recover (rosbags library).

* Message definitions and RIHS01 type hashes come from rosbags' ROS 2 Jazzy typestore; a
  type it does not know is looked up as a .msg file in the ament index and registered.
* QoS profiles are converted between rclpy and rosbags, so the offered profiles of the
  publishers go into metadata.yaml / the MCAP channel metadata, and the player offers them
  back.
* ``CrashSafeWriter`` wraps rosbags.rosbag2.Writer and makes what is on disk readable after
  a hard kill at every ``flush``: it closes the MCAP writer's pending chunk and flushes the
  file, or commits the sqlite3 transaction. rosbags keeps the whole pending MCAP chunk
  (up to 1 MiB) in memory and the whole sqlite3 bag in one transaction until close, so
  without this a killed recorder loses everything since the last chunk (MCAP) or
  everything at all (sqlite3). Those two storage internals are private to rosbags 0.11;
  ``flush`` checks for them and says so if a rosbags upgrade removes them.
"""
from __future__ import annotations

import importlib
import os
from pathlib import Path

from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore, get_types_from_msg

STORAGES = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}
# rosbag2 writes an infinite duration as this (sec, nsec) pair.
INFINITE_TIME = QosTime(9223372036, 854775807)
_INFINITE_NS = 9223372036854775807

_TYPESTORE = None


def typestore():
    global _TYPESTORE
    if _TYPESTORE is None:
        _TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
    return _TYPESTORE


class UnknownType(LookupError):
    pass


def ensure_type(msgtype: str):
    """The typestore, with msgtype ('pkg/msg/Name') registered in it if it was missing."""
    ts = typestore()
    if msgtype in ts.fielddefs:
        return ts
    try:
        from ament_index_python.packages import get_package_share_directory
        pkg, _, name = msgtype.split("/")
        path = Path(get_package_share_directory(pkg)) / "msg" / f"{name}.msg"
        ts.register(get_types_from_msg(path.read_text(), msgtype))
    except Exception as e:  # noqa: BLE001 - any failure means: no definition for this type
        raise UnknownType(f"no message definition for {msgtype}: {e}") from e
    if msgtype not in ts.fielddefs:
        raise UnknownType(f"no message definition for {msgtype}")
    return ts


def import_msg_class(msgtype: str):
    """The rclpy message class of 'pkg/msg/Name'."""
    parts = msgtype.split("/")
    if len(parts) != 3 or parts[1] != "msg":
        raise UnknownType(f"{msgtype!r} is not a 'pkg/msg/Name' message type")
    try:
        return getattr(importlib.import_module(f"{parts[0]}.msg"), parts[2])
    except (ImportError, AttributeError) as e:
        raise UnknownType(f"cannot import {msgtype}: {e}") from e


def _time_from_duration(d) -> QosTime:
    ns = int(d.nanoseconds)
    if ns <= 0 or ns >= _INFINITE_NS or ns == 2147483647 * 10**9 + 4294967295:
        return INFINITE_TIME if ns > 0 else QosTime(0, 0)
    return QosTime(ns // 10**9, ns % 10**9)


def _duration_from_time(t: QosTime):
    from rclpy.duration import Duration, Infinite
    if (t.sec, t.nsec) == tuple(INFINITE_TIME) or t.sec >= 2147483647:
        return Infinite
    return Duration(seconds=t.sec, nanoseconds=t.nsec)


def qos_to_rosbags(q) -> Qos:
    """rclpy QoSProfile -> rosbags Qos (enum values map by name)."""
    return Qos(
        history=QosHistory[q.history.name] if q.history.name in QosHistory.__members__ else QosHistory.UNKNOWN,
        depth=int(q.depth),
        reliability=QosReliability[q.reliability.name] if q.reliability.name in QosReliability.__members__ else QosReliability.UNKNOWN,
        durability=QosDurability[q.durability.name] if q.durability.name in QosDurability.__members__ else QosDurability.UNKNOWN,
        deadline=_time_from_duration(q.deadline),
        lifespan=_time_from_duration(q.lifespan),
        liveliness=QosLiveliness[q.liveliness.name] if q.liveliness.name in QosLiveliness.__members__ else QosLiveliness.UNKNOWN,
        liveliness_lease_duration=_time_from_duration(q.liveliness_lease_duration),
        avoid_ros_namespace_conventions=bool(q.avoid_ros_namespace_conventions),
    )


def qos_from_rosbags(profiles, keep_all: bool = False):
    """One rclpy QoSProfile to offer for a recorded topic, from its offered profiles.

    As ros2 bag play: reliable / transient-local only if every recorded publisher offered
    it (so no recorded subscriber is left incompatible), depth the largest recorded one.
    """
    from rclpy.qos import (DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile,
                           ReliabilityPolicy)
    profiles = list(profiles)
    if not profiles:
        return QoSProfile(depth=100, history=HistoryPolicy.KEEP_ALL if keep_all else HistoryPolicy.KEEP_LAST)
    reliable = all(p.reliability == QosReliability.RELIABLE for p in profiles)
    latched = all(p.durability == QosDurability.TRANSIENT_LOCAL for p in profiles)
    depth = max(max(int(p.depth) for p in profiles), 1)
    first = profiles[0]
    return QoSProfile(
        history=HistoryPolicy.KEEP_ALL if keep_all else HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
        deadline=_duration_from_time(first.deadline),
        lifespan=_duration_from_time(first.lifespan),
        liveliness=LivelinessPolicy.AUTOMATIC,
        liveliness_lease_duration=_duration_from_time(first.liveliness_lease_duration),
    )


class CrashSafeWriter:
    """rosbags Writer that can be made durable (readable after a hard kill) at any time."""

    def __init__(self, path: str | os.PathLike, storage: str = "mcap"):
        if storage not in STORAGES:
            raise ValueError(f"storage {storage!r}: allowed {sorted(STORAGES)}")
        self.storage = storage
        self.path = Path(path)
        self.writer = Writer(self.path, version=Writer.VERSION_LATEST,
                             storage_plugin=STORAGES[storage])
        self.writer.open()
        self.connections: dict[str, object] = {}
        self.counts: dict[str, int] = {}
        self.closed = False

    def add_topic(self, topic: str, msgtype: str, offered_qos=()) -> None:
        ts = ensure_type(msgtype)
        self.connections[topic] = self.writer.add_connection(
            topic, msgtype, typestore=ts, offered_qos_profiles=list(offered_qos))
        self.counts[topic] = 0

    def write(self, topic: str, timestamp_ns: int, data: bytes) -> None:
        self.writer.write(self.connections[topic], int(timestamp_ns), data)
        self.counts[topic] += 1

    def flush(self) -> None:
        st = self.writer.storage
        if st is None:
            return
        if self.storage == "mcap":
            if not (hasattr(st, "close_chunk") and hasattr(st, "chunk") and hasattr(st, "bio")):
                raise RuntimeError("rosbags' MCAP writer changed: cannot flush chunks "
                                   "(crash safety of wip-record needs rosbags 0.11)")
            if st.chunk.bio.tell():
                st.close_chunk()
            st.bio.flush()
            os.fsync(st.bio.fileno())
        else:
            if not hasattr(st, "conn"):
                raise RuntimeError("rosbags' sqlite3 writer changed: cannot commit "
                                   "(crash safety of wip-record needs rosbags 0.11)")
            st.conn.commit()

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            self.writer.close()


def stamp_reader(msgtype: str):
    """A function CDR bytes -> stamp [ns] if msgtype starts with a Header or a Time, else None.

    Both put int32 sec, uint32 nanosec right after the 4-byte CDR encapsulation header.
    """
    import struct
    try:
        fields = ensure_type(msgtype).fielddefs[msgtype][1]
    except LookupError:
        return None
    if not fields or fields[0][1][1] not in ("std_msgs/msg/Header", "builtin_interfaces/msg/Time"):
        return None
    little = struct.Struct("<iI")
    big = struct.Struct(">iI")

    def read(data) -> int:
        # Encapsulation byte 1: 0x01 = CDR little endian, 0x00 = big endian.
        sec, nsec = (little if data[1] & 1 else big).unpack_from(data, 4)
        return sec * 1_000_000_000 + nsec
    return read
