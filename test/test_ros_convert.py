"""Message conversions and parameter descriptors, without DDS (no network namespace needed)."""
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rcl_interfaces.msg import ParameterType
from sensor_msgs.msg import Imu, JointState

from conftest import CONFIG
from wip_core import params
from wip_ros import wire
from wip_core.dynamics.model import Plant
from wip_core.sensing.sensors import make_sensors
from wip_ros import contract
from wip_ros import convert
from wip_ros import ros_params
from wip_ros.node_params import check_command_line, descriptor


@pytest.fixture
def paper():
    """Return the paper's parameters with the ROS layer's, from the project's parameter file."""
    return ros_params.load(CONFIG)


floats = st.floats(allow_nan=True, allow_infinity=True, width=64)


def test_stamps_round_trip_in_integer_nanoseconds():
    for t in (0.0, 0.02258, 1.5, 1797178000.123456789):
        ns = convert.stamp_ns(convert.stamp(t))
        assert abs(ns * 1e-9 - t) <= 1e-9 * max(1.0, t) * 1e-6 + 1e-9


def test_imu_message_follows_rep_145_and_the_frame_convention():
    m = convert.imu_msg(1.0, "imu_link", 0.3, (9.8, -0.2), 1e-4, (2e-3, 3e-3))
    assert m.orientation_covariance[0] == -1.0                 # orientation not measured
    assert m.angular_velocity.y == 0.3                         # alpha' about +y
    assert (m.linear_acceleration.z, m.linear_acceleration.x) == (9.8, -0.2)
    assert (m.linear_acceleration_covariance[8] == 2e-3
            and m.linear_acceleration_covariance[0] == 3e-3)
    assert convert.parse_imu(m, "imu_link", 35.0, 157.0) == (0.3, (9.8, -0.2))
    no_acc = convert.imu_msg(1.0, "imu_link", 0.3, None, 1e-4, None)
    assert no_acc.linear_acceleration_covariance[0] == -1.0
    assert convert.parse_imu(no_acc, "imu_link", 35.0, 157.0) == (0.3, None)


@pytest.mark.parametrize("mutate, kind", [
    (lambda m: setattr(m.header, "frame_id", "base_link"), "wrong_frame"),
    (lambda m: setattr(m.angular_velocity, "y", math.nan), "not_finite"),
    (lambda m: setattr(m.linear_acceleration, "x", math.inf), "not_finite"),
    (lambda m: setattr(m.angular_velocity, "y", 40.0), "out_of_range"),
    (lambda m: setattr(m.linear_acceleration, "z", -200.0), "out_of_range"),
])
def test_bad_imu_messages_are_rejected_with_their_kind(mutate, kind):
    m = convert.imu_msg(1.0, "imu_link", 0.3, (9.8, -0.2), 1e-4, (2e-3, 3e-3))
    mutate(m)
    with pytest.raises(convert.Rejected) as e:
        convert.parse_imu(m, "imu_link", 35.0, 157.0)
    assert e.value.kind == kind


@pytest.mark.parametrize("names, pos, vel, kind", [
    (["wheel_joint"], [], [], "bad_length"),
    (["wheel_joint"], [1.0], [1.0, 2.0], "bad_length"),
    (["other"], [1.0], [2.0], "wrong_frame"),
    (["wheel_joint"], [math.nan], [2.0], "not_finite"),
    (["wheel_joint"], [1.0], [5000.0], "out_of_range"),
])
def test_bad_encoder_messages_are_rejected(names, pos, vel, kind):
    m = JointState(name=names, position=pos, velocity=vel)
    with pytest.raises(convert.Rejected) as e:
        convert.parse_wheel(m, "wheel_joint", 1000.0)
    assert e.value.kind == kind


def test_encoder_without_rate_publishes_no_nan():
    m = convert.wheel_msg(1.0, "wheel_joint", 0.5, math.nan)
    assert list(m.velocity) == [] and list(m.effort) == []
    angle, vel, effort = convert.parse_wheel(m, "wheel_joint", 1000.0)
    assert angle == 0.5 and math.isnan(vel) and math.isnan(effort)


def test_the_wheel_effort_goes_through_and_a_nan_one_is_not_reported():
    m = convert.wheel_msg(1.0, "wheel_joint", 0.5, 2.0, effort=-0.25)
    assert convert.parse_wheel(m, "wheel_joint", 1000.0) == (0.5, 2.0, -0.25)
    m.effort = [math.nan]                   # joint_state_broadcaster: no effort interface
    assert math.isnan(convert.parse_wheel(m, "wheel_joint", 1000.0)[2])


@settings(max_examples=300, deadline=None)
@given(w=floats, ax=floats, az=floats, ay=floats, frame=st.sampled_from(["imu_link", "", "x"]))
def test_parse_imu_never_lets_anything_but_a_rejection_escape(w, ax, az, ay, frame):
    m = Imu()
    m.header.frame_id = frame
    m.angular_velocity.y = w
    m.linear_acceleration.x, m.linear_acceleration.y, m.linear_acceleration.z = ax, ay, az
    try:
        gyro, acc = convert.parse_imu(m, "imu_link", 35.0, 157.0)
    except convert.Rejected:
        return
    assert math.isfinite(gyro) and all(math.isfinite(a) for a in acc)


@settings(max_examples=300, deadline=None)
@given(values=st.dictionaries(st.sampled_from(["alpha", "alpha_dot", "A", "u", "valid"]),
                              st.one_of(floats, st.none()), max_size=5))
def test_named_arrays_never_carry_nan_and_parse_back(values):
    m = convert.named_msg(0.5, values)
    assert all(math.isfinite(v) for v in m.position)
    back = convert.parse_named(m)
    assert back == {k: v for k, v in values.items() if v is not None and math.isfinite(v)}


@settings(max_examples=200, deadline=None)
@given(data=st.lists(floats, max_size=3))
def test_parse_command_accepts_one_finite_value_only(data):
    from std_msgs.msg import Float64MultiArray
    try:
        tau = convert.parse_command(Float64MultiArray(data=data))
    except convert.Rejected:
        assert len(data) != 1 or not math.isfinite(data[0])
        return
    assert len(data) == 1 and tau == data[0]


def test_si_scales_follow_the_time_unit(paper):
    u = wire.Units.from_params(paper)
    length = paper["wheel_radius"] / paper["rho"]
    assert u.T == pytest.approx(math.sqrt(length / paper["g"]))
    assert u.rate_to_si(1.0) == pytest.approx(1.0 / u.T)
    body = wire.Units.from_params(dict(paper, **{"sensors.accel_definition": "body"}))
    assert body.accel_scales == (paper["g"], paper["g"])        # body channels are in g
    # paper channels: a2 = y''/l and b2 = x''/r in 1/T^2
    assert u.accel_scales == pytest.approx((length / u.T ** 2, paper["wheel_radius"] / u.T ** 2))


def test_over_topics_is_what_the_messages_carry(paper):
    """The reading an observer node rebuilds from the messages is wire.over_topics(reading),
    and it differs from the model's reading by at most an ulp or so."""
    units = wire.Units.from_params(paper)
    sens = make_sensors(paper)
    plant = Plant(paper)
    for _ in range(50):
        r = sens.read(plant.sample())
        si = wire.reading_to_si(r, units)
        m = convert.imu_msg(si["t"], "imu_link", si["gyro"], si["accel"], 0.0, (0.0, 0.0))
        gyro, acc = convert.parse_imu(m, "imu_link", 1e9, 1e9)
        back = wire.reading_fields_from_si({"gyro": gyro, "accel": acc,
                                            "encoder_angle": r.encoder_angle,
                                            "encoder_velocity": si["encoder_velocity"]}, units)
        ot = wire.over_topics(r, units)
        assert (back["gyro"], back["accel"]) == (ot.gyro, ot.accel)
        assert ot.gyro == pytest.approx(r.gyro, rel=1e-15, abs=1e-300)
        plant.advance(0.04)


def test_descriptors_carry_type_range_and_description():
    d = descriptor(ros_params.SPECS["k1"], read_only=False)
    assert d.type == ParameterType.PARAMETER_DOUBLE and not d.read_only
    assert d.floating_point_range[0].from_value == -1e6 and "alpha" in d.description
    s = descriptor(ros_params.SPECS["seed"], read_only=True)
    assert s.type == ParameterType.PARAMETER_INTEGER and s.integer_range and s.read_only
    c = descriptor(ros_params.SPECS["ros.mode"], read_only=True)
    assert "lockstep" in c.additional_constraints
    assert (descriptor(ros_params.SPECS["surface.breaks"], True).type
            == ParameterType.PARAMETER_DOUBLE_ARRAY)


@pytest.mark.parametrize("arg, name", [("k1:=fast", "k1"), ("dt:=0", "dt"),
                                       ("wip_pid:ros.watchdog_timeout:=-1.0",
                                        "ros.watchdog_timeout")])
def test_command_line_overrides_are_checked(arg, name):
    with pytest.raises(params.ParameterError) as e:
        check_command_line(["x", "--ros-args", "-p", arg])
    assert e.value.name == name
    check_command_line(["x", "--ros-args", "-p", "k1:=2.0", "-r", "a:=b"])
    check_command_line(["x", "--ros-args", "-p", "dt:=1", "-p", "ros.duration:=20"])  # integers


def test_launch_file_compiles():
    """The venv has no `launch` package to run it; at least it must be valid Python."""
    import os
    path = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                        "src", "wip_bringup", "launch", "wip.launch.py")
    with open(path, encoding="utf-8") as fh:
        compile(fh.read(), path, "exec")


def test_estimate_message_names_the_slip_flag():
    from wip_core.estimation import Estimate
    est = Estimate(0.01, 0.0, 0.03, A=0.2, beta=1.0, beta_dot=0.1)
    vals = convert.estimate_values(est)
    assert set(vals) == set(contract.ESTIMATE_NAMES) and vals["slip"] == 0.0
    slipping = Estimate(0.01, 0.0, 0.03, A=0.2, beta=1.0, beta_dot=0.1, slip=True)
    msg = convert.named_msg(0.1, convert.estimate_values(slipping))
    assert convert.parse_named(msg)["slip"] == 1.0
