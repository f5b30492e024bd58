"""Test helper (not a test): one sensor driver of a real robot, as its own process.

Usage: python sensor_driver.py KIND RATE_HZ OFFSET_S JITTER_S OUT_TOPIC [SEED]
KIND gyro | accel | encoder. It reads the plant's 1 kHz sensor topics (/sim/imu,
/sim/paper_accel, /sim/wheel), and at RATE_HZ of its own wall clock publishes the newest
sample it got, the way a driver does: only its own quantity (REP 145: the rest has
covariance[0] = -1), stamped with the sample's stamp + OFFSET_S + a uniform error in
(-JITTER_S, JITTER_S), on OUT_TOPIC with the default (RELIABLE) QoS. The accel driver also
forwards the paper's accelerometer to OUT_TOPIC's sibling 'paper_accel'. Runs until SIGINT or
SIGTERM and then prints 'published N'.
"""
import random
import signal
import sys

import rclpy
from geometry_msgs.msg import AccelWithCovarianceStamped
from rclpy.qos import qos_profile_sensor_data
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import Imu, JointState


def shifted(stamp, dt_s):
    ns = stamp.sec * 1_000_000_000 + stamp.nanosec + int(round(dt_s * 1e9))
    stamp.sec, stamp.nanosec = divmod(ns, 1_000_000_000)


def main():
    kind, rate, offset, jitter, out = sys.argv[1], float(sys.argv[2]), float(sys.argv[3]), \
        float(sys.argv[4]), sys.argv[5]
    rng = random.Random(int(sys.argv[6]) if len(sys.argv) > 6 else 0)
    # The driver's own handlers end its loop: rclpy's SIGINT handler would shut the context
    # down under a spin_once that can be creating its wait set (an RCLError, not a clean end).
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node(f"test_{kind}_driver")
    newest = {}
    if kind in ("gyro", "accel"):
        node.create_subscription(Imu, "/sim/imu", lambda m: newest.__setitem__("imu", m),
                                 qos_profile_sensor_data)
    if kind == "accel":
        node.create_subscription(AccelWithCovarianceStamped, "/sim/paper_accel",
                                 lambda m: newest.__setitem__("paper", m), qos_profile_sensor_data)
        paper_out = out.rsplit("/", 1)[0] + "/paper_accel"
        pub_paper = node.create_publisher(AccelWithCovarianceStamped, paper_out, 10)
    if kind == "encoder":
        node.create_subscription(JointState, "/sim/wheel", lambda m: newest.__setitem__("imu", m),
                                 qos_profile_sensor_data)
    pub = node.create_publisher(JointState if kind == "encoder" else Imu, out, 10)
    count = [0]
    last = {}

    def tick():
        m = newest.get("imu")
        if m is None or last.get("imu") is m:
            return
        last["imu"] = m
        err = offset + rng.uniform(-jitter, jitter)
        # Each callback hands over a message of its own: it is re-stamped in place.
        shifted(m.header.stamp, err)
        if kind == "gyro":
            m.linear_acceleration_covariance[0] = -1.0
        elif kind == "accel":
            m.angular_velocity_covariance[0] = -1.0
            p = newest.get("paper")
            if p is not None and last.get("paper") is not p:
                last["paper"] = p
                p.header.stamp = m.header.stamp
                pub_paper.publish(p)
        pub.publish(m)
        count[0] += 1

    node.create_timer(1.0 / rate, tick)
    stop = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *a: stop.append(1))
    while not stop:
        rclpy.spin_once(node, timeout_sec=0.1)
    print(f"published {count[0]}", flush=True)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
