"""The demo's lockstep loop unrecorded and recorded, side by side in one run (docs/recording.md).

For each variant (unrecorded; --record with zstd MCAP chunks; --record uncompressed) one
wip-bringup run of the demo's loop (inversion observer, markers at 10 Hz): control periods
per second, the recorder's CPU time (user + system, from its own summary), the bag's size
and bytes per period. Ratios are against the unrecorded run of the same round; --rounds
repeats the round, so a load change on the machine shows as spread. Loop rates are a
shared machine's: run it under `flock /work/coord/cpu.lock` and quote the steal.

Then (--realtime-seconds, 0 skips) the default realtime loop at 1 kHz, pinned as bench_ros's
cpu+fifo pins it (the three nodes on the last CPU under SCHED_FIFO; the recorder is left to
the scheduler), unrecorded and recorded (zstd) in turn: deadline misses, samples the plant
did not publish, the latency, and per topic what the publishers counted against the bag.

    .venv/bin/python benchmarks/bench_record.py [--periods 3000] [--rounds 1]
        [--realtime-seconds 30]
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


def pinned() -> list:
    return ["--set", f"ros.cpu={max(os.sched_getaffinity(0))}",
            "--set", "ros.realtime_priority=10"]


def realtime(seconds: float, record: bool, tmp: str, n: int) -> dict:
    """One pinned realtime run of the default loop; its summary, and the bag's counts."""
    from soak_record import bag_counts
    from wip_core import params
    T = params.config(params.load(CONFIG, [])).T
    bag, js = os.path.join(tmp, f"rt{n}"), os.path.join(tmp, f"rt{n}.json")
    argv = [sys.executable, "-m", "wip_bringup.bringup", "--netns", "--config", CONFIG,
            "--quiet", "--mode", "realtime", "--duration", f"{seconds / T:.1f}", *pinned(),
            "--json", js] + (["--record", bag] if record else [])
    env = dict(os.environ, ROS_DOMAIN_ID=str(100 + os.getpid() % 50 + n))
    r = subprocess.run(argv, capture_output=True, text=True, env=env, timeout=seconds + 600)
    if not os.path.exists(js):
        raise SystemExit(f"bench_record: wip-bringup failed ({r.returncode}):\n"
                         + r.stdout[-3000:] + r.stderr[-3000:])
    with open(js, encoding="utf-8") as f:
        s = json.load(f)
    s["exit"] = r.returncode
    s["bag"] = bag_counts(bag)[0] if record else {}
    return s


def realtime_rows(seconds: float, tmp: str) -> None:
    s0 = steal()
    runs = {name: realtime(seconds, rec, tmp, 60 + k)
            for k, (name, rec) in enumerate((("unrecorded", False), ("recorded", True)))}
    st = (steal() - s0) / os.sysconf("SC_CLK_TCK")
    print(f"realtime {seconds:g} s, default loop (inversion, 1 kHz sensors), the nodes pinned "
          f"(cpu+fifo), CPU steal {st:.1f} s over both runs")
    for name, s in runs.items():
        pl, pid = s["plant"], s["pid"]
        print(f"  {name:>10}: exit {s['exit']}, deadline misses {pl['deadline_misses']} of "
              f"{pl['periods']}, samples not published {pl.get('skipped_samples', 0)}, "
              f"fallen {pl['fallen']}, latency p50 {pid['latency_p50_ms']:.2f} ms p99 "
              f"{pid['latency_p99_ms']:.2f} ms", flush=True)
    s = runs["recorded"]
    pl, ob, pi = s["plant"], s["observer"], s["pid"]
    published = {"/wip/true_state": pl["periods"] + 1, "/wip/imu": pl["samples"],
                 "/wip/paper_accel": pl["samples"], "/wip/wheel/joint_states": pl["samples"],
                 "/wip/estimate": ob.get("updates"),
                 "/wip/effort_controller/commands": pi.get("commands")}
    print("  recorded: published (the publisher's summary) -> in the bag")
    for topic, p in published.items():
        n = s["bag"].get(topic, 0)
        print(f"    {topic:<34} {p:8d} -> {n:8d}"
              + ("  (all)" if p == n else f"  ({p - n} lost)" if p > n else
                 f"  ({n - p} more: the watchdog's commands are not counted)"))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--periods", type=int, default=3000)
    ap.add_argument("--rounds", type=int, default=1)
    ap.add_argument("--realtime-seconds", type=float, default=30.0)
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
        if args.realtime_seconds > 0:
            realtime_rows(args.realtime_seconds, tmp)
    return 0


if __name__ == "__main__":
    sys.exit(main())
