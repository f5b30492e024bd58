"""Test helper (not a test): publishes on three topics, each with a QoS profile of its own.

Usage: python qos_publisher.py N [SUBSCRIBERS]
Waits until every publisher has SUBSCRIBERS subscribers (default 1), publishes N messages per
topic, waits until the reliable ones are acknowledged, prints 'published N', stays 1 s longer,
exits. PROFILES is what the tests compare the recorded and replayed offers with.
"""
import sys
import time

import rclpy
from rclpy.duration import Duration
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy,
                       qos_profile_sensor_data)
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu, JointState


def profiles():
    """Return topic -> (message class, QoS).

    A REP 2003 sensor, a reliable topic with a deadline and a lifespan, a latched
    (transient-local) one.
    """
    timed = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=50,
                       reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE)
    timed.deadline = Duration(seconds=2, nanoseconds=500)
    timed.lifespan = Duration(seconds=30)
    latched = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    return {"/wip/imu": (Imu, qos_profile_sensor_data),
            "/wip/wheel/joint_states": (JointState, timed),
            "/clock": (Clock, latched)}


def main():
    n = int(sys.argv[1])
    want = int(sys.argv[2]) if len(sys.argv) > 2 else 1
    rclpy.init()
    node = rclpy.create_node("qos_test_publisher")
    pubs = [node.create_publisher(cls, topic, qos) for topic, (cls, qos) in profiles().items()]
    t_end = time.monotonic() + 30
    while any(p.get_subscription_count() < want for p in pubs):
        if time.monotonic() > t_end:
            print("no subscriber", flush=True)
            return 1
        time.sleep(0.05)
    time.sleep(0.3)
    for i in range(n):
        imu = Imu()
        imu.header.stamp.sec = i
        js = JointState()
        js.header.stamp.sec = i
        js.name, js.position = ["wheel"], [0.01 * i]
        clock = Clock()
        clock.clock.sec = i
        for p, m in zip(pubs, (imu, js, clock)):
            p.publish(m)
        time.sleep(0.002)
    for p in pubs[1:]:
        p.wait_for_all_acked(Duration(seconds=10))
    print(f"published {n}", flush=True)
    time.sleep(1.0)         # still in the graph for a test that watches it
    node.destroy_node()
    rclpy.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
