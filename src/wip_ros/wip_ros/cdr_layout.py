"""A message of fixed shape serialized by patching its CDR bytes in place. No node, no DDS.

rclpy's ``publish(msg)`` converts the Python message to C and serializes it on every call:
about 25 us for a sensor_msgs/Imu here, as much again as the DDS write itself. A sensor topic
at 1 kHz sends messages that differ only in their stamp and a few numbers, while the strings
(frame_id, joint names) and the sequence lengths stay the same. ``FixedLayout`` serializes
one message of that shape, finds where each value sits in the bytes, and from then on writes
the new values there; ``publish(bytes)`` hands the result to DDS as it is.

What goes out is exactly what ``serialize_message(build(...))`` gives, cut to the message's
CDR size (``cdr_size``: rclpy's buffer ends with up to 8 bytes of its size estimate's slack,
not zeroed, which a strict reader such as rosbags refuses). The layout checks that on a second
set of values when it is made, and refuses a builder that computes a value rather than copying
it; test/test_cdr_layout.py reads every shape the nodes send back with rosbags and rclpy.
"""
from __future__ import annotations

import random
import struct

from .convert import named_items, named_msg, stamp_parts

_SEC, _NSEC, _F64 = struct.Struct("<i"), struct.Struct("<I"), struct.Struct("<d")
_PRIMITIVE_SIZE = {"boolean": 1, "octet": 1, "char": 1, "uint8": 1, "int8": 1, "int16": 2,
                   "uint16": 2, "int32": 4, "uint32": 4, "float": 4, "int64": 8, "uint64": 8,
                   "double": 8}


def cdr_size(msg) -> int:
    """Return the size of msg's plain little-endian CDR, encapsulation header included."""
    return 4 + _message_size(msg, 0)


def _message_size(msg, end: int) -> int:
    for name, kind in msg.get_fields_and_field_types().items():
        end = _field_size(getattr(msg, name), kind, end)
    return end


def _field_size(value, kind: str, end: int) -> int:
    """Return where a field of rosidl type kind ends, from end (offsets past the header)."""
    if kind.startswith("sequence<"):
        end += (-end) % 4 + 4                   # the element count
        kind = kind[len("sequence<"):-1].split(",")[0].strip()
        for x in value:
            end = _field_size(x, kind, end)
        return end
    if kind.endswith("]"):
        for x in value:
            end = _field_size(x, kind[:kind.index("[")], end)
        return end
    kind = kind.split("<=")[0]
    if kind in _PRIMITIVE_SIZE:
        n = _PRIMITIVE_SIZE[kind]
        return end + (-end) % n + n
    if kind == "string":
        return end + (-end) % 4 + 4 + len(value.encode()) + 1
    if "/" in kind:
        return _message_size(value, end)
    raise ValueError(f"cdr_size: no rule for a field of type {kind!r}")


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
            self.size = cdr_size(msg)
            data = serialize(msg)
            if len(data) < self.size:
                raise ValueError(f"cdr_size {self.size} beyond the {len(data)} bytes rclpy "
                                 "serialized")
            data = data[:self.size]
            sec, nsec = stamp_parts(t)
            at_sec, at_nsec = _offsets(data, _SEC.pack(sec)), _offsets(data, _NSEC.pack(nsec))
            if len(at_sec) != 1 or len(at_nsec) != 1:
                continue        # a sentinel also matched other bytes: draw again
            self._stamp = (at_sec[0], at_nsec[0])
            self._values = [_offsets(data, _F64.pack(v)) for v in values]
            self._buf = bytearray(data)
            t2, values2 = self._sentinels(rng, n_values)
            if self.pack(t2, *values2) == serialize(build(t2, *values2))[:self.size]:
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


class NamedLayouts:
    """wip_ros.convert.named_msg's messages as bytes: a FixedLayout per set of names carried."""

    def __init__(self, serialize):
        self.serialize = serialize
        self._layouts: dict = {}

    def pack(self, t_s, values: dict) -> bytes:
        items = named_items(values)
        names = tuple(k for k, _ in items)
        layout = self._layouts.get(names)
        if layout is None:
            layout = self._layouts[names] = FixedLayout(
                lambda t, *v: named_msg(t, dict(zip(names, v))), len(names), self.serialize)
        return layout.pack(t_s, *(v for _, v in items))
