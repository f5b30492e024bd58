"""Message values -> the core observer's inputs. No ROS import.

The estimator is wip_core.simulate.make_observer(p), the very seam the headless loop uses
(observer.method): 'exact' reads the true state (needs_truth), the others read the sensors.
"""
from __future__ import annotations

import math

from wip_core import simulate, wire
from wip_core.model import TrueSample
from wip_core.sensors import Reading

TRUE_FIELDS = ("A", "alpha", "alpha_dot", "beta", "beta_dot", "alpha_ddot", "beta_ddot",
               "u", "contact", "z")


class Rejected(ValueError):
    def __init__(self, kind: str, detail: str):
        super().__init__(f"{kind}: {detail}")
        self.kind, self.detail = kind, detail


class Bridge:
    def __init__(self, p: dict):
        self.p = p
        self.units = wire.Units.from_params(p)
        warm_up(p)
        self.obs = simulate.make_observer(p)
        self.uses_true_state = bool(getattr(self.obs, "needs_truth", False))
        # The UKF forecasts with the torque the loop commands (closed_loop calls command(u)).
        self.command = getattr(self.obs, "command", None)
        self.dt = p["dt"]
        self.first_ns = 0 if p["ros.mode"] == "lockstep" else None

    def describe(self) -> str:
        src = "the true state" if self.uses_true_state else "the sensor topics"
        return f"{self.p['observer.method']} ({type(self.obs).__name__}) on {src}"

    def slip_diagnostics(self) -> dict:
        """The slip detector's counters (UKF/EKF with the command known), else nothing."""
        det = getattr(self.obs, "slip", None)
        return det.diagnostics() if det is not None else {}

    @staticmethod
    def state_names(n: int) -> list:
        names = simulate.COVARIANCE_ORDER
        return list(names) if len(names) == n else [f"x{i}" for i in range(n)]

    def model_time(self, ns: int, period_ns: int) -> float:
        # Plant.t is periods * dt: rebuild it the same way, not from the rounded stamp.
        if self.first_ns is None:
            self.first_ns = ns
        return round((ns - self.first_ns) / period_ns) * self.dt

    def update_sensors(self, ns, period_ns, gyro, accel, angle, velocity):
        if accel is None:
            raise Rejected("not_measured", "the IMU reports no linear acceleration")
        f = wire.reading_fields_from_si({"gyro": gyro, "accel": accel, "encoder_angle": angle,
                                         "encoder_velocity": velocity}, self.units)
        r = Reading(self.model_time(ns, period_ns), f["gyro"], f["accel"], f["encoder_angle"],
                    f["encoder_velocity"])
        return self.obs.update(r)

    def update_missing(self, ns, period_ns):
        """A period whose reading was lost: a Reading without values, which the core
        observers treat as non-finite (the UKF forecasts, the inversion holds)."""
        nan = math.nan
        return self.obs.update(Reading(self.model_time(ns, period_ns), nan, (nan, nan), nan,
                                       nan))

    def update_true(self, values: dict):
        missing = [k for k in TRUE_FIELDS if k not in values]
        if missing:
            raise Rejected("bad_length", f"true state lacks {missing}")
        kw = {k: values[k] for k in TRUE_FIELDS}
        kw["contact"] = int(kw["contact"])
        return self.obs.update(TrueSample(t=math.nan, **kw))


def warm_up(p: dict) -> None:
    """Run the estimator once on a throwaway instance: its numba code compiles (or loads from
    the cache) now, before the node subscribes, not during the first control periods."""
    from wip_core.model import Plant
    from wip_core.sensors import make_sensors
    obs = simulate.make_observer(p)
    plant, sens = Plant(p), make_sensors(p)
    # Two samples: the UKF's forecast (compiled on its first predict) runs only from the
    # second on. A compile in the loop can outlast the plant's lockstep command timeout.
    for _ in range(2):
        s = plant.sample()
        obs.update(s if getattr(obs, "needs_truth", False) else sens.read(s))
        if getattr(obs, "command", None) is not None:
            obs.command(0.0)
        plant.advance(0.0)


def make_bridge(p: dict) -> Bridge:
    return Bridge(p)
