"""The topic contract of the suite (docs/ros.md): names (wip_ros.topics), joint names, QoS.

SI scale factors: wip_ros.wire.Units.
"""
from __future__ import annotations

import copy

from rclpy.duration import Duration
from rclpy.qos import (HistoryPolicy, QoSProfile, ReliabilityPolicy, DurabilityPolicy,
                       qos_profile_sensor_data)

from wip_core.dynamics import model_data as model

from .topics import (  # noqa: F401 (the names are part of the contract)
    IMU, ACCEL, PAPER_ACCEL, WHEEL, PAPER_FRAME, COMMAND, ESTIMATE, ESTIMATE_COVARIANCE,
    TRUE_STATE, CLOCK, DIAGNOSTICS, MARKERS, MARKERS_WHEEL_FRAME, MARKER_FRAME, WHEEL_FRAME,
    SUITE_TOPICS, SUMMARY_PREFIX)

# /wip/true_state and /wip/estimate are named arrays (sensor_msgs/JointState, one "joint" per
# quantity, value in position[]) in the model's units, the very numbers and names of
# wip-simulate's CSV, so bags and CSVs compare directly and the dimensionless PID gains apply
# bit-exactly (an SI round trip x*s/s changes the last bit of ~10% of values).
TRUE_STATE_NAMES = model.TRUE_STATE_NAMES
ESTIMATE_NAMES = ("alpha", "alpha_dot", "A", "u", "beta", "beta_dot", "valid", "slip")

# Every subscriber is BEST_EFFORT in realtime: that matches both a sensor-data (REP 2003)
# publisher and a real driver's default RELIABLE one. Lockstep needs every message, so there
# all publishers and subscribers are RELIABLE (all of them are ours).
RELIABLE = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                      reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
# Lockstep publishers keep every sample until each reliable reader (the recorder too) has it:
# with KEEP_LAST a reader that falls behind for ten periods silently loses messages.
LOSSLESS = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)
BEST_EFFORT = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                         reliability=ReliabilityPolicy.BEST_EFFORT,
                         durability=DurabilityPolicy.VOLATILE)


def sensor_pub_qos(mode: str) -> QoSProfile:
    return LOSSLESS if mode == "lockstep" else qos_profile_sensor_data


def sub_qos(mode: str) -> QoSProfile:
    return RELIABLE if mode == "lockstep" else BEST_EFFORT


def pub_qos(mode: str) -> QoSProfile:
    return LOSSLESS if mode == "lockstep" else RELIABLE


# The command contract: the controller offers a finite deadline and the plant's (and the UKF's)
# command subscription requests it, so DDS matches only publishers that offer one. A teleop or
# `ros2 topic pub` left running offers the default (infinite) deadline: DDS never delivers its
# samples, and both sides log the incompatible QoS. Which node offers it is checked on the
# graph (wip_ros.commander); this guards against mistakes, not attackers (no DDS-Security).
COMMAND_DEADLINE = Duration(seconds=3600)


def command_pub_qos(mode: str) -> QoSProfile:
    q = copy.copy(pub_qos(mode))
    q.deadline = COMMAND_DEADLINE
    return q


def command_sub_qos(mode: str, bound: bool) -> QoSProfile:
    q = copy.copy(sub_qos(mode))
    if bound:
        q.deadline = COMMAND_DEADLINE
    return q


def offers_command_contract(qos) -> bool:
    """Return True if a publisher offering qos matches a bound reader.

    qos is a graph endpoint's profile.
    """
    ns = qos.deadline.nanoseconds
    return 0 < ns <= COMMAND_DEADLINE.nanoseconds
