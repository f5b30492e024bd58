"""The plant's sensor path: TrueSample -> wip_core.sensors -> SI message values. No ROS import.

The readings are those of the configured sensor model, read once per sample exactly as the
headless loop reads them (so the noise draws are the same), then scaled to SI.
"""
from __future__ import annotations

from wip_core import sensors, wire


class SensorPath:
    def __init__(self, p: dict, sample_dt: float):
        """sample_dt: model time between two reads (the differenced encoder's variance)."""
        self.units = wire.Units.from_params(p)
        self.sample_dt = sample_dt
        self.suite = sensors.make_sensors(p)

    def read(self, s) -> dict:
        """SI values and variances of one sample: t, gyro, accel (2 channels), encoder."""
        u = self.units
        r = self.suite.read(s)
        out = wire.reading_to_si(r, u)
        v = self.suite.variances(r, self.sample_dt)
        sa = u.accel_scales
        out["var_gyro"] = v["gyro"] / u.T ** 2
        out["var_accel"] = (v["accel_0"] * sa[0] ** 2, v["accel_1"] * sa[1] ** 2)
        out["saturated"] = r.saturated
        return out
