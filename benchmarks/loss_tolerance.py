"""How much sensor-message loss the closed loop survives (docs/reliability.md).

Lockstep runs of the node suite over DDS (wip-bringup, each run in its own private network
namespace and ROS domain) at the paper's parameters (config/wip.yaml), with
ros.sensor_drop_rate = r injected at the observer (each sensor message dropped with
probability r, each topic its own seeded stream), for the UKF and the inversion observer. A
run "stays upright" when the plant reports no fall (|alpha| <= fall_limit) over the whole
duration.

    .venv/bin/python benchmarks/loss_tolerance.py                # the table of docs/reliability.md
    .venv/bin/python benchmarks/loss_tolerance.py --rates 0 0.5 --methods ukf --seeds 0
"""
from __future__ import annotations

import argparse
import csv
import json
import os
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def one_run(method: str, rate: float, seed: int, duration: float, domain: int, tmp: str,
            timeout: float) -> dict:
    js = os.path.join(tmp, f"{method}-{rate}-{seed}.json")
    trace = os.path.join(tmp, f"{method}-{rate}-{seed}.csv")
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    argv = [sys.executable, "-m", "wip_bringup.bringup", "--netns", "--quiet",
            "--config", os.path.join(ROOT, "config", "wip.yaml"), "--mode", "lockstep",
            "--duration", repr(duration), "--seed", str(seed), "--json", js, "--trace", trace,
            "--set", f"observer.method={method}", "--set", f"ros.sensor_drop_rate={rate!r}"]
    t0 = time.monotonic()
    r = subprocess.run(argv, env=env, cwd=ROOT, capture_output=True, text=True, timeout=timeout)
    wall = time.monotonic() - t0
    if os.environ.get("WIP_LOSS_LOG"):      # a folder: every run's output, for a closer look
        with open(os.path.join(os.environ["WIP_LOSS_LOG"], f"{method}-{rate}-{seed}.log"), "w",
                  encoding="utf-8") as fh:
            fh.write(r.stdout + r.stderr)
    if r.returncode not in (0, 1) or not os.path.exists(js):
        raise RuntimeError(f"run {method} {rate} {seed} failed ({r.returncode}):\n"
                           f"{r.stdout}\n{r.stderr}")
    with open(js, encoding="utf-8") as fh:
        s = json.load(fh)
    with open(trace, encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    max_alpha = max(abs(float(x["alpha"])) for x in rows)
    pl, ob = s["plant"], s["observer"]
    return {"method": method, "rate": rate, "seed": seed, "code": r.returncode,
            "fallen": pl["fallen"], "t_end": pl["t"], "periods": pl["periods"],
            "max_alpha": max_alpha, "timeouts": pl["timeouts"],
            "observer_summary": bool(ob.get("updates") is not None),
            "dropped": sum(ob["dropped"].values()), "updates": ob["updates"],
            "invalid": ob["invalid_estimates"], "wall": wall}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rates", type=float, nargs="+", default=[0.0, 0.1, 0.3, 0.5, 0.7, 0.9])
    ap.add_argument("--methods", nargs="+", default=["ukf", "inversion"])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--duration", type=float, default=200.0,
                    help="model time per run (units of sqrt(l/g); 200 = 45.2 s simulated)")
    ap.add_argument("--timeout", type=float, default=300.0, help="wall seconds per run")
    args = ap.parse_args(argv)
    print(f"# lockstep, paper parameters, duration {args.duration:g} "
          f"({args.duration / 0.1:.0f} periods), load average {os.getloadavg()[0]:.2f}",
          flush=True)
    print("method     rate seed  fallen  t_end   max|alpha|  dropped  invalid_estimates  "
          "timeouts  wall_s", flush=True)
    results = []
    domain = 100 + os.getpid() % 50
    with tempfile.TemporaryDirectory() as tmp:
        for method in args.methods:
            for rate in args.rates:
                for seed in args.seeds:
                    domain = domain % 230 + 1
                    r = one_run(method, rate, seed, args.duration, domain, tmp, args.timeout)
                    results.append(r)
                    frac = r["invalid"] / max(r["updates"], 1)
                    print(f"{method:10s} {rate:4.2f} {seed:4d}  "
                          f"{'YES' if r['fallen'] else 'no':6s}"
                          f"  {r['t_end']:6.1f}  {r['max_alpha']:10.4g}  {r['dropped']:7d}  "
                          f"{r['invalid']:6d} ({frac:5.1%})    {r['timeouts']:8d}  "
                          f"{r['wall']:6.1f}", flush=True)
    print(f"# load average at the end {os.getloadavg()[0]:.2f}")
    print("\n| drop rate | " + " | ".join(args.methods) + " |")
    print("|---|" + "---|" * len(args.methods))
    for rate in args.rates:
        cells = []
        for m in args.methods:
            rs = [r for r in results if r["method"] == m and r["rate"] == rate]
            up = sum(not r["fallen"] for r in rs)
            worst = max(r["max_alpha"] for r in rs)
            cells.append(f"{up}/{len(rs)} upright, max abs(alpha) {worst:.3g}")
        print(f"| {rate:g} | " + " | ".join(cells) + " |")
    for m in args.methods:
        ok = [rate for rate in args.rates
              if all(not r["fallen"] for r in results if r["method"] == m and r["rate"] == rate)]
        # the largest rate below which every tried rate stayed upright
        best = None
        for rate in sorted(args.rates):
            if rate in ok:
                best = rate
            else:
                break
        print(f"{m}: largest drop rate with every seed upright (all lower rates too): {best}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
