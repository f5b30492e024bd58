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
  observer_period   the observer node itself (wip-observer, observer.method inversion,
                realtime) reading the topics once per control instant (ros.sensor_read
                'period'): the receive above plus its own work, its estimates included
  observer_message  the same node taking each message as it arrives ('message')

The difference between a variant and its _raw twin is what building Python messages costs;
between waitset and period, what a wake-up per arrival costs; between observer_period and
period_rosbags, what the observer's own work costs. The messages are valid for the observer
(its frames, REP 145 covariances, stamps of now), and the publisher reads its estimates.

Runs inside a private network namespace (re-executes itself under scripts/in-netns.sh).
    .venv/bin/python benchmarks/bench_receive.py [--seconds 8] [--rate 1000]
        [--variants period_raw,period_rosbags,observer_period,observer_message]
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import signal
import subprocess
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from bench_ros import CONFIG, netns_dds_env  # noqa: E402

VARIANTS = ("events", "single", "waitset", "waitset_raw", "period", "period_raw",
            "period_rosbags", "observer_period", "observer_message")
TOPICS = ("wip/imu", "wip/paper_accel", "wip/wheel/joint_states")
DEPTH = 64


def types():
    from geometry_msgs.msg import AccelWithCovarianceStamped
    from sensor_msgs.msg import Imu, JointState
    return Imu, AccelWithCovarianceStamped, JointState


def publish(seconds: float, rate: float) -> None:
    import math
    import rclpy
    from rclpy.qos import qos_profile_sensor_data
    from wip_ros import convert
    from wip_ros.contract import RELIABLE
    rclpy.init()
    node = rclpy.create_node("bench_receive_publisher")
    Imu, Accel, JointState = types()
    pubs = [node.create_publisher(t, n, qos_profile_sensor_data)
            for t, n in zip((Imu, Accel, JointState), TOPICS)]
    # The observer reads its inputs once its estimate has a reader.
    node.create_subscription(JointState, "wip/estimate", lambda _m: None, RELIABLE)
    imu, acc, wheel = Imu(), Accel(), JointState()
    t0 = time.monotonic()
    k = 0
    while time.monotonic() - t0 < seconds:
        k += 1
        lag = t0 + k / rate - time.monotonic()
        if lag > 0:
            time.sleep(lag)
        t, x = time.time(), k / rate
        pubs[0].publish(convert.imu_msg(t, "imu_link", 0.01 * math.cos(x), (9.8, 0.1), 1e-6,
                                        (1e-4, 1e-4), imu))
        pubs[1].publish(convert.paper_accel_msg(t, (9.8 * (1.0 + 0.02 * math.sin(x)), 0.05),
                                                (1e-4, 1e-4), acc))
        pubs[2].publish(convert.wheel_msg(t, "wheel_joint", 0.5 * x, 0.5, wheel))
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
    c0, w0, n0, t0 = cpu_s(), time.monotonic(), n[0], time.thread_time()
    while time.monotonic() - w0 < seconds:
        once(0.2)
    c1, w1, t1 = cpu_s(), time.monotonic(), time.thread_time()
    m = n[0] - n0
    node.destroy_node()
    rclpy.shutdown()
    return {"variant": variant, "cpu_percent": 100.0 * (c1 - c0) / (w1 - w0), "messages": m,
            "us_per_message": 1e6 * (c1 - c0) / max(m, 1), "wall_s": w1 - w0,
            "main_percent": 100.0 * (t1 - t0) / (w1 - w0)}


def observer(variant: str, seconds: float, env: dict) -> dict:
    """Run wip-observer for seconds of messages; return its own figures (its summary)."""
    read = variant.split("_", 1)[1]
    pr = subprocess.Popen([sys.executable, "-m", "wip_observer_node.observer_node", "--ros-args",
                           "--params-file", CONFIG, "-p", "observer.method:=inversion",
                           "-p", f"ros.sensor_read:={read}"], env=env, text=True,
                          stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    time.sleep(seconds)
    pr.send_signal(signal.SIGINT)
    out, err = pr.communicate(timeout=60)
    from wip_ros.contract import SUMMARY_PREFIX
    line = [x for x in out.splitlines() if x.startswith(SUMMARY_PREFIX)]
    if not line:
        raise SystemExit(f"bench_receive: wip-observer gave no summary:\n{err[-3000:]}")
    s = json.loads(line[-1][len(SUMMARY_PREFIX):])
    m = sum(v for k, v in s["fusion"].items() if k.endswith(".received"))
    return {"variant": variant, "cpu_percent": s["cpu_percent"], "messages": m,
            "us_per_message": 1e6 * s["cpu_run_s"] / max(m, 1), "wall_s": s["wall_run_s"],
            "estimates": s["updates"]}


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
        if v.startswith("observer"):
            # Started first: it waits (compiled warm-up) and subscribes once it is read.
            pub = subprocess.Popen([sys.executable, me, *common, "--publish",
                                    str(args.seconds + 12.0)], env=env)
            try:
                r = observer(v, args.seconds + 10.0, env)
            finally:
                pub.wait(args.seconds + 30)
            print(f"  {v:15s} {r['cpu_percent']:5.1f} % of a core, {r['us_per_message']:6.1f} us "
                  f"per message, {r['messages'] / r['wall_s']:7.1f} messages/s received, "
                  f"{r['estimates'] / r['wall_s']:.1f} estimates/s", flush=True)
            continue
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
              f"per message, {r['messages'] / r['wall_s']:7.1f} messages/s received; "
              f"{r['main_percent']:.1f} % in the thread that takes them", flush=True)
    load = os.getloadavg()
    print(f"  load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} at the end")
    return 0


if __name__ == "__main__":
    sys.exit(main())
