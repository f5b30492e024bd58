"""Test helper (not a test): publishes known messages on the suite's sensor topics.

Usage: python bag_publisher.py N [--best-effort-topic TOPIC]
Waits until every publisher has a subscriber, publishes N messages per topic with values
that encode their index, waits until all are acknowledged, prints 'published N', exits.
"""
import sys
import time

import rclpy
from rclpy.duration import Duration
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu, JointState


def imu(i):
    m = Imu()
    m.header.stamp.sec, m.header.stamp.nanosec = i, 500
    m.header.frame_id = "wip_body"
    m.angular_velocity.y = 0.001 * i
    m.linear_acceleration.x = -0.25 * i
    m.orientation_covariance[0] = -1.0
    return m


def joints(i):
    m = JointState()
    m.header.stamp.sec = i
    m.name = ["wheel"]
    m.position = [0.01 * i]
    m.velocity = [0.5 - 0.001 * i]
    return m


def clock(i):
    m = Clock()
    m.clock.sec, m.clock.nanosec = divmod(i * 10_000_000, 10**9)
    return m


def main():
    n = int(sys.argv[1])
    rclpy.init()
    node = rclpy.create_node("bag_test_publisher")
    qos = QoSProfile(history=HistoryPolicy.KEEP_ALL, depth=1000,
                     reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
    pubs = [(node.create_publisher(Imu, "/wip/imu", qos), imu),
            (node.create_publisher(JointState, "/wip/wheel/joint_states", qos), joints),
            (node.create_publisher(Clock, "/clock", qos), clock)]
    t_end = time.monotonic() + 30
    while any(p.get_subscription_count() < 1 for p, _ in pubs):
        if time.monotonic() > t_end:
            print("no subscriber", flush=True)
            return 1
        time.sleep(0.05)
    time.sleep(0.2)
    for i in range(n):
        for p, make in pubs:
            p.publish(make(i))
        if i % 50 == 49:
            time.sleep(0.01)
    for p, _ in pubs:
        p.wait_for_all_acked(Duration(seconds=10))
    print(f"published {n}", flush=True)
    node.destroy_node()
    rclpy.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
