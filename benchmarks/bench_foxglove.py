"""Does watching disturb the loop? Realtime 1 kHz runs without and with a Foxglove client.

Each pair, in one run of this script, alternating the order: wip-bringup --mode realtime with
ros.markers_hz = 10 and observer.method = inversion (both), then the same with --foxglove and
@foxglove/ws-protocol's client (test/foxglove_client/subscribe_all.js) subscribed to every
channel, so the server forwards
every topic of the suite (the 1 kHz sensors included) as DDS delivered it. Printed per run:
sensor->command latency p50/p99, deadline misses, sensor rate, the server's CPU and what the
client received; then the ratios with/without of the means over the repeats, and host steal.

    .venv/bin/python benchmarks/bench_foxglove.py [--seconds 20] [--repeats 3] [--method M]
Runs inside a private network namespace (re-executes itself); needs scripts/ensure-venv.sh's
npm ci of test/foxglove_client.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile

from bench_ros import CONFIG, ROOT, bringup, cpu, cpu_ticks, netns_dds_env, steal

CLIENT = os.path.join(ROOT, "test", "foxglove_client", "subscribe_all.js")


def run(watched: bool, seconds: float, T: float, env: dict, method: str, only: str) -> dict:
    args = ["--mode", "realtime", "--duration", repr(seconds / T), "--set", "ros.markers_hz=10",
            "--set", f"observer.method={method}"]
    client = None
    with tempfile.TemporaryDirectory() as d:
        got = os.path.join(d, "client.json")
        if watched:
            args.append("--foxglove")
            client = subprocess.Popen(["node", CLIENT, "ws://127.0.0.1:8765",
                                       repr(seconds + 300), got, only], env=env, cwd=ROOT)
        c0 = cpu_ticks()
        s = bringup(args, env, seconds + 300)
        s["steal"] = steal(c0, cpu_ticks(), sorted(os.sched_getaffinity(0)))
        if client is not None:
            client.wait(60)
            with open(got, encoding="utf-8") as fh:
                s["client"] = json.load(fh)
    return s


def line(name: str, s: dict) -> str:
    pl, pid = s["plant"], s["pid"]
    out = (f"  {name:8s} {pl['wall_s']:5.1f} s: latency p50 {pid['latency_p50_ms']:.3f} ms "
           f"p99 {pid['latency_p99_ms']:.3f} ms, deadline misses {pl['deadline_misses']} of "
           f"{pl['periods']}, sensor rate {pl['sensor_rate_hz']:.0f} Hz, fallen {pl['fallen']}; "
           f"CPU {cpu(s)}")
    if "foxglove" in s and s["foxglove"]:
        fx, c = s["foxglove"], s.get("client", {})
        out += (f"; server CPU {fx['cpu_s']:.1f} s; client got {sum(c['received'].values())} "
                f"messages on {len(c['received'])} channels ({c['bytes'] / 1e6:.1f} MB)")
    return out + f"; {s['steal']}"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=20.0, help="wall seconds per run")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--method", default="inversion",
                    help="observer.method of both runs (default inversion: the observer reads "
                         "the sensor topics, so the plant publishes them in both runs; with "
                         "exact it publishes them only for the client)")
    ap.add_argument("--client-topics", default=".",
                    help="regex of the channels the client subscribes to (default: all)")
    args = ap.parse_args()
    env = netns_dds_env()
    from wip_core import params as P
    T = P.time_unit_s(P.load(CONFIG))
    results = {False: [], True: []}
    for i in range(args.repeats):
        for watched in ((False, True) if i % 2 == 0 else (True, False)):
            s = run(watched, args.seconds, T, env, args.method, args.client_topics)
            results[watched].append(s)
            print(line("watched" if watched else "alone", s), flush=True)

    def mean(key, runs, of="pid"):
        return sum(r[of][key] for r in runs) / len(runs)

    a, b = results[False], results[True]
    for key, of in (("latency_p50_ms", "pid"), ("latency_p99_ms", "pid"),
                    ("deadline_misses", "plant")):
        ma, mb = mean(key, a, of), mean(key, b, of)
        ratio = f"{mb / ma:.2f}" if ma else "n/a (none without)"
        print(f"{key}: alone {ma:.3f}, watched {mb:.3f}: ratio {ratio}")
    load = os.getloadavg()
    print(f"  load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} at the end")
    return 0


if __name__ == "__main__":
    sys.exit(main())
