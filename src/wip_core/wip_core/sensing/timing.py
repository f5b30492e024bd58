"""When each sensor is read and what stamp its message carries (sensors.timing). No ROS import.

'synchronous': every sensor is read at once at each control instant (the paper's combined
reading; the realtime plant reads them together at ros.sensor_rate_hz).

'drivers': three independent drivers, as on a real robot. Driver j samples at

    t_n = phase_j + n / rate_j            (seconds; n = 0, 1, ...)

and stamps its message t_n + offset_j + e_n with e_n uniform in (-jitter_j, jitter_j), from a
stream of its own (seeded by ``seed``), so the same seed gives the same stamps. Control period
k (k >= 1) holds the samples with k-1 < t_n / (dt T) <= k; period 0 holds those at t = 0.
The schedule works in the model's time (t / T) like the plant.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from wip_core import params
from .sensors import SENSORS

EPS = 1e-9      # relative: a sample within this of a control instant is at it


@dataclass(frozen=True)
class Sample:
    t: float        # true sample instant (model time)
    stamp: float    # what the message says (model time)
    sensor: str     # one of SENSORS


class Schedule:
    """The samples of each control period, in time order (ties: gyro, accel, encoder)."""

    def __init__(self, cfg: params.Config):
        cfg = params.config(cfg)
        self.synchronous = cfg.sensors.timing == "synchronous"
        self.T = cfg.T
        self.dt = cfg.dt
        self.rate = {k: getattr(cfg.sensors, k).rate_hz * self.T for k in SENSORS}    # per unit
        self.phase = {k: getattr(cfg.sensors, k).phase_s / self.T for k in SENSORS}
        self.offset = {k: getattr(cfg.sensors, k).stamp_offset_s / self.T for k in SENSORS}
        self.jitter = {k: getattr(cfg.sensors, k).stamp_jitter_s / self.T for k in SENSORS}
        self.rng = {k: np.random.default_rng([cfg.seed, 0x717, i]) for i, k in enumerate(SENSORS)}

    def last_index(self, sensor: str, t: float) -> int:
        """Index of the last sample of sensor at or before t (-1: none yet)."""
        x = (t - self.phase[sensor]) * self.rate[sensor]
        return math.floor(x + EPS * max(1.0, abs(x)))

    def count_until(self, sensor: str, k: int) -> int:
        """How many samples of sensor fall in control periods 0..k."""
        if self.synchronous:
            return k + 1
        return self.last_index(sensor, k * self.dt) + 1

    def period(self, k: int) -> list[Sample]:
        """Return the samples of period k; a sample at the period's end carries t = k dt exactly.

        Asked once per period, in order (the jitter streams advance).
        """
        if self.synchronous:
            t = k * self.dt
            return [Sample(t, t, s) for s in SENSORS]
        out = []
        end = k * self.dt
        for s in SENSORS:
            lo = self.last_index(s, (k - 1) * self.dt) + 1 if k > 0 else 0
            hi = self.last_index(s, end)
            for n in range(max(lo, 0), hi + 1):
                t = self.phase[s] + n / self.rate[s]
                if abs(t - end) <= EPS * max(1.0, abs(end)):
                    t = end
                out.append(Sample(t, t + self.offset[s] + self.stamp_error(s), s))
        order = {s: i for i, s in enumerate(SENSORS)}
        out.sort(key=lambda x: (x.t, order[x.sensor]))
        return out

    def stamp_error(self, sensor: str) -> float:
        j = self.jitter[sensor]
        return self.rng[sensor].uniform(-j, j) if j > 0.0 else 0.0


class Sampler:
    """Reads the drivers of a Schedule while a Plant advances.

    The plant node and the headless loop share it. ``read(sample, sensor)`` reads one driver
    (SensorSuite.read, or the plant node's path to SI).
    """

    def __init__(self, schedule: Schedule, plant, read):
        self.plant = plant
        self.read = read
        self._all = self._samples(schedule)
        self._next = None

    @staticmethod
    def _samples(schedule: Schedule):
        k = 0
        while True:
            yield from schedule.period(k)
            k += 1

    def until(self, t_end: float, inclusive: bool) -> list[Sample]:
        """Take the samples with t < t_end (or <= t_end: inclusive) off the schedule."""
        out = []
        tol = EPS * max(1.0, abs(t_end))
        while True:
            if self._next is None:
                self._next = next(self._all)
            smp = self._next
            if not (smp.t < t_end - tol or (inclusive and smp.t <= t_end + tol)):
                return out
            out.append(smp)
            self._next = None

    def advance(self, u: float, t_end: float) -> list:
        """Plant.advance holding u up to t_end; [(sample, reading)] of the drivers on the way."""
        inside = self.until(t_end, False)
        stops = sorted({smp.t for smp in inside})
        states = dict(zip(stops, self.plant.advance(u, stops)))
        return [(smp, self.read(states[smp.t], smp.sensor)) for smp in inside]

    def at(self, s) -> list:
        """[(sample, reading)] of the drivers due at the plant's sample s."""
        return [(smp, self.read(s, smp.sensor)) for smp in self.until(s.t, True)]
