"""Headless closed loop: plant -> (sensors -> observer) -> PID, one row per control period."""
from __future__ import annotations

import argparse
import math
import os
import sys
from dataclasses import dataclass

from . import params as P
from .estimation import KalmanObserver, Observer, make_observer
from .fusion import FusionFrontEnd, measurements
from .model import Plant
from .pid import DiscretePID
from .sensors import Reading, make_sensors
from .stability import check_gains
from .timing import Sampler, Schedule

COLUMNS = ("t", "A", "alpha", "alpha_dot", "beta", "beta_dot", "u", "contact",
           "alpha_obs", "alpha_dot_obs", "A_obs", "u_obs",
           # added by the sensors/observer issue (docs/observer.md): the observer's own A, the
           # wheel it reports, whether the estimate was used, its alpha std (NaN: no
           # covariance), the torque held since the previous sample (what u_obs recovers)
           # and the raw readings.
           "A_est", "beta_obs", "beta_dot_obs", "obs_valid", "alpha_std", "u_held",
           "gyro", "accel_0", "accel_1", "encoder_angle", "encoder_velocity",
           # added by the slip issue (docs/slip.md): the observer's slip flag (1: encoder
           # distrusted), its test statistic (windowed encoder NIS; NaN: not tested) and
           # whether the sensor model slipped on this sample (the injected truth).
           "slip", "slip_statistic", "slip_injected")


@dataclass
class Result:
    rows: list
    plant: Plant
    fallen: bool


def truth_driven(p: dict, duration: float) -> list:
    """Close the loop on the true state, with what the sensors read at each sample.

    One (TrueSample, Reading, commanded u, encoder slipping) tuple per period: every
    estimator can be scored on the same samples (one in the loop would change the
    trajectory it is scored on).
    """
    plant, pid, sensors = Plant(p), DiscretePID.from_params(p), make_sensors(p)
    out = []
    for _ in range(int(round(duration / p["dt"])) + 1):
        s = plant.sample()
        r = sensors.read(s)
        u = pid.update(s.alpha, s.alpha_dot)
        out.append((s, r, u, bool(sensors.slip_ratio) and sensors.slipping(s.t)))
        plant.advance(u)
    return out


def warm_up(p: dict) -> None:
    """Run the loop of p (plant, sensors, estimator) for two periods on throwaway instances.

    That way its numba code compiles (or loads from the cache) now, not in a node's first
    periods.
    """
    closed_loop(dict(p, **{"sensors.timing": "synchronous"}), 2 * p["dt"])


def closed_loop(p: dict, duration: float, observer: Observer | None = None,
                on_row=None) -> Result:
    """Run for duration (dimensionless time); stops early when the pendulum falls.

    The sensors are read on sensors.timing's schedule and reach the observer through the
    fusion front end (wip_core.fusion), as over ROS; the estimate is made at each control
    instant.
    """
    plant = Plant(p)
    pid = DiscretePID.from_params(p)
    observer = observer or make_observer(p)
    sensors = make_sensors(p)
    schedule = Schedule(p)
    truth = observer.needs_truth
    fe = None if truth else FusionFrontEnd(p, observer)
    counts_only = p["sensors.model"] == "datasheet"
    n = int(round(duration / p["dt"]))
    rows = []
    fallen = False
    sampler = None if schedule.synchronous else Sampler(schedule, plant, sensors.read)
    inside = []             # (sample, reading) of the period just integrated
    nan = math.nan
    last = {"gyro": nan, "accel": (nan, nan), "encoder": (nan, nan)}
    for k in range(n + 1):
        s = plant.sample()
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
            inside = sampler.advance(u, (k + 1) * p["dt"])
    return Result(rows, plant, fallen)


def channel_values(r: Reading, sensor: str) -> dict:
    if sensor == "gyro":
        return {"gyro": r.gyro}
    if sensor == "accel":
        return {"accel": r.accel}
    return {"encoder": (r.encoder_angle, r.encoder_velocity)}


def format_row(row) -> str:
    return ",".join(str(v) if isinstance(v, int) else repr(float(v)) for v in row)


def write_csv(path: str, rows) -> None:
    """Write the rows under COLUMNS, creating the file's folder."""
    folder = os.path.dirname(path)
    if folder:
        os.makedirs(folder, exist_ok=True)
    with open(path, "w", encoding="utf-8", newline="\n") as fh:
        fh.write(",".join(COLUMNS) + "\n")
        for r in rows:
            fh.write(format_row(r) + "\n")


def default_config() -> str | None:
    path = os.path.join(os.getcwd(), "config", "wip.yaml")
    return path if os.path.exists(path) else None


def common_args(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("--config", default=None,
                    help="parameter file in ros__parameters form (default: ./config/wip.yaml "
                         "if present, else the built-in defaults, which equal it)")
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                    help="override one parameter, e.g. --set nu=0.1 (repeatable)")


def load_params(args) -> dict:
    overrides = list(args.set)
    if getattr(args, "seed", None) is not None:
        overrides.append(f"seed={args.seed}")
    return P.load(args.config or default_config(), overrides)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="wip-simulate", description=__doc__)
    common_args(ap)
    ap.add_argument("--duration", type=float, default=100.0, help="dimensionless time to run")
    ap.add_argument("--seed", type=int, default=None, help="sensor-noise seed (parameter 'seed')")
    ap.add_argument("--out", default="wip.csv", help="CSV file to write")
    args = ap.parse_args(argv)
    try:
        p = load_params(args)
        if not (args.duration > 0 and math.isfinite(args.duration)):
            raise P.ParameterError("--duration", args.duration, "a finite value > 0")
        observer = make_observer(p)
        make_sensors(p)          # a bad sensor parameter is refused here, not mid-run
    except P.ParameterError as e:
        print(f"wip-simulate: {e}", file=sys.stderr)
        return 2
    gains = check_gains(p)
    if not gains.stable:
        # wip-simulate runs experiments: it warns, whatever allow_unstable_gains says.
        print(f"wip-simulate: warning: {gains.reason}", file=sys.stderr)
    res = closed_loop(p, args.duration, observer=observer)
    try:
        write_csv(args.out, res.rows)
    except OSError as e:
        print(f"wip-simulate: cannot write {args.out}: {e.strerror}", file=sys.stderr)
        return 2
    pl = res.plant
    y = pl.y
    print(f"wip-simulate: model={p['model']} periods={pl.periods} t={pl.t:g} "
          f"fallen={'yes' if res.fallen else 'no'} "
          f"max|alpha|={max(abs(r[2]) for r in res.rows):.4g} rad")
    print(f"  final: A={y[0]:.6g} alpha={y[1]:.6g} alpha'={y[2]:.6g} beta={y[3]:.6g} "
          f"beta'={y[4]:.6g} contact={pl.mode}")
    print(f"  events: wheel stops={pl.counts[0]} breakaways={pl.counts[1]} "
          f"chattering-guard steps={pl.counts[2]}")
    if p["observer.method"] != "exact":
        err = [r[8] - r[2] for r in res.rows if r[15]]
        rms = math.sqrt(sum(e * e for e in err) / len(err)) if err else math.nan
        print(f"  observer: {p['observer.method']} sensors={p['sensors.model']}/"
              f"{p['sensors.accel_definition']} rejected={len(res.rows) - len(err)} "
              f"rms(alpha_obs - alpha)={rms:.3g} rad")
        det = observer.slip if isinstance(observer, KalmanObserver) else None
        if det is not None and det.enabled:
            inj = sum(r[COLUMNS.index("slip_injected")] for r in res.rows)
            print(f"  slip: flagged {det.flagged} samples in {det.episodes} episodes "
                  f"({det.alarms} alarms, threshold {det.threshold:.3g}); injected {inj} samples")
    print(f"  wrote {args.out} ({len(res.rows)} rows)")
    return 1 if res.fallen else 0


if __name__ == "__main__":
    sys.exit(main())
