"""How far the paper's relative sensor errors move the wheel's first stop (docs/observer.md).

The loop of config/wip.yaml (paper parameters, initial beta' = 0.5) is closed on the
inversion observer (with the exact observer the sensors do not steer the loop and nothing
moves); the first stop is the first located instant where the contact sticks
(Plant.events, mode 0), near t = 523. Printed per bound and seed: the stop time of
paper_relative (the caption's channels: a2, gyro, encoder rate) and of paper_relative_all
(every channel; the same draws on the caption's channels) and their shift from the ideal
sensors' stop, then the largest |shift| over the seeds and, with --seeds N > 3, the
spread over seeds 0..N-1.

Usage: python benchmarks/first_stop_shift.py [--bounds 0.02] [--seeds 3] [--duration 600]
"""
import argparse
import math
import os

import numpy as np

from wip_core.harness import loop
from wip_core import params

CONFIG = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "config",
                      "wip.yaml")
MODELS = ("paper_relative", "paper_relative_all")


def first_stop(p: dict, duration: float) -> float:
    """Return the first located stick instant of the closed loop of p (NaN: none)."""
    res = loop.closed_loop(p, duration)
    return next((t for t, mode in res.plant.events if mode == 0), math.nan)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--bounds", default="0.02", help="error bounds b, comma-separated")
    ap.add_argument("--seeds", type=int, default=3, help="seeds 0..N-1")
    ap.add_argument("--duration", type=float, default=600.0)
    ap.add_argument("--observer", default="inversion")
    args = ap.parse_args(argv)
    sets = [f"observer.method={args.observer}"]
    ref = first_stop(params.load(CONFIG, sets + ["sensors.model=ideal"]), args.duration)
    print(f"ideal sensors, {args.observer} observer: first stop t = {ref:.6f}")
    for b in (float(v) for v in args.bounds.split(",")):
        shifts = {}
        for m in MODELS:
            shifts[m] = []
            for seed in range(args.seeds):
                p = params.load(CONFIG, sets + [f"sensors.model={m}", f"sensors.error_bound={b}",
                                                f"seed={seed}"])
                t = first_stop(p, args.duration)
                shifts[m].append(100.0 * (t / ref - 1.0))
                print(f"  b = {b:g} {m:19s} seed {seed:3d}: t = {t:.6f} "
                      f"shift {shifts[m][-1]:+.4f} %")
        for m in MODELS:
            s = np.array(shifts[m])
            line = f"b = {b:g} {m}: max |shift| {np.abs(s).max():.3f} % over {s.size} seeds"
            if s.size > 3:
                line += (f"; mean {s.mean():+.3f} %, sd {s.std(ddof=1):.3f} %, median |shift| "
                         f"{np.median(np.abs(s)):.3f} %, {np.mean(np.abs(s) <= 0.04):.0%} "
                         "within 0.04 %")
            print(line)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
