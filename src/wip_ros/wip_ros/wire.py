"""Model units <-> SI (REP 103) for what the ROS topics carry; pure, no ROS import.

The model is dimensionless: time in T = sqrt(l / (gamma g)), l = wheel_radius / rho (T = sqrt(l/g)
for gamma = 1). A rate unit is 1/T rad/s, an acceleration unit l/T^2 m/s^2, a torque unit
``ros.torque_scale`` N m. Angles are radians in both systems and cross unchanged.

A conversion x -> x*s -> /s is not the identity in floating point (about 10 % of values move by
one ulp), so the SI sensor topics cannot carry the model's readings bit-exactly. ``over_topics``
is the reading an observer node reconstructs from the topics; a headless loop that calls it on
each reading computes exactly what the node suite computes in lockstep.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from functools import cached_property

# the levels every status reports
from wip_core import params
from wip_core.levels import ERROR, OK, WARN  # noqa: F401


class Rejected(ValueError):
    """Input that must not reach the core; ``kind`` is the counter it goes to."""

    def __init__(self, kind: str, detail: str):
        super().__init__(f"{kind}: {detail}")
        self.kind = kind
        self.detail = detail


# A value within this fraction of a sensor's full scale is at its rail: saturated. Over the
# topics that is how a saturated reading shows (sensor_msgs/Imu has no flag for it).
SATURATION_TOL = 1e-3


@dataclass(frozen=True)
class SiSample:
    """One sensor sample as the topics carry it (SI, REP 103), with saturation flags.

    The saturation flags are the sensor model's. None: not measured by this sample's sensor
    (sensor None: a synchronous reading of every sensor; else 'gyro', 'accel' or 'encoder').
    """

    sensor: str | None
    gyro: float | None = None                  # [rad/s]
    var_gyro: float = 0.0
    force: tuple | None = None                 # specific force (along, normal) [m/s^2]
    var_force: tuple = (0.0, 0.0)
    paper: tuple | None = None                 # the paper's (y'', x'') [m/s^2]
    var_paper: tuple = (0.0, 0.0)
    encoder_angle: float | None = None         # [rad]
    encoder_velocity: float = math.nan         # [rad/s]; NaN: counts only
    saturated: tuple = ()                      # channels at their range ('gyro', 'accel_0', ...)


def saturated_channels(gyro, accel, max_rate: float, max_accel: float) -> tuple:
    """Return the channels of a received gyro rate / acceleration pair at full scale.

    Full scale is their sensor's (ros.max_rate, ros.max_accel); the channels are named as the
    sensor model names them.
    """
    out = []
    if gyro is not None and abs(gyro) >= max_rate * (1.0 - SATURATION_TOL):
        out.append("gyro")
    for k, a in enumerate(accel or ()):
        if abs(a) >= max_accel * (1.0 - SATURATION_TOL):
            out.append(f"accel_{k}")
    return tuple(out)


def check_stamp(stamp_ns: int, now_ns: int, future_ns: int, what: str) -> None:
    """Raise Rejected('future_stamp') for a stamp later than now + future_ns.

    now 0: a clock not running yet, e.g. sim time before the first /clock.
    """
    if now_ns and stamp_ns > now_ns + future_ns:
        raise Rejected("future_stamp", f"{what} stamp {stamp_ns * 1e-9:.6f} s is "
                       f"{(stamp_ns - now_ns) * 1e-9:.3g} s in the future")


OTHER_CLOCK_S = 1e6   # a stamp this far behind now (11.6 days) is on another clock


def other_clock(stamp_ns: int, now_ns: int, what: str) -> str | None:
    """Say why a stamp far behind now is on another clock, or None.

    A lockstep recording is stamped in plant time from 0; replayed into a realtime observer,
    every reading is ~1.7e9 s old on the wall clock and none makes an estimate.
    """
    if now_ns and now_ns - stamp_ns > OTHER_CLOCK_S * 1e9:
        return (f"{what} is stamped {stamp_ns * 1e-9:.6g} s, {(now_ns - stamp_ns) * 1e-9:.3g} s "
                "behind this node's wall clock: a lockstep recording (stamped in plant time "
                "from 0) replayed into a realtime observer? Start it with -p ros.mode:=lockstep "
                "(docs/recording.md)")
    return None


@dataclass(frozen=True)
class Units:
    wheel_radius: float   # r [m]
    length: float         # l = r / rho [m]
    g: float              # [m/s^2]
    gamma: float
    T: float              # model time unit [s]
    torque_scale: float   # [N m] per model torque unit
    # The accelerometer reads the body-frame specific force in g (True) or the paper's
    # channels (False); None for units built without the sensors (the PID's).
    body_accel: bool | None
    rho: float

    @classmethod
    def from_params(cls, cfg: params.Config) -> "Units":
        """Units of cfg: the model group, ros.torque_scale, sensors.accel_definition if held."""
        cfg = params.config(cfg)
        length = cfg.wheel_radius / cfg.rho
        T = cfg.T
        defn = cfg.get("sensors.accel_definition")
        return cls(cfg.wheel_radius, length, cfg.g, cfg.gamma, T,
                   cfg.ros.torque_scale,
                   None if defn is None else defn == "body", cfg.rho)

    @cached_property
    def accel_scales(self) -> tuple[float, float]:
        """m/s^2 per unit of the two accelerometer channels of a Reading.

        body: both in g. paper: (a2, b2) = (y''/l, x''/r) in 1/T^2, so y'' = a2 l/T^2 and
        x'' = b2 r/T^2.
        """
        if self.body_accel is None:
            raise ValueError("units built without sensors.accel_definition convert no "
                             "accelerometer reading")
        if self.body_accel:
            return self.g, self.g
        return self.length / self.T ** 2, self.wheel_radius / self.T ** 2

    # rates -----------------------------------------------------------------------------
    def rate_to_si(self, x: float) -> float:
        return x / self.T

    def rate_from_si(self, y: float) -> float:
        return y * self.T

    def time_to_si(self, t: float) -> float:
        return t * self.T

    def torque_to_si(self, u: float) -> float:
        return u * self.torque_scale

    def torque_from_si(self, tau: float) -> float:
        return tau / self.torque_scale


def reading_to_si(r, units: Units) -> dict:
    """Return the SI values a plant node publishes for Reading r.

    accel as the Reading's 2 channels (the configured definition's), specific_force (what an
    IMU reads) in m/s^2.
    """
    sa = units.accel_scales
    return {"t": units.time_to_si(r.t), "gyro": units.rate_to_si(r.gyro),
            "accel": (r.accel[0] * sa[0], r.accel[1] * sa[1]),
            "specific_force": (r.specific_force[0] * units.g, r.specific_force[1] * units.g),
            "encoder_angle": r.encoder_angle,
            "encoder_velocity": units.rate_to_si(r.encoder_velocity)}


def reading_fields_from_si(si: dict, units: Units) -> dict:
    """Return the Reading fields an observer rebuilds.

    The fields: gyro, accel, encoder_angle, encoder_velocity.
    """
    sa = units.accel_scales
    return {"gyro": units.rate_from_si(si["gyro"]),
            "accel": (si["accel"][0] / sa[0], si["accel"][1] / sa[1]),
            "encoder_angle": si["encoder_angle"],
            "encoder_velocity": units.rate_from_si(si["encoder_velocity"])}


def over_topics(r, units: Units):
    """Return Reading r as the observer node sees it after the SI topics (same t, same flags)."""
    return replace(r, **reading_fields_from_si(reading_to_si(r, units), units))
