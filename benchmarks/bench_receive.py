"""What rclpy costs to receive the observer's sensor topics at 1 kHz, before any of our code runs.

A publisher process sends what the plant sends with the paper accelerometer: sensor_msgs/Imu
(wip/imu), geometry_msgs/AccelWithCovarianceStamped (wip/paper_accel) and sensor_msgs/JointState
(wip/wheel/joint_states), each at --rate Hz, best effort. A receiver process takes them with an
empty callback in one of these ways, one after the other, and reports its CPU (getrusage over
the steady window) and the cost per message:

  events        rclpy's C++ EventsExecutor, spun as the nodes spin it (wip_ros.runtime.spin)
  single        rclpy's SingleThreadedExecutor
  waitset       a wait set of the three subscriptions, woken by each arrival, taking every
                message ready (take_message: the Python message built by rclpy's typesupport)
  waitset_raw   the same taking the serialized bytes only (no Python message)
  period        woken once per control period (--period-ms), taking all that queued meanwhile
                (subscription depth 64)
  period_raw    the same, serialized bytes only
  period_rosbags  period_raw, then each message built by rosbags' generated CDR deserializer
                (rosbags.typesys, Jazzy store) instead of rclpy's typesupport

The difference between a variant and its _raw twin is what building Python messages costs;
between waitset and period, what a wake-up per arrival costs.

Runs inside a private network namespace (re-executes itself under scripts/in-netns.sh).
    .venv/bin/python benchmarks/bench_receive.py [--seconds 8] [--rate 1000]
        [--variants events,single,waitset,waitset_raw,period,period_raw]
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from bench_ros import netns_dds_env  # noqa: E402

VARIANTS = ("events", "single", "waitset", "waitset_raw", "period", "period_raw",
            "period_rosbags")
TOPICS = ("wip/imu", "wip/paper_accel", "wip/wheel/joint_states")
DEPTH = 64


def types():
    from geometry_msgs.msg import AccelWithCovarianceStamped
    from sensor_msgs.msg import Imu, JointState
    return Imu, AccelWithCovarianceStamped, JointState


def publish(seconds: float, rate: float) -> None:
    import rclpy
    from rclpy.qos import qos_profile_sensor_data
    rclpy.init()
    node = rclpy.create_node("bench_receive_publisher")
    Imu, Accel, JointState = types()
    pubs = [node.create_publisher(t, n, qos_profile_sensor_data)
            for t, n in zip((Imu, Accel, JointState), TOPICS)]
    imu = Imu()
    imu.header.frame_id = "imu_link"
    imu.orientation_covariance[0] = -1.0
    imu.linear_acceleration_covariance[0] = -1.0
    acc = Accel()
    acc.header.frame_id = "imu_link"
    wheel = JointState(name=["wheel_joint"], position=[0.0], velocity=[0.0])
    msgs = (imu, acc, wheel)
    t0 = time.monotonic()
    k = 0
    while time.monotonic() - t0 < seconds:
        k += 1
        lag = t0 + k / rate - time.monotonic()
        if lag > 0:
            time.sleep(lag)
        stamp = node.get_clock().now().to_msg()
        imu.header.stamp = acc.header.stamp = wheel.header.stamp = stamp
        imu.angular_velocity.x = acc.accel.accel.linear.x = wheel.position[0] = k * 1e-3
        for p, m in zip(pubs, msgs):
            p.publish(m)
    node.destroy_node()
    rclpy.shutdown()


def cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def receive(variant: str, seconds: float, period_s: float) -> dict:
    import rclpy
    from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    rclpy.init()
    node = rclpy.create_node("bench_receive")
    n = [0]

    def cb(_msg):
        n[0] += 1
    qos = QoSProfile(depth=DEPTH, reliability=ReliabilityPolicy.BEST_EFFORT)
    subs = [node.create_subscription(t, name, cb, qos) for t, name in zip(types(), TOPICS)]
    if variant in ("events", "single"):
        if variant == "events":
            from rclpy.experimental import EventsExecutor
            ex = EventsExecutor()
        else:
            from rclpy.executors import SingleThreadedExecutor
            ex = SingleThreadedExecutor()
        ex.add_node(node)

        def once(timeout_s):
            ex.spin_once(timeout_sec=timeout_s)
    else:
        raw = variant.endswith(("_raw", "_rosbags"))
        build = None
        if variant.endswith("_rosbags"):
            from rosbags.typesys import Stores, get_typestore
            build = get_typestore(Stores.ROS2_JAZZY).deserialize_cdr
        ws = _rclpy.WaitSet(len(subs), 0, 0, 0, 0, 0, node.context.handle)
        handles = [(s.handle, s.msg_type, s.handle.pointer,
                    f"{s.msg_type.__module__.split('.')[0]}/msg/{s.msg_type.__name__}")
                   for s in subs]

        def take_all(timeout_ns):
            ws.clear_entities()
            for h, *_ in handles:
                ws.add_subscription(h)
            ws.wait(timeout_ns)
            ready = ws.get_ready_entities("subscription")
            for h, t, p, name in handles:
                if p in ready:
                    while True:
                        got = h.take_message(t, raw)
                        if got is None:
                            break
                        cb(got[0] if build is None else build(got[0], name))
        if variant.startswith("period"):
            def once(_timeout_s):
                time.sleep(period_s)
                take_all(0)
        else:
            def once(timeout_s):
                take_all(int(timeout_s * 1e9))
    deadline = time.monotonic() + 30.0
    while n[0] == 0 and time.monotonic() < deadline:
        once(0.1)
    c0, w0, n0 = cpu_s(), time.monotonic(), n[0]
    while time.monotonic() - w0 < seconds:
        once(0.2)
    c1, w1 = cpu_s(), time.monotonic()
    m = n[0] - n0
    node.destroy_node()
    rclpy.shutdown()
    return {"variant": variant, "cpu_percent": 100.0 * (c1 - c0) / (w1 - w0), "messages": m,
            "us_per_message": 1e6 * (c1 - c0) / max(m, 1), "wall_s": w1 - w0}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=8.0, help="steady window per variant")
    ap.add_argument("--rate", type=float, default=1000.0, help="messages/s per topic")
    ap.add_argument("--period-ms", type=float, default=22.58, help="the control period")
    ap.add_argument("--variants", default=",".join(VARIANTS))
    ap.add_argument("--publish", type=float, metavar="SECONDS", help=argparse.SUPPRESS)
    ap.add_argument("--receive", metavar="VARIANT", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.publish is not None:
        publish(args.publish, args.rate)
        return 0
    if args.receive is not None:
        print(json.dumps(receive(args.receive, args.seconds, args.period_ms * 1e-3)))
        return 0
    env = netns_dds_env()
    variants = args.variants.split(",")
    for v in variants:
        if v not in VARIANTS:
            raise SystemExit(f"bench_receive: unknown variant {v!r} (one of {VARIANTS})")
    load = os.getloadavg()
    print(f"bench_receive: {os.cpu_count()} CPUs, load average {load[0]:.2f} {load[1]:.2f} "
          f"{load[2]:.2f}; {len(TOPICS)} topics at {args.rate:g} Hz "
          f"({len(TOPICS) * args.rate:g} messages/s), {args.seconds:g} s per variant")
    me = os.path.abspath(__file__)
    common = ["--seconds", str(args.seconds), "--rate", str(args.rate), "--period-ms",
              str(args.period_ms)]
    for v in variants:
        pub = subprocess.Popen([sys.executable, me, *common, "--publish",
                                str(args.seconds + 10.0)], env=env)
        try:
            out = subprocess.run([sys.executable, me, *common, "--receive", v], env=env,
                                 capture_output=True, text=True, timeout=args.seconds + 60)
        finally:
            pub.wait(args.seconds + 30)
        if out.returncode != 0:
            raise SystemExit(f"bench_receive: {v} failed:\n{out.stderr}")
        r = json.loads(out.stdout.strip().splitlines()[-1])
        print(f"  {v:15s} {r['cpu_percent']:5.1f} % of a core, {r['us_per_message']:6.1f} us "
              f"per message, {r['messages'] / r['wall_s']:7.1f} messages/s received", flush=True)
    load = os.getloadavg()
    print(f"  load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} at the end")
    return 0


if __name__ == "__main__":
    sys.exit(main())
