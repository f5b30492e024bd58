"""The node suite over real DDS, measured in one run (docs/ros.md quotes its output).

realtime: achieved sensor rate, sensor-to-command latency p50/p99 (from the stamp of the
sample an estimate was made from to the PID handing the command to DDS: two DDS hops and
three nodes' work; the last hop to the plant is not in it), deadline misses, CPU per node.
lockstep: control periods per second, beside the headless closed_loop and a raw rclpy
three-process chain (raw_chain.py: the loop's messages passed on, no work) in the same run.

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


def netns_dds_env() -> dict:
    """Re-execute this script in a private network namespace unless in one; return its DDS env.

    The environment keeps discovery on loopback, in a ROS domain of this run's own.
    """
    if os.environ.get("WIP_IN_NETNS") != "1":
        os.execvp("bash", ["bash", os.path.join(ROOT, "scripts", "in-netns.sh"), sys.executable,
                           *sys.argv])
    return dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
                ROS_DOMAIN_ID=str(os.getpid() % 200 + 10))


def bringup(args: list, env: dict, timeout: float, config: str = CONFIG) -> dict:
    with tempfile.TemporaryDirectory() as d:
        js = os.path.join(d, "s.json")
        r = subprocess.run([sys.executable, "-m", "wip_bringup.bringup", "--config", config,
                            "--quiet", "--json", js, *args], env=env, cwd=ROOT,
                           capture_output=True, text=True, timeout=timeout)
        if not os.path.exists(js):
            raise SystemExit(f"bench_ros: wip-bringup {args} failed:\n{r.stdout}\n{r.stderr}")
        with open(js, encoding="utf-8") as fh:
            return json.load(fh)


def cpu_ticks() -> tuple[float, dict]:
    """Return (monotonic time, per-CPU steal jiffies) from /proc/stat ({} where there is none).

    Steal is time the hypervisor kept this VM's CPU from running while it had work: a stall
    no node can shorten, so each run reports it beside its tail latencies and misses.
    """
    out = {}
    try:
        with open("/proc/stat", encoding="ascii") as fh:
            for line in fh:
                f = line.split()
                if f[0].startswith("cpu") and f[0] != "cpu":
                    out[int(f[0][3:])] = int(f[8])
    except (OSError, IndexError, ValueError):
        pass
    return time.monotonic(), out


def steal(before: tuple, after: tuple, cpus) -> str:
    hz = os.sysconf("SC_CLK_TCK")
    wall = max(after[0] - before[0], 1e-9)
    parts = [f"cpu{c} {1e3 * (after[1][c] - before[1][c]) / hz / wall:.0f} ms/s"
             for c in cpus if c in before[1] and c in after[1]]
    return "host steal " + (", ".join(parts) if parts else "not available")


def sleep_loop_floor(cpu_index: int, seconds: float) -> str:
    """Measure the machine's own floor, for comparison.

    The floor is a bare 1 kHz time.sleep loop, nothing else, pinned like the tuned runs
    (SCHED_FIFO where permitted). Its lateness is the host's scheduling noise that any node on
    this CPU sees as well.
    """
    ticks0 = cpu_ticks()
    pid = os.fork()
    if pid == 0:      # the child measures; the parent only waits
        os.sched_setaffinity(0, {cpu_index})
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))
        except OSError:
            pass
        t0 = time.monotonic()
        n = int(seconds * 1000)
        with open(f"/tmp/bench_ros_floor_{os.getpid()}", "w", encoding="ascii") as fh:
            for i in range(n):
                target = t0 + i * 1e-3
                d = target - time.monotonic()
                if d > 0:
                    time.sleep(d)
                fh.write(f"{time.monotonic() - target}\n")
        os._exit(0)
    os.waitpid(pid, 0)
    path = f"/tmp/bench_ros_floor_{pid}"
    with open(path, encoding="ascii") as fh:
        lates = sorted(float(x) for x in fh)
    os.unlink(path)

    def q(f):
        return lates[min(len(lates) - 1, int(f * len(lates)))] * 1e3

    return (f"bare 1 kHz sleep loop on cpu{cpu_index}, {seconds:g} s: lateness p50 {q(0.5):.3f} "
            f"ms p99 {q(0.99):.3f} ms max {lates[-1] * 1e3:.1f} ms; "
            f"{steal(ticks0, cpu_ticks(), [cpu_index])}")


def raw_chain(periods: int, env: dict, tuning_sets: list) -> float:
    """Periods/s of three rclpy processes passing the loop's messages on (raw_chain.py).

    Pinned like the suite's nodes when the tuning pins them (ros.cpu).
    """
    script = os.path.join(ROOT, "benchmarks", "raw_chain.py")
    cpu = next((kv.split("=")[1] for kv in tuning_sets if kv.startswith("ros.cpu=")), None)
    pre = ["taskset", "-c", cpu] if cpu is not None else []
    env = dict(env, FASTRTPS_DEFAULT_PROFILES_FILE=env.get(
        "FASTRTPS_DEFAULT_PROFILES_FILE", os.path.join(ROOT, "src", "wip_ros", "wip_ros",
                                                       "fastdds_discovery.xml")))
    others = [subprocess.Popen([*pre, sys.executable, script, role, "0"], env=env)
              for role in ("observer", "pid")]
    try:
        r = subprocess.run([*pre, sys.executable, script, "plant", str(periods)], env=env,
                           capture_output=True, text=True, timeout=600)
    finally:
        for proc in others:
            proc.send_signal(2)
        for proc in others:
            proc.wait(timeout=10)
    for line in r.stdout.splitlines():
        if line.startswith("periods_per_s "):
            return float(line.split()[1])
    raise SystemExit(f"bench_ros: raw_chain failed:\n{r.stdout}\n{r.stderr}")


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
    env = netns_dds_env()
    from wip_core.harness import loop
    from wip_ros import ros_params
    p = ros_params.load(CONFIG)
    T = math.sqrt(p["wheel_radius"] / p["rho"] / (p["gamma"] * p["g"]))
    load = os.getloadavg()
    print(f"bench_ros: {os.cpu_count()} CPUs, load average {load[0]:.2f} {load[1]:.2f} "
          f"{load[2]:.2f} at start (other work on the machine shares these cores)")
    print(f"  control period {p['dt']} = {p['dt'] * T * 1e3:.3f} ms; "
          f"sensor rate {p['ros.sensor_rate_hz']:g} Hz requested")
    last_cpu = max(os.sched_getaffinity(0))
    tunings = {"default": [], "cpu": [f"ros.cpu={last_cpu}"],
               "cpu+fifo": [f"ros.cpu={last_cpu}", "ros.realtime_priority=10"]}
    for t in args.tunings.split(","):
        if t not in tunings:
            raise SystemExit(f"bench_ros: unknown tuning {t!r} (one of {', '.join(tunings)})")
    runs = [(m, t) for m in args.methods.split(",") for t in args.tunings.split(",")]
    print("  " + sleep_loop_floor(last_cpu, min(20.0, args.realtime_seconds)))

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
        print(f"realtime [{method}, {tuning}] {pl['wall_s']:.1f} s: sensor rate "
              f"{pl['sensor_rate_hz']:.1f} Hz "
              f"({pl['samples']} samples, {pl['skipped_samples']} not published: loop late), "
              f"periods {pl['periods']}, deadline misses {pl['deadline_misses']}, "
              f"fallen {pl['fallen']}")
        print(f"    sensor->command latency (sample stamp -> PID publishes): p50 "
              f"{pid.get('latency_p50_ms', math.nan):.3f} ms p99 "
              f"{pid.get('latency_p99_ms', math.nan):.3f} ms max "
              f"{pid.get('latency_max_ms', math.nan):.3f} ms")
        print(f"    CPU (of one core, over the run): {cpu(s)};  observer rejected "
              f"{s['observer']['rejected']} {s['observer']['rejected_by_kind'] or ''}, "
              f"invalid estimates {s['observer']['invalid_estimates']}, "
              f"PID watchdog trips {pid['watchdog_trips']}")
        print(f"    {steal(c0, c1, cpus(tuning))}")
    floors = {}
    for tuning in args.tunings.split(","):
        floors[tuning] = raw_chain(args.lockstep_periods, env, tunings[tuning])
        print(f"lockstep floor [{tuning}]: a raw rclpy three-process chain (raw_chain.py, the "
              f"loop's messages and QoS, no work) {floors[tuning]:.1f} periods/s")
    for method, tuning in runs:
        q = ros_params.load(CONFIG, [f"observer.method={method}"])
        dur = args.lockstep_periods * p["dt"]
        loop.closed_loop(q, 2 * p["dt"])                 # compile outside the timing
        t0 = time.perf_counter()
        res = loop.closed_loop(q, dur)
        head = len(res.rows) / (time.perf_counter() - t0)
        c0 = cpu_ticks()
        s = bringup(["--mode", "lockstep", "--duration", repr(dur), *sets(method, tuning)],
                    env, 600)
        c1 = cpu_ticks()
        pl = s["plant"]
        print(f"lockstep [{method}, {tuning}] {pl['periods']} periods in {pl['wall_s']:.2f} s: "
              f"{pl['periods_per_s']:.1f} periods/s over DDS vs {head:.0f} periods/s headless "
              f"(closed_loop, same run): ratio {head / pl['periods_per_s']:.1f}; "
              f"{pl['periods_per_s'] / floors[tuning]:.0%} of the raw chain; timeouts "
              f"{pl['timeouts']}; CPU {cpu(s)}; {steal(c0, c1, cpus(tuning))}")
    load = os.getloadavg()
    print(f"  load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} at the end")
    return 0


if __name__ == "__main__":
    sys.exit(main())
