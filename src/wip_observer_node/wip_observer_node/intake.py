"""One message on the observer's inputs -> the bridge: parsed, checked, or counted as refused.

No rclpy: messages are read by attribute (wip_ros.convert), so a test hands it built messages.
Rejected (counted per kind, logged at a throttled rate, never passed on): NaN/Inf, values
beyond the sensor range (ros.max_*), stamps later than now + ros.future_tolerance, a wrong
frame_id or wheel joint name, JointState arrays of mismatched length, and messages the period
read could not build (malformed); the front end adds out-of-order and late stamps per topic.
Injected loss (ros.sensor_drop_rate) is the bridge's.
"""
from __future__ import annotations

import math

from wip_ros.wire import check_stamp, other_clock, saturated_channels
from wip_ros import convert


class Intake:
    """names: role -> topic; rejects: a runtime.Throttled; log_error(text) for a wrong clock."""

    def __init__(self, cfg, units, names: dict, rejects, log_error):
        r = cfg.ros
        self.units, self.names, self.rejects, self.log_error = units, names, rejects, log_error
        self.realtime = r.mode == "realtime"
        self.future_ns = int(round(r.future_tolerance * 1e9))
        # The parameters are read-only: the limits each message is checked against, read once.
        self._imu_limits = (r.imu_frame, r.max_rate, r.max_accel)
        self._wheel_limits = (r.wheel_joint, r.max_wheel_velocity)
        self._warned_clock = set()  # topics said to be stamped on another clock (other_clock)
        self._parse = {"imu": self._parse_imu, "accel": self._parse_imu,
                       "paper_accel": self._parse_paper_accel, "wheel": self._parse_wheel}

    # sensor() runs per message at the sensor rate (a few kHz in all): the values go to the
    # bridge as they are, without an intermediate dict or closure.
    def sensor(self, bridge, role: str, msg, now: int) -> None:
        """Take one sensor message of role that arrived at now (ns)."""
        try:
            if isinstance(msg, Exception):        # SensorQueues could not build it
                raise convert.Rejected("malformed", f"{self.names[role]}: {msg!r}")
            gyro, accel, angle, rate, saturated, effort = self._parse[role](msg)
            ns = convert.stamp_ns(msg.header.stamp)
            check_stamp(ns, now, self.future_ns, role)
            if self.realtime and role not in self._warned_clock:
                why = other_clock(ns, now, self.names[role])
                if why:
                    self._warned_clock.add(role)
                    self.log_error(why)
        except convert.Rejected as e:
            self.rejects.reject(e.kind, e.detail)
            bridge.refused(role, now)
            return
        if bridge.drop(role):
            bridge.refused(role, now)
            return
        why = bridge.sensor(role, ns, now, gyro, accel, angle, rate, saturated, effort)
        # A late message is normal on a robot (counted per topic by the front end); a stamp
        # going back is not.
        if why == "out_of_order":
            self.rejects.reject(why, f"{bridge.topics[role]} stamp {ns * 1e-9:.9f} s")

    def command(self, msg) -> float | None:
        """Return the torque of a command message in model units; None if refused."""
        try:
            return self.units.torque_from_si(convert.parse_command(msg))
        except convert.Rejected as e:
            self.rejects.reject(e.kind, e.detail)
            return None

    def _parse_imu(self, msg) -> tuple:
        frame, max_rate, max_accel = self._imu_limits
        gyro, accel = convert.parse_imu(msg, frame, max_rate, max_accel)
        return (gyro, accel, None, math.nan, saturated_channels(gyro, accel, max_rate, max_accel),
                math.nan)

    def _parse_paper_accel(self, msg) -> tuple:
        accel = convert.parse_paper_accel(msg, self._imu_limits[2])
        return None, accel, None, math.nan, (), math.nan

    def _parse_wheel(self, msg) -> tuple:
        angle, rate, effort = convert.parse_wheel(msg, *self._wheel_limits)
        return None, None, angle, rate, (), effort
