"""Messages <-> core values. Builders never emit NaN/Inf; parsers raise Rejected with a reason.

Units and frames: docs/ros.md. The IMU frame (REP 103/145) is the pendulum body: z along the
pendulum towards the bob, x normal to it (forward when upright), y the wheel axle; a lean
alpha > 0 is a positive rotation about +y, so the gyro rate alpha' is angular_velocity.y.
"""
from __future__ import annotations

import math
from math import isfinite

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import AccelWithCovarianceStamped
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from wip_ros.wire import ERROR, OK, Rejected, WARN  # noqa: F401 (for the nodes)

from . import contract


def stamp_parts(t_s) -> tuple[int, int]:
    """Return (sec, nanosec) of t_s: seconds (float), or whole nanoseconds (int), taken exactly.

    The t_s of this module's builders may be either. The realtime plant stamps in ns: seconds
    since 1970 in a float keep only 0.24 us.
    """
    ns = t_s if isinstance(t_s, int) else int(round(t_s * 1e9))
    return ns // 1_000_000_000, ns % 1_000_000_000


def stamp(t_s) -> Time:
    """Return the Time of t_s (as stamp_parts)."""
    sec, nanosec = stamp_parts(t_s)
    return Time(sec=sec, nanosec=nanosec)


def stamp_ns(t: Time) -> int:
    return t.sec * 1_000_000_000 + t.nanosec


def clock_msg(t_s: float, m: Clock | None = None) -> Clock:
    m = m if m is not None else Clock()
    m.clock = stamp(t_s)
    return m


def _finite(*vals) -> bool:
    return all(math.isfinite(v) for v in vals)


# -- IMU ----------------------------------------------------------------------------------------
def imu_msg(t_s: float, frame: str, gyro: float | None, force: tuple | None, var_gyro: float,
            var_force: tuple, m: Imu | None = None) -> Imu:
    """Build an Imu message (REP 145) from the gyro and the specific force.

    gyro (None: not measured) = alpha' about +y [rad/s]; force (None: not measured) = the
    specific force (along the pendulum -> z, normal -> x) [m/s^2]; a field not measured has
    covariance[0] = -1. Orientation is never measured.
    """
    # Reusing m (publish serializes at once) saves building the nine-element arrays each time.
    m = m if m is not None else Imu()
    m.header.stamp = stamp(t_s)
    m.header.frame_id = frame
    m.orientation_covariance[0] = -1.0
    if gyro is None:
        m.angular_velocity.y = 0.0
        m.angular_velocity_covariance[0] = -1.0
        m.angular_velocity_covariance[4] = m.angular_velocity_covariance[8] = 0.0
    else:
        m.angular_velocity.y = gyro
        # The model has one gyro axis; x and z read 0 with the same variance.
        m.angular_velocity_covariance[0] = m.angular_velocity_covariance[4] = \
            m.angular_velocity_covariance[8] = var_gyro
    if force is None:
        m.linear_acceleration_covariance[0] = -1.0
        m.linear_acceleration_covariance[4] = m.linear_acceleration_covariance[8] = 0.0
        m.linear_acceleration.x = m.linear_acceleration.z = 0.0
        return m
    m.linear_acceleration.z, m.linear_acceleration.x = force[0], force[1]
    vz, vx = var_force
    m.linear_acceleration_covariance[0] = vx
    m.linear_acceleration_covariance[4] = vx  # no lateral axis in the model: reads 0
    m.linear_acceleration_covariance[8] = vz
    return m


def parse_imu(m: Imu, frame: str, max_rate: float, max_accel: float
              ) -> tuple[float | None, tuple | None]:
    """Return (gyro rad/s or None, (force z, force x) m/s^2 or None).

    None where the covariance says not measured (REP 145); Rejected when it measures nothing
    or a value is bad.
    """
    # Called per message at the sensor rate: each field is read once (every message attribute
    # is a Python property) and the checks are inline, not a generator.
    got = m.header.frame_id
    if got != frame:
        raise Rejected("wrong_frame", f"IMU frame_id {got!r}, expected {frame!r}")
    has_gyro = m.angular_velocity_covariance[0] != -1.0
    has_acc = m.linear_acceleration_covariance[0] != -1.0
    if not (has_gyro or has_acc):
        raise Rejected("not_measured", "IMU message with neither angular velocity nor "
                       "linear acceleration (both covariance[0] = -1)")
    av = m.angular_velocity
    w = av.y
    if has_gyro:
        if not (isfinite(w) and isfinite(av.x) and isfinite(av.z)):
            raise Rejected("not_finite", "IMU angular velocity NaN or Inf")
        if abs(w) > max_rate:
            raise Rejected("out_of_range", f"gyro {w:g} rad/s beyond {max_rate:g}")
    if not has_acc:
        return w, None
    la = m.linear_acceleration
    a0, a1, ay = la.z, la.x, la.y
    if not (isfinite(a0) and isfinite(a1) and isfinite(ay)):
        raise Rejected("not_finite", "IMU linear acceleration NaN or Inf")
    if abs(a0) > max_accel or abs(a1) > max_accel or abs(ay) > max_accel:
        raise Rejected("out_of_range", f"accel ({a1:g}, {a0:g}) m/s^2 beyond {max_accel:g}")
    return (w if has_gyro else None), (a0, a1)


def paper_accel_msg(t_s: float, accel: tuple, var: tuple,
                    m: AccelWithCovarianceStamped | None = None) -> AccelWithCovarianceStamped:
    """Build the message of the paper's accelerometer (x'', y'') [m/s^2] in world axes.

    World axes: x forward, z up; y'' holds +g at rest. linear.z = y'' (channel 0),
    linear.x = x'' (channel 1). Not an IMU reading.
    """
    m = m if m is not None else AccelWithCovarianceStamped()
    m.header.stamp = stamp(t_s)
    m.header.frame_id = contract.PAPER_FRAME
    m.accel.accel.linear.z, m.accel.accel.linear.x = accel[0], accel[1]
    m.accel.covariance[0], m.accel.covariance[14] = var[1], var[0]
    return m


def parse_paper_accel(m: AccelWithCovarianceStamped, max_accel: float) -> tuple:
    got = m.header.frame_id
    if got != contract.PAPER_FRAME:
        raise Rejected("wrong_frame", f"paper accelerometer frame_id {got!r}, "
                       f"expected {contract.PAPER_FRAME!r}")
    lin = m.accel.accel.linear
    x, y, z = lin.x, lin.y, lin.z
    if not (isfinite(x) and isfinite(y) and isfinite(z)):
        raise Rejected("not_finite", "paper accelerometer NaN or Inf")
    if max(abs(x), abs(z)) > max_accel:
        raise Rejected("out_of_range", f"paper accel ({x:g}, {z:g}) m/s^2 beyond "
                       f"{max_accel:g}")
    return z, x


# -- wheel encoder ------------------------------------------------------------------------------
def wheel_msg(t_s: float, joint: str, angle: float, velocity: float,
              m: JointState | None = None, effort: float = math.nan) -> JointState:
    """effort: the torque [N m] the wheel held over the step that ends at t_s, if known."""
    m = m if m is not None else JointState()
    m.header.stamp = stamp(t_s)
    m.name = [joint]
    m.position = [angle]
    # A differenced rate is unknown on the first sample: leave the field empty, never NaN.
    m.velocity = [velocity] if math.isfinite(velocity) else []
    m.effort = [effort] if math.isfinite(effort) else []
    return m


def parse_wheel(m: JointState, joint: str, max_velocity: float
                ) -> tuple[float, float, float]:
    """(angle rad, velocity rad/s, effort N m; NaN when the driver gives none) or Rejected."""
    names, position, velocity = m.name, m.position, m.velocity
    n, nv = len(names), len(velocity)
    if len(position) != n or nv not in (0, n) or len(m.effort) not in (0, n):
        raise Rejected("bad_length", f"JointState arrays {n}/{len(position)}/"
                       f"{nv}/{len(m.effort)} (name/position/velocity/effort)")
    try:
        i = list(names).index(joint)
    except ValueError:
        raise Rejected("wrong_frame", f"no joint {joint!r} in {list(names)!r}") from None
    angle = float(position[i])        # a numpy scalar in a message rosbags built
    vel = float(velocity[i]) if nv else math.nan
    effort = float(m.effort[i]) if len(m.effort) else math.nan
    if not isfinite(effort):
        # joint_state_broadcaster fills a joint without an effort interface with NaN.
        effort = math.nan
    if not isfinite(angle) or (nv and not isfinite(vel)):
        raise Rejected("not_finite", "encoder value NaN or Inf")
    if abs(vel) > max_velocity:
        raise Rejected("out_of_range", f"encoder velocity {vel:g} rad/s beyond {max_velocity:g}")
    return angle, vel, effort


# -- named arrays: true state, estimate ---------------------------------------------------------
def named_msg(t_s: float, values: dict, m: JointState | None = None) -> JointState:
    """Build a JointState used as a named array: one 'joint' per quantity, value in position[].

    m: a message to refill (publish serializes at once, so one per publisher will do).
    """
    m = m if m is not None else JointState()
    m.header.stamp = stamp(t_s)
    items = named_items(values)
    m.name = [k for k, _ in items]
    m.position = [v for _, v in items]
    return m


def named_items(values: dict) -> list:
    """Return the (name, value) pairs a named array carries: the finite values, in order."""
    return [(k, float(v)) for k, v in values.items() if v is not None and math.isfinite(v)]


def parse_named(m: JointState) -> dict:
    if len(m.position) != len(m.name):
        raise Rejected("bad_length", f"{len(m.name)} names, {len(m.position)} values")
    out = dict(zip(m.name, m.position))
    if not _finite(*out.values()):
        raise Rejected("not_finite", "NaN or Inf in a named array")
    return out


def true_state_values(s) -> dict:
    return {n: getattr(s, n) for n in contract.TRUE_STATE_NAMES}


def estimate_values(est) -> dict:
    return {"alpha": est.alpha, "alpha_dot": est.alpha_dot, "A": est.A, "u": est.u,
            "beta": est.beta, "beta_dot": est.beta_dot, "valid": 1.0 if est.valid else 0.0,
            "slip": 1.0 if est.slip else 0.0}


def covariance_msg(names: list, cov) -> Float64MultiArray:
    """Row-major n x n covariance; the row dimension's label lists the state names."""
    n = len(names)
    m = Float64MultiArray()
    m.layout.dim = [MultiArrayDimension(label=",".join(names), size=n, stride=n * n),
                    MultiArrayDimension(label="col", size=n, stride=n)]
    m.data = [float(v) for row in cov for v in row]
    return m


# -- effort command (ros2_control forward/effort controller convention) -------------------------
def command_msg(tau: float, m: Float64MultiArray | None = None) -> Float64MultiArray:
    m = m if m is not None else Float64MultiArray()
    m.data = [float(tau)]
    return m


def parse_command(m: Float64MultiArray) -> float:
    if len(m.data) != 1:
        raise Rejected("bad_length", f"effort command with {len(m.data)} values, expected 1")
    tau = m.data[0]
    if not math.isfinite(tau):
        raise Rejected("not_finite", "effort command NaN or Inf")
    return tau


# -- diagnostics --------------------------------------------------------------------------------
def flat_values(summary: dict) -> dict:
    """Return a node's summary as diagnostics key/values.

    Nested dicts as dotted keys ("fall": {"t": ...} -> "fall.t"), "<x>_by_kind" counts as
    "<x>.<kind>", and the front end's "fusion" values, already dotted by topic, as they are.
    """
    out = {}
    for k, v in summary.items():
        if not isinstance(v, dict):
            out[k] = v
            continue
        prefix = "" if k == "fusion" else (k[:-len("_by_kind")] if k.endswith("_by_kind")
                                           else k) + "."
        out.update({f"{prefix}{kk}": vv for kk, vv in v.items()})
    return out


def diagnostics_msg(t_s: float, name: str, level: int, message: str, values: dict
                    ) -> DiagnosticArray:
    st = DiagnosticStatus(level=bytes([level]), name=name, message=message, hardware_id="wip")
    st.values = [KeyValue(key=k, value=(repr(v) if isinstance(v, float) else str(v)))
                 for k, v in values.items()]
    a = DiagnosticArray()
    a.header.stamp = stamp(t_s)
    a.status = [st]
    return a
