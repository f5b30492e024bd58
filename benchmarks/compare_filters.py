"""EKF vs UKF: rms alpha error on hard and soft ground, with and without encoder slip.

One run, fixed seeds, one table (docs/slip.md). Every filter of a column is scored on the
same readings: the loop is closed on the true state (as in test_ukf.py), so an estimate
cannot change the trajectory it is scored on. Datasheet sensors, the command known to the
filters, the run that breaks away at t = 0 (initial.beta_dot = 0), 200 time units.

Columns: hard = model hard_horizontal; soft = the paper model (nu = 0.05): breakaway, stop,
sticking, reversal; '+slip' = encoder slip ratio 0.5 on [10k + 0.05, 10k + 2.05) for
k = 1, 3, 5, ... (ten intervals of 2 time units); 'soft |b'|<0.05' = the soft run's samples
with |beta'| < 0.05 only (where the paper says an EKF fails). Rows: the filter, the encoder
resolution (4096 counts per revolution = the datasheet default; 64 = a coarse encoder whose
rate straddles beta' = 0), and slip detection on (default) or off.

    .venv/bin/python benchmarks/compare_filters.py [--duration 200]
"""
from __future__ import annotations

import argparse
import math
import os
import sys
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "src", "wip_core"))

from wip_core import params  # noqa: E402
from wip_core.harness import loop  # noqa: E402
from wip_core.estimation import make_observer  # noqa: E402

CONFIG = os.path.join(ROOT, "config", "wip.yaml")
SLIP_INTERVALS = [v for k in range(1, 20, 2) for v in (10.0 * k + 0.05, 10.0 * k + 2.05)]


def score(p, traj):
    obs = make_observer(p)
    err, flags = [], []
    for s, r, u, _inj in traj:
        e = obs.update(r)
        obs.command(u)
        err.append(e.alpha - s.alpha if e.valid else math.nan)
        flags.append(e.slip)
    return np.array(err), np.array(flags), obs


def rms(e):
    e = e[np.isfinite(e)]
    return math.sqrt(np.mean(e * e)) if len(e) else math.nan


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--duration", type=float, default=200.0)
    args = ap.parse_args(argv)
    base = ["sensors.model=datasheet", "initial.beta_dot=0.0", "seed=0"]
    scen = {"hard": ["model=hard_horizontal"], "hard+slip": ["model=hard_horizontal"],
            "soft": [], "soft+slip": []}
    cols = ["hard", "hard+slip", "soft", "soft+slip", "soft |b'|<0.05"]
    rows = [(m, cpr, det) for cpr in (4096, 64) for m in ("ekf", "ukf") for det in (True, False)]
    table = {r: {} for r in rows}
    extra = {}
    t0 = time.perf_counter()
    for cpr in (4096, 64):
        for name, over in scen.items():
            ov = base + over + [f"sensors.encoder.cpr={cpr}"]
            if name.endswith("slip"):
                ov += ["sensors.encoder.slip_ratio=0.5",
                       f"sensors.encoder.slip_intervals={SLIP_INTERVALS}"]
            p = params.load(CONFIG, ov)
            traj = loop.truth_driven(p, args.duration)
            inj = np.array([x[3] for x in traj])
            near = np.array([abs(x[0].beta_dot) < 0.05 for x in traj])
            for m, c, det in rows:
                if c != cpr:
                    continue
                err, flags, obs = score(
                    params.validate({**p, "observer.method": m, "slip.detect": det}), traj)
                err[:10] = math.nan        # start-up transient of the prior
                table[(m, c, det)][name] = rms(err)
                if name == "soft":
                    table[(m, c, det)][cols[-1]] = rms(np.where(near, err, math.nan))
                if name.endswith("slip"):
                    extra[(m, c, det, name)] = (rms(np.where(inj, err, math.nan)), obs.slip.alarms,
                                                obs.failures)
                else:
                    extra[(m, c, det, name)] = (math.nan, obs.slip.alarms, obs.failures)
    el = time.perf_counter() - t0
    print(f"rms alpha error [rad], datasheet sensors, command known, breakaway run, "
          f"{args.duration:g} time units, seed 0 (one run, {el:.0f} s)")
    head = f"{'filter':<5} {'cpr':>5} {'slip test':>9} " + " ".join(f"{c:>14}" for c in cols)
    print(head)
    for r in rows:
        m, c, det = r
        print(f"{m.upper():<5} {c:>5} {'on' if det else 'off':>9} "
              + " ".join(f"{table[r][k]:>14.3e}" for k in cols))
    print("\nduring the slip intervals only (rms alpha error [rad]; alarms; filter restarts):")
    for (m, c, det, name), (e, al, fail) in sorted(extra.items()):
        if name.endswith("slip"):
            print(f"  {m.upper()} cpr {c:>4} {name:<9} slip test {'on ' if det else 'off'}: "
                  f"{e:.3e}  alarms {al}  restarts {fail}")
    print("\nalarms without slip (false alarms):")
    for (m, c, det, name), (e, al, fail) in sorted(extra.items()):
        if not name.endswith("slip") and det:
            print(f"  {m.upper()} cpr {c:>4} {name:<5}: {al}  restarts {fail}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
