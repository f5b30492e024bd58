"""The headless closed loop: plant -> (sensors -> fusion front end -> observer) -> PID.

One row per control period (COLUMNS), and the loop closed on the true state for scoring
estimators. wip-simulate (wip_core.harness.simulate) writes its rows; the plant node's lockstep
sequence is the same, so a run over DDS gives the same trajectory bit for bit.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from wip_core import params
from wip_core.harness import csvtext
from wip_core.estimation import Observer, make_observer
from wip_core.estimation.fusion import FusionFrontEnd, measurements
from wip_core.dynamics.model import Plant
from wip_core.control.pid import DiscretePID
from wip_core.sensing.sensors import Reading, make_sensors
from wip_core.sensing.timing import Sampler, Schedule

COLUMNS = ("t", "A", "alpha", "alpha_dot", "beta", "beta_dot", "u", "contact",
           "alpha_obs", "alpha_dot_obs", "A_obs", "u_obs",
           # The observer's own A, the wheel it reports, whether the estimate was used, its
           # alpha std (NaN: no covariance), the torque held since the previous sample (what
           # u_obs recovers) and the raw readings (docs/observer.md).
           "A_est", "beta_obs", "beta_dot_obs", "obs_valid", "alpha_std", "u_held",
           "gyro", "accel_0", "accel_1", "encoder_angle", "encoder_velocity",
           # The observer's slip flag (1: encoder distrusted), its test statistic (windowed
           # encoder NIS; NaN: not tested) and whether the sensor model slipped on this
           # sample (the injected truth; docs/slip.md).
           "slip", "slip_statistic", "slip_injected")


@dataclass
class Result:
    rows: list
    plant: Plant
    fallen: bool


def truth_driven(cfg: params.Config, duration: float) -> list:
    """Close the loop on the true state, with what the sensors read at each sample.

    One (TrueSample, Reading, commanded u, encoder slipping) tuple per period: every
    estimator can be scored on the same samples (one in the loop would change the
    trajectory it is scored on).
    """
    cfg = params.config(cfg)
    plant, pid, sensors = Plant(cfg), DiscretePID.from_params(cfg), make_sensors(cfg)
    out = []
    for _ in range(int(round(duration / cfg.dt)) + 1):
        s = plant.sample()
        r = sensors.read(s)
        u = pid.update(s.alpha, s.alpha_dot)
        out.append((s, r, u, bool(sensors.slip_ratio) and sensors.slipping(s.t)))
        plant.advance(u)
    return out


def warm_up(cfg: params.Config) -> None:
    """Run the loop of cfg (plant, sensors, estimator) for two periods on throwaway instances.

    That way its numba code compiles (or loads from the cache) now, not in a node's first
    periods.
    """
    cfg = params.config(cfg)
    closed_loop(cfg.updated({"sensors.timing": "synchronous"}), 2 * cfg.dt)


def closed_loop(cfg: params.Config, duration: float, observer: Observer | None = None,
                on_row=None) -> Result:
    """Run for duration (dimensionless time); stops early when the pendulum falls.

    The sensors are read on sensors.timing's schedule and reach the observer through the
    fusion front end (estimation.fusion), as over ROS; the estimate is made at each control
    instant.
    """
    cfg = params.config(cfg)
    plant = Plant(cfg)
    pid = DiscretePID.from_params(cfg)
    observer = observer or make_observer(cfg)
    sensors = make_sensors(cfg)
    schedule = Schedule(cfg)
    truth = observer.needs_truth
    fe = None if truth else FusionFrontEnd(cfg, observer)
    counts_only = cfg.sensors.model == "datasheet"
    n = int(round(duration / cfg.dt))
    rows = []
    fallen = False
    sampler = None if schedule.synchronous else Sampler(schedule, plant, sensors.read)
    inside = []             # (sample, reading) of the period just integrated
    nan = math.nan
    last = {"gyro": nan, "accel": (nan, nan), "encoder": (nan, nan)}
    for k in range(n + 1):
        s = plant.sample()
        if k and not math.isfinite(s.alpha + s.alpha_dot + s.beta + s.beta_dot):
            fallen = True       # the state blew up in the last period: nothing to estimate
            break
        if schedule.synchronous:
            reading = sensors.read(s)
            if fe is not None:
                for m in measurements(reading, None, s.t):
                    fe.add(m, s.t)
        else:
            done = inside + sampler.at(s)
            for smp, r in done:
                if fe is not None:
                    for m in measurements(r, smp.sensor, smp.stamp, counts_only):
                        fe.add(m, smp.t)
                last.update(channel_values(r, smp.sensor))
            reading = Reading(s.t, last["gyro"], last["accel"], *last["encoder"])
        est = observer.update(s) if truth else fe.estimate(s.t)
        if not est.valid:
            # Hold the last command: a rejected estimate must not reach the torque.
            u = plant.u
        else:
            u = pid.update(est.alpha, est.alpha_dot)
        if fe is not None:
            fe.command(u, s.t)      # the torque held from now on (the UKF forecasts with it)
        cov = est.covariance
        row = (s.t, s.A, s.alpha, s.alpha_dot, s.beta, s.beta_dot, u, s.contact,
               est.alpha, est.alpha_dot, pid.A, est.u,
               math.nan if est.A is None else est.A, est.beta, est.beta_dot, int(est.valid),
               math.nan if cov is None else math.sqrt(max(cov[0][0], 0.0)), s.u,
               reading.gyro, reading.accel[0], reading.accel[1], reading.encoder_angle,
               reading.encoder_velocity, int(est.slip), est.slip_statistic,
               int(bool(sensors.slip_ratio) and sensors.slipping(s.t)))
        rows.append(row)
        if on_row:
            on_row(row)
        if plant.fallen():
            fallen = True
            break
        if len(rows) > n:
            break
        if sampler is None:
            plant.advance(u)
        else:
            inside = sampler.advance(u, (k + 1) * cfg.dt)
    return Result(rows, plant, fallen)


def channel_values(r: Reading, sensor: str) -> dict:
    if sensor == "gyro":
        return {"gyro": r.gyro}
    if sensor == "accel":
        return {"accel": r.accel}
    return {"encoder": (r.encoder_angle, r.encoder_velocity)}


def format_row(row) -> str:
    """One row's CSV text: str of an int, repr of a float (csvtext)."""
    return csvtext.format_row(row)


def write_csv(path: str, rows) -> None:
    """Write the rows under COLUMNS, creating the file's folder."""
    csvtext.write_rows(path, COLUMNS, rows)


def write_table(path: str, table, int_columns=()) -> None:
    """Write a float array (rows x COLUMNS) as write_csv writes the same rows."""
    csvtext.write_table(path, COLUMNS, table, int_columns)
