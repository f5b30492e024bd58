"""The plant's sensor path: TrueSample -> sensing.sensors -> SI message values. No ROS import.

The readings are those of the configured sensor model, read exactly as the headless loop
reads them (so the noise draws are the same), then scaled to SI. Each value goes out as what
it is: the gyro rate, the specific force (what an IMU reads), the paper's accelerometer
channels when sensors.accel_definition is 'paper', the counted wheel angle and rate.
"""
from __future__ import annotations

import math

from wip_core import params
from wip_core.sensing import sensors
from wip_ros import wire


class SensorPath:
    def __init__(self, cfg: params.Config, sample_dt: float):
        """sample_dt: model time between two reads (the differenced encoder's variance)."""
        cfg = params.config(cfg)
        self.units = wire.Units.from_params(cfg)
        self.sample_dt = sample_dt
        self.suite = sensors.make_sensors(cfg)
        self.paper = cfg.sensors.accel_definition == "paper"
        # A driver-timed incremental encoder gives counts: the observer differences them.
        self.counts_only = cfg.sensors.timing == "drivers" and cfg.sensors.model == "datasheet"

    def read(self, s, sensor: str | None = None) -> wire.SiSample:
        """One sample in SI with its variances: all sensors (None) or one driver's."""
        u = self.units
        r = self.suite.read(s, sensor)
        si = wire.reading_to_si(r, u)
        v = self.suite.variances(r, self.sample_dt)
        out = {}
        if sensor is None or sensor == "gyro":
            out["gyro"], out["var_gyro"] = si["gyro"], v["gyro"] / u.T ** 2
        if sensor is None or sensor == "accel":
            g2 = u.g ** 2
            out["force"] = si["specific_force"]
            out["var_force"] = (v["specific_force_0"] * g2, v["specific_force_1"] * g2)
            if self.paper:
                sa = u.accel_scales
                out["paper"] = si["accel"]
                out["var_paper"] = (v["accel_0"] * sa[0] ** 2, v["accel_1"] * sa[1] ** 2)
        if sensor is None or sensor == "encoder":
            out["encoder_angle"] = si["encoder_angle"]
            out["encoder_velocity"] = (math.nan if self.counts_only
                                       else si["encoder_velocity"])
        return wire.SiSample(sensor, saturated=tuple(r.saturated), **out)
