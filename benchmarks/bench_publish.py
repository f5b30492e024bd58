"""What the plant's sensor topics cost their publisher at 1 kHz: messages against patched bytes.

A publisher process sends what the plant sends with the paper accelerometer (wip/imu,
wip/paper_accel, wip/wheel/joint_states, each at --rate Hz, best effort, paced on the wall
clock as the plant paces them) in one of two ways:

  messages  the wip_ros.convert builders refill one message per topic and publish(msg) converts
            and serializes it (what the plant did before wip_ros.cdr_layout)
  bytes     wip_ros.cdr_layout.FixedLayout patches the stamp and values into the serialized
            message and publish(bytes) sends it (what the plant does)

A reader process (bench_receive's period_raw: the topics taken once per control period) is
subscribed to all three, so every publish goes out to a matched reader. The variants
alternate over --rounds; each line gives the publisher's CPU (its thread, over the steady
window) and the cost per message, and each round the ratio bytes / messages.

Runs inside a private network namespace (re-executes itself under scripts/in-netns.sh).
    .venv/bin/python benchmarks/bench_publish.py [--seconds 8] [--rounds 3] [--rate 1000]
"""
from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from bench_receive import TOPICS, types  # noqa: E402
from bench_ros import netns_dds_env  # noqa: E402

VARIANTS = ("messages", "bytes")


def senders(variant: str):
    """Return send(t_ns, x) publishing the three topics' messages of sample x at t_ns."""
    from rclpy.serialization import serialize_message
    from wip_ros import convert
    from wip_ros.cdr_layout import FixedLayout
    Imu, Accel, JointState = types()

    def values(x):
        return ((0.01 * math.cos(x), 9.8, 0.1, 1e-6, 1e-4, 1e-4),
                (9.8 * (1.0 + 0.02 * math.sin(x)), 0.05, 1e-4, 1e-4),
                (0.5 * x, 0.5, 0.02))

    builders = (
        lambda m, t, g, fz, fx, vg, vz, vx: convert.imu_msg(t, "imu_link", g, (fz, fx), vg,
                                                            (vz, vx), m),
        lambda m, t, y, x, vy, vx: convert.paper_accel_msg(t, (y, x), (vy, vx), m),
        lambda m, t, a, v, e: convert.wheel_msg(t, "wheel_joint", a, v, m, e))
    if variant == "messages":
        msgs = (Imu(), Accel(), JointState())
        return lambda pubs, t, x: [p.publish(b(m, t, *v)) for p, b, m, v in
                                   zip(pubs, builders, msgs, values(x))]
    layouts = [FixedLayout(lambda t, *v, b=b, k=k: b(k(), t, *v), n, serialize_message)
               for b, k, n in zip(builders, (Imu, Accel, JointState), (6, 4, 3))]
    return lambda pubs, t, x: [p.publish(lay.pack(t, *v)) for p, lay, v in
                               zip(pubs, layouts, values(x))]


def publish(variant: str, seconds: float, rate: float) -> dict:
    import rclpy
    from rclpy.qos import qos_profile_sensor_data
    rclpy.init()
    node = rclpy.create_node("bench_publish")
    pubs = [node.create_publisher(t, n, qos_profile_sensor_data)
            for t, n in zip(types(), TOPICS)]
    send = senders(variant)
    deadline = time.monotonic() + 30.0
    while (min(p.get_subscription_count() for p in pubs) == 0
           and time.monotonic() < deadline):
        time.sleep(0.05)
    k, sent = 0, 0
    t0 = w0 = time.monotonic()
    c0 = time.thread_time()
    while time.monotonic() - t0 < seconds:
        k += 1
        lag = t0 + k / rate - time.monotonic()
        if lag > 0:
            time.sleep(lag)
        send(pubs, time.time_ns(), k / rate)
        sent += len(pubs)
    c1, w1 = time.thread_time(), time.monotonic()
    node.destroy_node()
    rclpy.shutdown()
    return {"variant": variant, "cpu_percent": 100.0 * (c1 - c0) / (w1 - w0),
            "us_per_message": 1e6 * (c1 - c0) / max(sent, 1), "messages": sent,
            "wall_s": w1 - w0}


def one(variant: str, args, env: dict) -> dict:
    here = os.path.dirname(os.path.abspath(__file__))
    reader = subprocess.Popen([sys.executable, os.path.join(here, "bench_receive.py"),
                               "--seconds", str(args.seconds + 4.0), "--receive", "period_raw"],
                              env=env, stdout=subprocess.DEVNULL)
    try:
        out = subprocess.run([sys.executable, os.path.abspath(__file__), "--seconds",
                              str(args.seconds), "--rate", str(args.rate), "--publish", variant],
                             env=env, capture_output=True, text=True, timeout=args.seconds + 60)
    finally:
        reader.wait(args.seconds + 60)
    if out.returncode != 0:
        raise SystemExit(f"bench_publish: {variant} failed:\n{out.stderr}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=8.0, help="steady window per variant")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--rate", type=float, default=1000.0, help="samples/s per topic")
    ap.add_argument("--publish", metavar="VARIANT", choices=VARIANTS, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.publish is not None:
        print(json.dumps(publish(args.publish, args.seconds, args.rate)))
        return 0
    env = netns_dds_env()
    load = os.getloadavg()
    print(f"bench_publish: {os.cpu_count()} CPUs, load average {load[0]:.2f}; {len(TOPICS)} "
          f"topics at {args.rate:g} Hz to one reader, {args.seconds:g} s per variant")
    for rnd in range(args.rounds):
        got = {}
        for v in VARIANTS:
            r = got[v] = one(v, args, env)
            print(f"  round {rnd + 1} {v:9s} {r['cpu_percent']:5.1f} % of a core, "
                  f"{r['us_per_message']:5.1f} us per message ({r['messages']} sent)",
                  flush=True)
        print(f"  round {rnd + 1} bytes / messages: "
              f"{got['bytes']['cpu_percent'] / got['messages']['cpu_percent']:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
