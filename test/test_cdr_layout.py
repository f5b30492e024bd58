"""The nodes' messages as patched bytes (wip_ros.cdr_layout): rclpy's own serialization of the
wip_ros.convert builders' messages, bit for bit, for every shape the plant and the observer
send, and of exactly the size an independent CDR codec (rosbags') reads and writes."""
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import Imu

from rosbags.typesys import Stores, get_typestore

from wip_ros import convert
from wip_ros.cdr_layout import FixedLayout, Layouts, canonical

ROSBAGS = get_typestore(Stores.ROS2_JAZZY)

values = st.floats(allow_nan=False, allow_infinity=False, width=64)
stamps = st.one_of(st.integers(0, 2 ** 31 * 10 ** 9 - 1),
                   st.floats(0.0, 2.0e9, allow_nan=False))


def same(packed: bytes, msg) -> bool:
    """Packed is msg: rosbags' serialization of what it reads from it, byte for byte.

    rosbags' reader refuses bytes of another size than the message's (rclpy's buffer has
    slack at its end) and its writer zeroes the alignment padding; rclpy reads back msg.
    """
    kind = f"{type(msg).__module__.split('.')[0]}/msg/{type(msg).__name__}"
    again = ROSBAGS.serialize_cdr(ROSBAGS.deserialize_cdr(packed, kind), kind)
    return (bytes(again) == packed and deserialize_message(packed, type(msg)) == msg
            and canonical(serialize_message(msg), msg) == packed)


def imu(frame, has_gyro, has_force):
    return lambda t, g, fz, fx, vg, vz, vx: convert.imu_msg(
        t, frame, g if has_gyro else None, (fz, fx) if has_force else None, vg, (vz, vx))


@settings(max_examples=60, deadline=None)
@given(t=stamps, v=st.lists(values, min_size=6, max_size=6),
       shape=st.sampled_from([(True, True), (True, False), (False, True)]))
def test_an_imu_message_s_bytes_are_rclpy_s_serialization(t, v, shape):
    build = imu("wip_imu", *shape)
    layout = FixedLayout(build, 6, serialize_message)
    assert same(layout.pack(t, *v), build(t, *v))


@settings(max_examples=60, deadline=None)
@given(t=stamps, angle=values, velocity=st.one_of(values, st.just(math.nan)),
       effort=st.one_of(values, st.just(math.nan)))
def test_a_wheel_message_s_bytes_are_rclpy_s_serialization(t, angle, velocity, effort):
    has_v, has_e = math.isfinite(velocity), math.isfinite(effort)

    def build(t, a, v, e):
        return convert.wheel_msg(t, "wheel", a, v if has_v else math.nan,
                                 effort=e if has_e else math.nan)

    layout = FixedLayout(build, 3, serialize_message)
    assert same(layout.pack(t, angle, velocity, effort), build(t, angle, velocity, effort))


@settings(max_examples=30, deadline=None)
@given(t=stamps, v=st.lists(values, min_size=4, max_size=4))
def test_a_paper_accelerometer_message_s_bytes_are_rclpy_s_serialization(t, v):
    def build(t, y, x, vy, vx):
        return convert.paper_accel_msg(t, (y, x), (vy, vx))

    layout = FixedLayout(build, 4, serialize_message)
    assert same(layout.pack(t, *v), build(t, *v))


def test_the_bytes_read_back_as_the_message():
    layout = FixedLayout(imu("a_frame_of_another_length", True, True), 6, serialize_message)
    m = deserialize_message(layout.pack(1_798_000_000_123_456_789, 0.5, 9.81, -0.25, 1e-6,
                                        2e-4, 3e-4), Imu)
    assert (m.header.stamp.sec, m.header.stamp.nanosec) == (1_798_000_000, 123_456_789)
    assert m.header.frame_id == "a_frame_of_another_length"
    assert m.angular_velocity.y == 0.5 and list(m.angular_velocity_covariance[::4]) == [1e-6] * 3
    assert (m.linear_acceleration.z, m.linear_acceleration.x) == (9.81, -0.25)
    assert list(m.linear_acceleration_covariance[::4]) == [3e-4, 3e-4, 2e-4]
    assert m.orientation_covariance[0] == -1.0


def test_a_builder_that_computes_a_value_is_refused():
    def scaled(t, g):
        return convert.imu_msg(t, "wip_imu", 2.0 * g, None, 1e-6, (0.0, 0.0))

    with pytest.raises(ValueError, match="not a fixed layout"):
        FixedLayout(scaled, 1, serialize_message)


def test_a_builder_whose_length_follows_a_value_is_refused():
    def named(t, v):
        return convert.imu_msg(t, f"frame_{v!r}", v, None, 1e-6, (0.0, 0.0))

    with pytest.raises(ValueError, match="not a fixed layout"):
        FixedLayout(named, 1, serialize_message)


@settings(max_examples=40, deadline=None)
@given(t=stamps, v=st.lists(st.one_of(values, st.just(math.nan), st.none()), min_size=6,
                            max_size=6))
def test_a_named_array_s_bytes_are_rclpy_s_serialization_whatever_it_leaves_out(t, v):
    # The estimate's values; a value not finite is not carried, so its names change.
    named = Layouts(serialize_message)
    for values in (dict(zip(("alpha", "alpha_dot", "A", "u", "beta", "beta_dot"), v)),
                   {"alpha": 0.5, "valid": 1.0}):
        assert same(named.pack_named(t, values), convert.named_msg(t, values))
