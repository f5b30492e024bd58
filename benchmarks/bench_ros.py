"""The node suite over real DDS, measured in one run (docs/ros.md quotes its output).

realtime: achieved sensor rate, sensor-to-command latency p50/p99 (from the stamp of the
sample an estimate was made from to the PID handing the command to DDS: two DDS hops and
three nodes' work; the last hop to the plant is not in it), deadline misses, CPU per node.
lockstep: control periods per second, beside the headless closed_loop in the same run.

Each run is repeated per scheduling setting (--tunings), side by side:
  default   the scheduler places the nodes' threads;
  cpu       ros.cpu = the last CPU: every thread of all three nodes on one core;
  cpu+fifo  that, plus ros.realtime_priority = 10 (SCHED_FIFO; needs root or CAP_SYS_NICE).

Runs inside a private network namespace (re-executes itself under scripts/in-netns.sh).
    .venv/bin/python benchmarks/bench_ros.py [--realtime-seconds 60] [--lockstep-periods 3000]
        [--methods exact,inversion] [--tunings default,cpu,cpu+fifo]
"""
from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CONFIG = os.path.join(ROOT, "config", "wip.yaml")


def bringup(args: list, env: dict, timeout: float) -> dict:
    with tempfile.TemporaryDirectory() as d:
        js = os.path.join(d, "s.json")
        r = subprocess.run([sys.executable, "-m", "wip_bringup.bringup", "--config", CONFIG,
                            "--quiet", "--json", js, *args], env=env, cwd=ROOT,
                           capture_output=True, text=True, timeout=timeout)
        if not os.path.exists(js):
            raise SystemExit(f"bench_ros: wip-bringup {args} failed:\n{r.stdout}\n{r.stderr}")
        with open(js, encoding="utf-8") as fh:
            return json.load(fh)


def cpu_ticks() -> dict:
    """Per-CPU (busy, steal) jiffies from /proc/stat ({} where there is none). Steal is time
    the hypervisor ran something else while this VM's CPU had work: a stall no node can
    shorten, so each run reports it beside its tail latencies and misses."""
    out = {}
    try:
        with open("/proc/stat", encoding="ascii") as fh:
            for line in fh:
                f = line.split()
                if f[0].startswith("cpu") and f[0] != "cpu":
                    v = [int(x) for x in f[1:9]]
                    out[int(f[0][3:])] = (v[0] + v[1] + v[2] + v[5] + v[6], v[7])
    except OSError:
        pass
    return out


def steal(before: dict, after: dict, cpus) -> str:
    parts = []
    for c in cpus:
        if c in before and c in after:
            busy = after[c][0] - before[c][0]
            st = after[c][1] - before[c][1]
            parts.append(f"cpu{c} {100.0 * st / max(busy + st, 1):.1f}% of its run time")
    return "steal " + (", ".join(parts) if parts else "not available")


def cpu(s: dict) -> str:
    return "  ".join(f"{k} {s[k].get('cpu_percent', float('nan')):5.1f}%"
                     for k in ("plant", "observer", "pid") if s.get(k))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--realtime-seconds", type=float, default=60.0)
    ap.add_argument("--lockstep-periods", type=int, default=3000)
    ap.add_argument("--methods", default="exact,inversion",
                    help="observer.method values to run (comma-separated)")
    ap.add_argument("--tunings", default="default,cpu,cpu+fifo",
                    help="scheduling settings to run (comma-separated; see above)")
    args = ap.parse_args()
    if os.environ.get("WIP_IN_NETNS") != "1":
        os.execvp("bash", ["bash", os.path.join(ROOT, "scripts", "in-netns.sh"), sys.executable,
                           *sys.argv])
    from wip_core import params as P
    from wip_core import simulate
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               ROS_DOMAIN_ID=str(os.getpid() % 200 + 10))
    p = P.load(CONFIG)
    T = math.sqrt(p["wheel_radius"] / p["rho"] / (p["gamma"] * p["g"]))
    load = os.getloadavg()
    print(f"bench_ros: {os.cpu_count()} CPUs, load average {load[0]:.2f} {load[1]:.2f} "
          f"{load[2]:.2f} at start (other work on the machine shares these cores)")
    print(f"  control period {p['dt']} = {p['dt'] * T * 1e3:.3f} ms; "
          f"sensor rate {p['ros.sensor_rate_hz']:g} Hz requested")
    last_cpu = max(os.sched_getaffinity(0))
    tunings = {"default": [], "cpu": [f"ros.cpu={last_cpu}"],
               "cpu+fifo": [f"ros.cpu={last_cpu}", "ros.realtime_priority=10"]}
    runs = [(m, t) for m in args.methods.split(",") for t in args.tunings.split(",")]
    for t in args.tunings.split(","):
        if t not in tunings:
            raise SystemExit(f"bench_ros: unknown tuning {t!r} (one of {', '.join(tunings)})")

    def cpus(tuning):
        return [last_cpu] if tuning != "default" else sorted(os.sched_getaffinity(0))

    def sets(method, tuning):
        return [a for kv in [f"observer.method={method}", *tunings[tuning]] for a in ("--set", kv)]

    for method, tuning in runs:
        dur = args.realtime_seconds / T
        c0 = cpu_ticks()
        s = bringup(["--mode", "realtime", "--duration", repr(dur), *sets(method, tuning)],
                    env, args.realtime_seconds + 120)
        c1 = cpu_ticks()
        pl, pid = s["plant"], s["pid"]
        refused = s["plant"].get("scheduling", {}).get("refused")
        if refused:
            print(f"  [{tuning}] scheduling refused: {refused}")
        print(f"realtime [{method}, {tuning}] {pl['wall_s']:.1f} s: sensor rate {pl['sensor_rate_hz']:.1f} Hz "
              f"({pl['samples']} samples, {pl['skipped_samples']} not published: loop late), "
              f"periods {pl['periods']}, deadline misses {pl['deadline_misses']}, "
              f"fallen {pl['fallen']}")
        print(f"    sensor->command latency (sample stamp -> PID publishes): p50 "
              f"{pid.get('latency_p50_ms', math.nan):.3f} ms p99 "
              f"{pid.get('latency_p99_ms', math.nan):.3f} ms max "
              f"{pid.get('latency_max_ms', math.nan):.3f} ms")
        print(f"    CPU (of one core, over the run): {cpu(s)};  observer rejected "
              f"{s['observer']['rejected']} {s['observer']['rejected_by_kind'] or ''}, "
              f"unpaired {s['observer']['unpaired']}, PID watchdog trips {pid['watchdog_trips']}")
        print(f"    {steal(c0, c1, cpus(tuning))}")
    for method, tuning in runs:
        q = P.load(CONFIG, [f"observer.method={method}"])
        dur = args.lockstep_periods * p["dt"]
        simulate.closed_loop(q, 2 * p["dt"])                 # compile outside the timing
        t0 = time.perf_counter()
        res = simulate.closed_loop(q, dur)
        head = len(res.rows) / (time.perf_counter() - t0)
        c0 = cpu_ticks()
        s = bringup(["--mode", "lockstep", "--duration", repr(dur), *sets(method, tuning)],
                    env, 600)
        c1 = cpu_ticks()
        pl = s["plant"]
        print(f"lockstep [{method}, {tuning}] {pl['periods']} periods in {pl['wall_s']:.2f} s: "
              f"{pl['periods_per_s']:.1f} periods/s over DDS vs {head:.0f} periods/s headless "
              f"(closed_loop, same run): ratio {head / pl['periods_per_s']:.1f}; timeouts "
              f"{pl['timeouts']}; CPU {cpu(s)}; {steal(c0, c1, cpus(tuning))}")
    load = os.getloadavg()
    print(f"  load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} at the end")
    return 0


if __name__ == "__main__":
    sys.exit(main())
