"""The demo's lockstep loop unrecorded and recorded, side by side in one run (docs/recording.md).

For each variant (unrecorded; --record with zstd MCAP chunks; --record uncompressed) one
wip-bringup run of the demo's loop (inversion observer, markers at 10 Hz): control periods
per second, the recorder's CPU time (user + system, from its own summary), the bag's size
and bytes per period. Ratios are against the unrecorded run of the same round; --rounds
repeats the round, so a load change on the machine shows as spread. Loop rates are a
shared machine's: run it under `flock /work/coord/cpu.lock` and quote the steal.

    .venv/bin/python benchmarks/bench_record.py [--periods 3000] [--rounds 1]
"""
from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CONFIG = os.path.join(ROOT, "config", "wip.yaml")
VARIANTS = (("unrecorded", None), ("zstd", "zstd"), ("none", "none"))


def steal() -> int:
    with open("/proc/stat", encoding="utf-8") as f:
        return int(f.readline().split()[8])


def run(periods: int, compression: str | None, tmp: str, n: int) -> dict:
    bag = os.path.join(tmp, f"bag{n}")
    js = os.path.join(tmp, f"s{n}.json")
    argv = [sys.executable, "-m", "wip_bringup.bringup", "--netns", "--config", CONFIG,
            "--quiet", "--mode", "lockstep", "--duration", str(periods * 0.1),
            "--set", "observer.method=inversion", "--set", "ros.markers_hz=10",
            "--set", "ros.command_timeout=10.0", "--json", js]
    if compression:
        argv += ["--record", bag, "--chunk-compression", compression]
    env = dict(os.environ, ROS_DOMAIN_ID=str(100 + os.getpid() % 50 + n))
    r = subprocess.run(argv, capture_output=True, text=True, env=env, timeout=3600)
    if r.returncode != 0:
        raise SystemExit(f"bench_record: wip-bringup failed ({r.returncode}):\n"
                         + r.stdout[-3000:] + r.stderr[-3000:])
    with open(js, encoding="utf-8") as f:
        pl = json.load(f)["plant"]
    out = {"periods_per_s": pl["periods_per_s"], "periods": pl["periods"]}
    if compression:
        m = re.search(r"wip-record: .* messages, cpu ([0-9.]+) s", r.stdout)
        out["recorder_cpu_s"] = float(m.group(1)) if m else float("nan")
        out["bag_bytes"] = sum(os.path.getsize(os.path.join(bag, f)) for f in os.listdir(bag))
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--periods", type=int, default=3000)
    ap.add_argument("--rounds", type=int, default=1)
    args = ap.parse_args()
    hz = os.sysconf("SC_CLK_TCK")
    with tempfile.TemporaryDirectory() as tmp:
        n = 0
        for rnd in range(args.rounds):
            s0 = steal()
            res = {}
            for name, comp in VARIANTS:
                res[name] = run(args.periods, comp, tmp, n)
                n += 1
            st = (steal() - s0) / hz
            base = res["unrecorded"]["periods_per_s"]
            print(f"round {rnd + 1}: {args.periods} periods, demo loop (inversion, markers 10 Hz),"
                  f" CPU steal {st:.1f} s over the round")
            for name, _c in VARIANTS:
                r = res[name]
                line = (f"  {name:>10}: {r['periods_per_s']:7.1f} periods/s "
                        f"({r['periods_per_s'] / base:5.2f} x unrecorded)")
                if "bag_bytes" in r:
                    line += (f"  recorder cpu {r['recorder_cpu_s']:6.2f} s  bag "
                             f"{r['bag_bytes'] / 1e6:6.2f} MB "
                             f"({r['bag_bytes'] / (r['periods'] + 1):6.0f} B/period)")
                print(line, flush=True)
            z, u = res["zstd"], res["none"]
            print(f"  zstd / none: bag size {z['bag_bytes'] / u['bag_bytes']:.3f}, recorder cpu "
                  f"{z['recorder_cpu_s'] / u['recorder_cpu_s']:.3f}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
