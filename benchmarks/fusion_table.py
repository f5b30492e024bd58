"""Rms alpha error of the observers in the closed loop against the sensor timing.

The headless loop (wip_core.harness.loop.closed_loop, the estimate drives the PID) runs for
--duration model time units per case, with the sensors either read synchronously (one combined
reading at each control instant: the baseline) or through three drivers
(sensors.timing=drivers: gyro, accelerometer and encoder streams, each with its own rate,
phase, stamp offset and stamp jitter). Two observer setups in every row:

  ukf        observer.method=ukf, sensors.model=datasheet, sensors.accel_definition=body
  inversion  observer.method=inversion with the paper's sensors (config defaults:
             paper_relative, accel_definition=paper, error bound 0.003)

Tables (markdown, on stdout):
  1. encoder rate 1000 / 200 / 100 / 50 Hz (gyro 200 Hz, accel 100 Hz), plus the synchronous row
  2. accelerometer rate 1000 / 200 / 100 / 50 Hz (gyro 200 Hz, encoder 50 Hz)
  3. stamp offsets 0 / 1 / 3 ms on all three drivers, and 1 / 3 ms on the encoder only
     (gyro 200 Hz, accel 100 Hz, encoder 50 Hz)

Per cell: the mean over seeds of the rms alpha error [rad] over valid estimates, the max over
seeds in parentheses, the fraction of valid estimates when below 1, "FELL at t=..." (model
time) for each seed whose pendulum fell, and "ERROR ..." when a run raised (traceback on
stderr). The wall time of each run goes to stderr.

Usage: .venv/bin/python benchmarks/fusion_table.py [--duration 200] [--seeds 3] [--workers 2]
"""
import argparse
from concurrent import futures
import math
import os
import sys
import time
import traceback

import numpy as np

from wip_core import params
from wip_core.harness import loop


CONFIG = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "config", "wip.yaml")

OBSERVERS = [
    ("ukf (datasheet, body accel)",
     ["observer.method=ukf", "sensors.model=datasheet", "sensors.accel_definition=body"]),
    ("inversion (paper sensors)", ["observer.method=inversion"]),
]

DRIVERS = ("gyro", "accel", "encoder")


def drivers(gyro=200.0, accel=100.0, encoder=50.0, offset_s=None):
    """Return the overrides for drivers timing; offset_s: {driver: stamp_offset_s} (others 0)."""
    offset_s = offset_s or {}
    ov = ["sensors.timing=drivers"]
    for name, rate in zip(DRIVERS, (gyro, accel, encoder)):
        ov += [f"sensors.{name}.rate_hz={rate}", f"sensors.{name}.phase_s=0.0",
               f"sensors.{name}.stamp_offset_s={offset_s.get(name, 0.0)}",
               f"sensors.{name}.stamp_jitter_s=0.0"]
    return ov


TABLES = [
    ("Encoder rate (gyro 200 Hz, accel 100 Hz, stamp offsets 0)",
     [("synchronous (baseline)", ["sensors.timing=synchronous"])]
     + [(f"encoder {r:g} Hz", drivers(encoder=r)) for r in (1000.0, 200.0, 100.0, 50.0)]),
    ("Accelerometer rate (gyro 200 Hz, encoder 50 Hz, stamp offsets 0)",
     [(f"accel {r:g} Hz", drivers(accel=r)) for r in (1000.0, 200.0, 100.0, 50.0)]),
    ("Stamp offset (gyro 200 Hz, accel 100 Hz, encoder 50 Hz)",
     [(f"all three {ms:g} ms", drivers(offset_s={d: ms * 1e-3 for d in DRIVERS}))
      for ms in (0.0, 1.0, 3.0)]
     + [(f"encoder only {ms:g} ms", drivers(offset_s={"encoder": ms * 1e-3}))
        for ms in (1.0, 3.0)]),
]


def one_run(overrides, duration):
    """(rms, valid fraction, fall time or None, wall s, error text or None) of one closed loop."""
    t0 = time.perf_counter()
    try:
        p = params.load(CONFIG, overrides)
        res = loop.closed_loop(p, duration)
        r = np.array(res.rows)
        ok = r[:, 15] == 1
        err = r[ok, 8] - r[ok, 2]
        rms = math.sqrt(np.mean(err ** 2)) if ok.any() else math.nan
        fell = float(r[-1, 0]) if res.fallen else None
        return rms, float(ok.mean()), fell, time.perf_counter() - t0, None
    except Exception:
        return math.nan, math.nan, None, time.perf_counter() - t0, traceback.format_exc()


def cell(runs):
    """Text of one table cell from the runs over seeds."""
    errors = [e for *_, e in runs if e]
    if errors:
        return f"ERROR ({len(errors)}/{len(runs)} seeds): " + errors[0].strip().splitlines()[-1]
    rms = [r[0] for r in runs if not math.isnan(r[0])]
    text = f"{np.mean(rms):.2e} (max {max(rms):.2e})" if rms else "no valid estimate"
    valid = np.mean([r[1] for r in runs])
    if valid < 1:
        text += f", valid {valid:.4f}"
    falls = [(seed, r[2]) for seed, r in enumerate(runs) if r[2] is not None]
    if falls:
        text += ", " + ", ".join(f"FELL at t={t:.1f} (seed {s})" for s, t in falls)
    return text


def main():
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--duration", type=float, default=200.0, help="model time of each run")
    ap.add_argument("--seeds", type=int, default=3, help="seeds 0 .. N-1 per cell")
    ap.add_argument("--workers", type=int, default=2, help="parallel processes")
    args = ap.parse_args()

    jobs = {}          # (table, row, observer, seed) -> overrides
    for ti, (_, rows) in enumerate(TABLES):
        for ri, (_, row_ov) in enumerate(rows):
            for oi, (_, obs_ov) in enumerate(OBSERVERS):
                for seed in range(args.seeds):
                    jobs[ti, ri, oi, seed] = obs_ov + row_ov + [f"seed={seed}"]

    t_start = time.perf_counter()
    results = {}
    with futures.ProcessPoolExecutor(max_workers=args.workers) as pool:
        futs = {pool.submit(one_run, ov, args.duration): key for key, ov in jobs.items()}
        for fut in futures.as_completed(futs):
            key = futs[fut]
            results[key] = res = fut.result()
            ti, ri, oi, seed = key
            print(f"  {TABLES[ti][1][ri][0]:24s} {OBSERVERS[oi][0].split()[0]:9s} seed {seed}: "
                  f"{res[3]:.2f} s wall", file=sys.stderr)
            if res[4]:
                print(f"ERROR in {jobs[key]}:\n{res[4]}", file=sys.stderr)
    wall = time.perf_counter() - t_start

    p = params.load(CONFIG)
    period_ms = p["dt"] * params.config(p).T * 1e3
    print(f"rms alpha error [rad] in the closed loop, {args.duration:g} model time units "
          f"({int(round(args.duration / p['dt']))} control periods of {period_ms:.1f} ms), "
          f"mean over seeds 0..{args.seeds - 1} (max over seeds)")
    for ti, (title, rows) in enumerate(TABLES):
        print(f"\n### {ti + 1}. {title}\n")
        print("| sensor timing | " + " | ".join(n for n, _ in OBSERVERS) + " |")
        print("|---|" + "---|" * len(OBSERVERS))
        for ri, (name, _) in enumerate(rows):
            cells = [cell([results[ti, ri, oi, s] for s in range(args.seeds)])
                     for oi in range(len(OBSERVERS))]
            print(f"| {name} | " + " | ".join(cells) + " |")
    print(f"\n{len(jobs)} runs, {wall:.1f} s wall with {args.workers} workers")


if __name__ == "__main__":
    main()
