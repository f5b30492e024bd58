"""rosbag2 plumbing shared by wip-record, wip-play and wip-bag-recover (rosbags library).

* Message definitions and RIHS01 type hashes come from rosbags' ROS 2 Jazzy typestore; a
  type it does not know is looked up as a .msg file in the ament index and registered.
* QoS profiles are converted between rclpy and rosbags, so the offered profiles of the
  publishers go into metadata.yaml / the MCAP channel metadata, and the player offers them
  back.
* The bag is what rosbag2 (Jazzy, metadata version 9) writes, where rosbags 0.11
  differs: ``ros_distro: jazzy`` (rosbags writes "rosbags") by ``yaml_with_distro``, the
  offered profiles as rosbag2 dumps them (``dump_qos``: its key order, enum names in lower
  case). The writer (files, split, compression, crash safety) is wip_tools.bagwrite.
"""
from __future__ import annotations

import importlib
from io import StringIO
from pathlib import Path

import yaml
from rosbags.interfaces import (Qos, QosDurability, QosHistory, QosLiveliness, QosReliability,
                                QosTime)
from rosbags.rosbag2 import StoragePlugin
from rosbags.typesys import Stores, get_typestore, get_types_from_msg
from ruamel.yaml import YAML

STORAGES = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}
# The distribution the message definitions and type hashes come from (the typestore below).
ROS_DISTRO = "jazzy"
# rosbag2 writes an infinite duration as this (sec, nsec) pair.
INFINITE_TIME = QosTime(9223372036, 854775807)
_INFINITE_NS = 9223372036854775807
# Player history depth where the bag records none (wip-play --keep-all: KEEP_ALL instead).
DEFAULT_DEPTH = 100

_TYPESTORE = None


def typestore():
    global _TYPESTORE
    if _TYPESTORE is None:
        _TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
    return _TYPESTORE


class UnknownType(LookupError):
    pass


def ensure_type(msgtype: str):
    """Return the typestore, with msgtype ('pkg/msg/Name') registered in it if it was missing."""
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
    """Import the rclpy message class of 'pkg/msg/Name'."""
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
    """Convert an rclpy QoSProfile to a rosbags Qos (enum values map by name)."""
    return Qos(
        history=(QosHistory[q.history.name] if q.history.name in QosHistory.__members__
                 else QosHistory.UNKNOWN),
        depth=int(q.depth),
        reliability=(QosReliability[q.reliability.name]
                     if q.reliability.name in QosReliability.__members__
                     else QosReliability.UNKNOWN),
        durability=(QosDurability[q.durability.name]
                    if q.durability.name in QosDurability.__members__
                    else QosDurability.UNKNOWN),
        deadline=_time_from_duration(q.deadline),
        lifespan=_time_from_duration(q.lifespan),
        liveliness=(QosLiveliness[q.liveliness.name]
                    if q.liveliness.name in QosLiveliness.__members__
                    else QosLiveliness.UNKNOWN),
        liveliness_lease_duration=_time_from_duration(q.liveliness_lease_duration),
        avoid_ros_namespace_conventions=bool(q.avoid_ros_namespace_conventions),
    )


def qos_from_rosbags(profiles, keep_all: bool = False):
    """One rclpy QoSProfile to offer for a recorded topic, from its offered profiles.

    As ros2 bag play: reliable / transient-local only if every recorded publisher offered
    it (so no recorded subscriber is left incompatible); deadline, lifespan and lease
    duration as recorded. History is not part of what a publisher offers over DDS (the graph
    reports it "unknown", depth 0, and so does a bag from ros2 bag record): depth is the
    largest recorded KEEP_LAST depth if a bag has one, else DEFAULT_DEPTH.
    """
    from rclpy.qos import (DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile,
                           ReliabilityPolicy)
    profiles = list(profiles)
    if not profiles:
        return QoSProfile(depth=DEFAULT_DEPTH,
                          history=HistoryPolicy.KEEP_ALL if keep_all else HistoryPolicy.KEEP_LAST)
    reliable = all(p.reliability == QosReliability.RELIABLE for p in profiles)
    latched = all(p.durability == QosDurability.TRANSIENT_LOCAL for p in profiles)
    depths = [int(p.depth) for p in profiles if p.history == QosHistory.KEEP_LAST and p.depth > 0]
    depth = max(depths) if depths else DEFAULT_DEPTH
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


def dump_qos(profiles) -> str:
    """offered_qos_profiles as rosbag2 Jazzy serializes them into the storage.

    rosbag2_storage (metadata version 9) writes each profile as a YAML map in this key order,
    the policies by their rmw names (rmw_qos_*_policy_to_str: keep_last, reliable,
    transient_local, automatic, ..., "unknown"), durations as {sec, nsec}. The list is
    block YAML; none is "[]".
    """
    return yaml.safe_dump([{
        "history": q.history.name.lower(),
        "depth": int(q.depth),
        "reliability": q.reliability.name.lower(),
        "durability": q.durability.name.lower(),
        "deadline": {"sec": int(q.deadline.sec), "nsec": int(q.deadline.nsec)},
        "lifespan": {"sec": int(q.lifespan.sec), "nsec": int(q.lifespan.nsec)},
        "liveliness": q.liveliness.name.lower(),
        "liveliness_lease_duration": {"sec": int(q.liveliness_lease_duration.sec),
                                      "nsec": int(q.liveliness_lease_duration.nsec)},
        "avoid_ros_namespace_conventions": bool(q.avoid_ros_namespace_conventions),
    } for q in profiles], sort_keys=False, default_flow_style=False).strip()


def yaml_with_distro(text: str) -> str:
    """Return rosbags' serialized metadata (YAML) with ros_distro set to ROS_DISTRO."""
    y = YAML(typ="safe")
    y.default_flow_style = False
    data = y.load(text)
    target = data.get("rosbag2_bagfile_information", data)
    target["ros_distro"] = ROS_DISTRO
    out = StringIO()
    y.dump(data, out)
    return out.getvalue()


def stamp_reader(msgtype: str):
    """Return a function CDR bytes -> stamp [ns] if msgtype starts with a Header or a Time.

    Otherwise return None. Both put int32 sec, uint32 nanosec right after the 4-byte CDR
    encapsulation header.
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
