"""Estimates per second of every observer, side by side, on the same readings.

One paper-parameter trajectory (the closed loop on the true state, so every observer sees the
same samples) is read through the chosen sensor model; each observer then processes the whole
reading sequence (best of --repeat passes, after one warm-up pass that also compiles).
Printed per method: estimates/s, the ratio to the inversion, the rms alpha error over
accepted estimates and the rejected count. Two sample periods: the control period dt = 0.1
(wip-simulate) and 1 ms of real time (the observer node at a 1 kHz sensor rate).

Usage: python benchmarks/bench_observer.py [--duration 200] [--sensors datasheet] [--repeat 3]
       python benchmarks/bench_observer.py --in-loop 300   # the loop closed on each estimator
"""
import argparse
import math
import time

import numpy as np

from wip_core import params
from wip_core.harness import loop
from wip_core.estimation import make_observer

from wip_core.sensing.sensors import make_sensors

METHODS = [
    ("exact", {"observer.method": "exact"}),
    ("small_angle", {"observer.method": "small_angle"}),
    ("inversion", {"observer.method": "inversion"}),
    ("inversion body d=0.5", {"observer.method": "inversion", "sensors.accel_definition": "body"}),
    ("inversion body d*", {"observer.method": "inversion", "sensors.accel_definition": "body",
                           "sensors.mount_distance": "dstar"}),
    ("ukf raw", {"observer.method": "ukf"}),
    ("ukf raw, u unknown", {"observer.method": "ukf", "observer.ukf.use_command": False}),
    ("ukf raw body d=0.5", {"observer.method": "ukf", "sensors.accel_definition": "body"}),
    ("ukf on inversion", {"observer.method": "ukf", "observer.ukf.measure": "inversion"}),
]


def run(p, traj, repeat):
    best = math.inf
    for k in range(repeat + 1):
        obs = make_observer(p)
        truth = obs.needs_truth
        ests = []
        t0 = time.perf_counter()
        for s, r, u, _ in traj:
            ests.append(obs.update(s if truth else r))
            obs.command(u)
        el = time.perf_counter() - t0
        if k > 0:                      # pass 0 warms up (numba compilation, caches)
            best = min(best, el)
    err = [e.alpha - s.alpha for e, (s, *_) in zip(ests, traj) if e.valid]
    rejected = len(traj) - len(err)
    rms = math.sqrt(np.mean(np.square(err))) if err else math.nan
    return len(traj) / best, rms, rejected


def table(base, traj, repeat, title):
    d_star = (1 + base["rho"] ** 2) / (1 + (base["zeta"] + 2) * base["rho"] ** 2 / base["zeta"])
    print(f"\n{title}: {len(traj)} samples")
    print(f"  {'method':24s} {'estimates/s':>12s} {'x inversion':>12s} {'rms alpha err':>14s} "
          f"{'rejected':>9s}")
    results = []
    for name, over in METHODS:
        over = {k: (d_star if v == "dstar" else v) for k, v in over.items()}
        p = params.validate({**base, **over})
        if name.startswith("inversion body") or name.startswith("ukf raw body"):
            # the same trajectory, read by the body-frame accelerometer
            sens = make_sensors(p)
            tr = [(s, sens.read(s), u, slipping) for s, _, u, slipping in traj]
        else:
            tr = traj
        results.append((name,) + run(p, tr, repeat))
    ref = next(r[1] for r in results if r[0] == "inversion")
    for name, rate, rms, rej in results:
        print(f"  {name:24s} {rate:12.0f} {rate / ref:12.2f} {rms:14.3e} {rej:9d}")


# paper_relative (the caption's channels) and, for comparison, paper_relative_all (every
# channel, the same draws on the caption's).
IN_LOOP = [(rel, b, "paper", m) for rel in ("paper_relative", "paper_relative_all")
           for b, m in ((0.003, "inversion"), (0.003, "small_angle"), (0.003, "ukf"),
                        (0.02, "inversion"), (0.05, "inversion"), (0.05, "ukf"))] + [
    ("paper_additive", 0.003, "paper", "inversion"),
    ("datasheet", None, "paper", "inversion"), ("datasheet", None, "paper", "small_angle"),
    ("datasheet", None, "paper", "ukf"), ("datasheet", None, "body", "inversion"),
    ("datasheet", None, "body", "ukf")]


def in_loop(duration):
    """Report whether the loop survives when the estimate drives the PID, seed 0.

    The loop is loop.closed_loop.
    """
    cols = {n: i for i, n in enumerate(loop.COLUMNS)}
    print(f"\nin the loop, {duration:g} time units, seed 0")
    print("| sensors | accel | method | fallen | rms alpha error | rejected | max abs alpha |")
    print("|---|---|---|---|---|---|---|")
    for sm, b, defn, m in IN_LOOP:
        over = {"sensors.model": sm, "sensors.accel_definition": defn, "observer.method": m}
        if b is not None:
            over["sensors.error_bound"] = b
        p = params.validate(over)
        res = loop.closed_loop(p, duration)
        a = np.array(res.rows)
        ok = a[:, cols["obs_valid"]] == 1
        e = (a[:, cols["alpha_obs"]] - a[:, cols["alpha"]])[ok]
        fell = f"yes, t = {a[-1, 0]:.0f}" if res.fallen else "no"
        print(f"| {sm}{'' if b is None else ' ' + str(b)} | {defn} | {m} | {fell} | "
              f"{math.sqrt(np.mean(e ** 2)):.2e} | {(~ok).sum()} | "
              f"{np.abs(a[:, cols['alpha']]).max():.3g} |")


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--duration", type=float, default=200.0, help="model time of the dt = 0.1 run")
    ap.add_argument("--samples-1khz", type=int, default=3000, help="samples of the 1 kHz run")
    ap.add_argument("--sensors", default="datasheet", choices=params.SENSOR_MODELS)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--in-loop", type=float, default=0.0, metavar="DURATION",
                    help="instead: the in-loop table (estimate drives the PID) for DURATION")
    args = ap.parse_args()
    if args.in_loop > 0:
        in_loop(args.in_loop)
        return
    base = params.validate({"sensors.model": args.sensors})
    n = int(round(args.duration / base["dt"])) + 1
    table(base, loop.truth_driven(base, (n - 1) * base["dt"]), args.repeat,
          f"paper parameters, {args.sensors} sensors, sample period dt = {base['dt']}")
    T = params.config(base).T
    dt = 1e-3 / T                       # 1 ms of real time in model units
    fast = params.validate({**base, "dt": dt, "h": dt})
    table(fast, loop.truth_driven(fast, (args.samples_1khz - 1) * fast["dt"]), args.repeat,
          f"1 kHz sampling (dt = 1 ms = {dt:.5f} model units, controller at the same rate)")


if __name__ == "__main__":
    main()
