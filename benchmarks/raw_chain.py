"""The floor of a lockstep period over DDS: three rclpy processes that only pass messages on.

Usage: python raw_chain.py ROLE PERIODS   (ROLE plant | observer | pid)

The suite's lockstep loop with no work in it: the plant publishes a period's messages (an
Imu, a JointState for the wheel, a JointState for the true state), the observer answers the
wheel's with a JointState (the estimate), the PID that with a Float64MultiArray (the command),
and the plant's next period starts at the command. Same message types, reliable KEEP_LAST 10
QoS and topic names in a namespace of their own (/raw_chain). The plant waits until each
link is matched, runs PERIODS periods and prints 'periods_per_s X'. bench_ros runs the three
beside the suite's lockstep rows, so the ratio is taken side by side.
"""
from __future__ import annotations

import sys
import time

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import Float64MultiArray

QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
NS = "/raw_chain/"


def run_plant(node, periods: int) -> None:
    pub_imu = node.create_publisher(Imu, NS + "imu", QOS)
    pub_wheel = node.create_publisher(JointState, NS + "wheel", QOS)
    pub_true = node.create_publisher(JointState, NS + "true_state", QOS)
    imu, wheel, true = Imu(), JointState(name=["wheel_joint"]), JointState(name=["alpha"])
    state = {"k": 0, "t0": None}

    def period():
        k = state["k"]
        imu.angular_velocity.y = wheel_pos = float(k)
        wheel.position = [wheel_pos]
        true.position = [wheel_pos]
        pub_imu.publish(imu)
        pub_wheel.publish(wheel)
        pub_true.publish(true)

    def on_command(_msg):
        state["k"] += 1
        if state["k"] > periods:
            wall = time.perf_counter() - state["t0"]
            print(f"periods_per_s {periods / wall:.1f}", flush=True)
            raise SystemExit(0)
        period()

    node.create_subscription(Float64MultiArray, NS + "command", on_command, QOS)
    while pub_wheel.get_subscription_count() < 1 or node.count_publishers(NS + "command") < 1:
        rclpy.spin_once(node, timeout_sec=0.05)
    time.sleep(0.5)                      # the observer's and the PID's own links
    state["t0"] = time.perf_counter()
    period()
    rclpy.spin(node)


def run_observer(node) -> None:
    pub = node.create_publisher(JointState, NS + "estimate", QOS)
    est = JointState(name=["alpha", "alpha_dot"])
    node.create_subscription(Imu, NS + "imu", lambda m: None, QOS)

    def on_wheel(m):
        est.position = [m.position[0], 0.0]
        pub.publish(est)

    node.create_subscription(JointState, NS + "wheel", on_wheel, QOS)
    rclpy.spin(node)


def run_pid(node) -> None:
    pub = node.create_publisher(Float64MultiArray, NS + "command", QOS)
    cmd = Float64MultiArray()

    def on_estimate(m):
        cmd.data = [-0.1 * m.position[0]]
        pub.publish(cmd)

    node.create_subscription(JointState, NS + "estimate", on_estimate, QOS)
    rclpy.spin(node)


def main() -> int:
    role, periods = sys.argv[1], int(sys.argv[2])
    rclpy.init()
    node = rclpy.create_node(f"raw_chain_{role}")
    try:
        if role == "plant":
            run_plant(node, periods)
        elif role == "observer":
            run_observer(node)
        else:
            run_pid(node)
    except (KeyboardInterrupt, ExternalShutdownException, SystemExit):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
