"""A message of fixed shape serialized by patching its CDR bytes in place. No node, no DDS.

rclpy's ``publish(msg)`` converts the Python message to C and serializes it on every call:
about 25 us for a sensor_msgs/Imu here, as much again as the DDS write itself. A sensor topic
at 1 kHz sends messages that differ only in their stamp and a few numbers, while the strings
(frame_id, joint names) and the sequence lengths stay the same. ``FixedLayout`` serializes
one message of that shape, finds where each value sits in the bytes, and from then on writes
the new values there; ``publish(bytes)`` hands the result to DDS as it is.

What goes out is what ``serialize_message(build(...))`` gives, made canonical: cut to the
message's CDR size (rclpy's buffer ends with up to 8 bytes of its size estimate's slack, which
a strict reader such as rosbags refuses) and with the alignment padding zeroed (Fast CDR leaves
it as it was in memory). The layout checks that on a second set of values when it is made, and
refuses a builder that computes a value rather than copying it; test/test_cdr_layout.py finds
every shape the nodes send equal to rosbags' own serialization, byte for byte.
"""
from __future__ import annotations

import random
import struct

from .convert import named_items, named_msg, stamp_parts

_SEC, _NSEC, _F64 = struct.Struct("<i"), struct.Struct("<I"), struct.Struct("<d")
_PRIMITIVE_SIZE = {"boolean": 1, "octet": 1, "char": 1, "uint8": 1, "int8": 1, "int16": 2,
                   "uint16": 2, "int32": 4, "uint32": 4, "float": 4, "int64": 8, "uint64": 8,
                   "double": 8}


def canonical(data: bytes, msg) -> bytes:
    """Return data, msg's CDR, cut to its size and with its alignment padding zeroed.

    Fast CDR leaves the padding as it was in memory, so two serializations of one message may
    differ there; rosbags' writer zeroes it.
    """
    pads: list = []
    size = 4 + _message_size(msg, 0, pads)
    if len(data) < size:
        raise ValueError(f"CDR size {size} beyond the {len(data)} bytes serialized")
    buf = bytearray(data[:size])
    for start, stop in pads:
        buf[4 + start:4 + stop] = bytes(stop - start)
    return bytes(buf)


def _message_size(msg, end: int, pads: list) -> int:
    for name, kind in msg.get_fields_and_field_types().items():
        end = _field_size(getattr(msg, name), kind, end, pads)
    return end


def _aligned(end: int, n: int, pads: list) -> int:
    pad = (-end) % n
    if pad:
        pads.append((end, end + pad))
    return end + pad


def _field_size(value, kind: str, end: int, pads: list) -> int:
    """Return where a field of rosidl type kind ends, from end (offsets past the header)."""
    if kind.startswith("sequence<"):
        end = _aligned(end, 4, pads) + 4        # the element count
        kind = kind[len("sequence<"):-1].split(",")[0].strip()
        for x in value:
            end = _field_size(x, kind, end, pads)
        return end
    if kind.endswith("]"):
        for x in value:
            end = _field_size(x, kind[:kind.index("[")], end, pads)
        return end
    kind = kind.split("<=")[0]
    if kind in _PRIMITIVE_SIZE:
        n = _PRIMITIVE_SIZE[kind]
        return _aligned(end, n, pads) + n
    if kind == "string":
        return _aligned(end, 4, pads) + 4 + len(value.encode()) + 1
    if "/" in kind:
        return _message_size(value, end, pads)
    raise ValueError(f"CDR size: no rule for a field of type {kind!r}")


def _offsets(data: bytes, pattern: bytes) -> list[int]:
    found, i = [], data.find(pattern)
    while i >= 0:
        found.append(i)
        i = data.find(pattern, i + 1)
    return found


class FixedLayout:
    """The serialized messages of ``build(t_s, *values)`` for one shape of message.

    build: returns the message stamped t_s (header.stamp) carrying each of its n_values
    float values verbatim in one or more float64 fields (or in none: a value this shape does
    not carry); everything else in it must not depend on the arguments. serialize: rclpy's
    ``serialize_message``.
    """

    def __init__(self, build, n_values: int, serialize, seed: int = 0x5EED):
        rng = random.Random(seed)
        for _attempt in range(4):
            t, values = self._sentinels(rng, n_values)
            msg = build(t, *values)
            data = canonical(serialize(msg), msg)
            sec, nsec = stamp_parts(t)
            at_sec, at_nsec = _offsets(data, _SEC.pack(sec)), _offsets(data, _NSEC.pack(nsec))
            if len(at_sec) != 1 or len(at_nsec) != 1:
                continue        # a sentinel also matched other bytes: draw again
            self._stamp = (at_sec[0], at_nsec[0])
            self._values = [_offsets(data, _F64.pack(v)) for v in values]
            self._buf = bytearray(data)
            t2, values2 = self._sentinels(rng, n_values)
            msg2 = build(t2, *values2)
            if self.pack(t2, *values2) == canonical(serialize(msg2), msg2):
                return
        raise ValueError("the builder's message is not a fixed layout of its stamp and values "
                         "(a value computed rather than copied, or a length that changes)")

    @staticmethod
    def _sentinels(rng: random.Random, n: int) -> tuple[int, list[float]]:
        # Finite doubles of random bits, and a stamp whose sec and nanosec are unlike them.
        t = rng.randrange(1 << 29, 1 << 31) * 1_000_000_000 + rng.randrange(1 << 27, 10 ** 9)
        return t, [rng.uniform(1.0, 2.0) * 2.0 ** rng.randrange(-60, 60) for _ in range(n)]

    def pack(self, t_s, *values: float) -> bytes:
        """Return the serialized message for stamp t_s (as wip_ros.convert.stamp) and values."""
        buf = self._buf
        sec, nsec = stamp_parts(t_s)
        _SEC.pack_into(buf, self._stamp[0], sec)
        _NSEC.pack_into(buf, self._stamp[1], nsec)
        pack_into = _F64.pack_into
        for offsets, v in zip(self._values, values):
            for o in offsets:
                pack_into(buf, o, v)
        return bytes(buf)


class Layouts:
    """FixedLayouts made on first use, one per shape (a key the caller gives with its builder)."""

    def __init__(self, serialize):
        self.serialize = serialize
        self._made: dict = {}

    def get(self, shape, build, n_values: int) -> FixedLayout:
        layout = self._made.get(shape)
        if layout is None:
            layout = self._made[shape] = FixedLayout(build, n_values, self.serialize)
        return layout

    def pack_named(self, t_s, values: dict) -> bytes:
        """Return wip_ros.convert.named_msg(t_s, values) serialized: a shape per set of names."""
        items = named_items(values)
        names = tuple(k for k, _ in items)
        layout = self.get(("named", names), lambda t, *v: named_msg(t, dict(zip(names, v))),
                          len(names))
        return layout.pack(t_s, *(v for _, v in items))
