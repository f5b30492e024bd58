"""Does watching disturb the loop? Realtime 1 kHz runs without and with a Foxglove client.

Each round, in one run of this script, rotating the order: wip-bringup --mode realtime with
ros.markers_hz = 10 and observer.method = inversion (all runs), then the same with --foxglove
and @foxglove/ws-protocol's client (test/foxglove_client/subscribe_all.js) subscribed to every
channel, so the server forwards every topic of the suite (the 1 kHz sensors included) as DDS
delivered it: once per --client-nice. The client stands for the Foxglove app, which usually
runs on the user's own computer; here it shares the loop's two cores, so it is run at the
server's SCHED_IDLE as well as at niceness 0, the app on the robot's computer. Printed per run:
sensor->command latency p50/p99, deadline misses, sensor rate, the server's CPU and what the
client received; then the ratios watched/alone of the means over the rounds, and host steal.

    .venv/bin/python benchmarks/bench_foxglove.py [--seconds 20] [--repeats 3] [--method M]
        [--client-nice idle,0]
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


def run(watched: int | str | None, seconds: float, T: float, env: dict, method: str,
        only: str, server: list) -> dict:
    """Run one bring-up; watched: the client's niceness or "idle", None: no server, no client."""
    args = ["--mode", "realtime", "--duration", repr(seconds / T), "--set", "ros.markers_hz=10",
            "--set", f"observer.method={method}"]
    client = None
    with tempfile.TemporaryDirectory() as d:
        got = os.path.join(d, "client.json")
        if watched is not None:
            args += ["--foxglove", *(f"--foxglove-arg={a}" for a in server)]
            prio = (["chrt", "--idle", "0"] if watched == "idle"
                    else ["nice", "-n", str(watched)])
            client = subprocess.Popen([*prio, "node", CLIENT,
                                       "ws://127.0.0.1:8765",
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
           f"{pl['periods']}, sensor rate {pl['sensor_rate_hz']:.0f} Hz, fallen {pl['fallen']}, "
           f"estimates {s['observer']['updates']}, read timer rephased "
           f"{s['observer'].get('read_timer_rephased', '-')}; "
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
    ap.add_argument("--client-nice", default="idle,0",
                    help="comma-separated niceness of the client, or idle (SCHED_IDLE, as the "
                         "server runs), one watched run per round each (default idle,0)")
    ap.add_argument("--server-arg", action="append", default=[],
                    help="an option of wip-foxglove for the watched runs (repeatable)")
    args = ap.parse_args()
    env = netns_dds_env()
    from wip_core import params
    T = params.config(params.load(CONFIG)).T
    variants = [None, *(n if n == "idle" else int(n) for n in args.client_nice.split(","))]
    results = {v: [] for v in variants}

    def name(v):
        return "alone" if v is None else "idle" if v == "idle" else f"nice {v}"

    for i in range(args.repeats):
        k = i % len(variants)
        for v in variants[k:] + variants[:k]:
            s = run(v, args.seconds, T, env, args.method, args.client_topics,
                    args.server_arg)
            results[v].append(s)
            print(line(name(v), s), flush=True)

    def mean(key, runs, of="pid"):
        return sum(r[of][key] for r in runs) / len(runs)

    for key, of in (("latency_p50_ms", "pid"), ("latency_p99_ms", "pid"),
                    ("deadline_misses", "plant")):
        ma = mean(key, results[None], of)
        out = [f"{key}: alone {ma:.3f}"]
        for v in variants[1:]:
            mb = mean(key, results[v], of)
            ratio = f"{mb / ma:.2f}" if ma else "n/a (none alone)"
            out.append(f"client at {name(v)} {mb:.3f} (ratio {ratio})")
        print(", ".join(out))
    load = os.getloadavg()
    print(f"  load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} at the end")
    return 0


if __name__ == "__main__":
    sys.exit(main())
