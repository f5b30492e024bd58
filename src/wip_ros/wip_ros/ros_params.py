"""The ROS layer's parameters (ros.*): declared here, beside the core's wip_core.params.SPECS.

The headless tools ignore ros.* names; the nodes and wip-bringup validate them with the core's
(SPECS here is both tables, validate and load check against it). Each node declares only the
groups it reads (NODE_GROUPS: the core's groups, wip_core.params.GROUPS, and its own ros.*
names), so `ros2 param list /wip_pid` shows the PID's parameters and no sensor model.
"""
from __future__ import annotations

from typing import Any

from wip_core import params
from wip_core.params import G, Spec

ROS_SPECS: dict[str, Spec] = {s.name: s for s in [
    Spec("ros.mode", str, "realtime", "'realtime' = wall-clock timers, a late command is held "
         "and counted; 'lockstep' = simulated time on /clock, one control period per command",
         choices=("realtime", "lockstep")),
    Spec("ros.duration", float, 0.0, "model time to run (units of sqrt(l/g), as wip-simulate "
         "--duration); 0 = until stopped", 0.0, 1e9),
    Spec("ros.sensor_rate_hz", float, 1000.0, "realtime plant step rate [Hz], rounded to a "
         "whole number of steps per control period: the sensor rate with sensors.timing "
         "'synchronous' (lockstep: one sample per period)",
         0.0, 100000.0, low_open=True),
    Spec("ros.command_timeout", float, 1.0, "lockstep: wall seconds to wait for a period's "
         "command before holding the last one (counted as a timeout)", 0.0, 3600.0, low_open=True),
    Spec("ros.torque_zero_after", float, 0.5, "plant: seconds (plant clock) without any command "
         "after which the held torque is set to zero", 0.0, 3600.0, low_open=True),
    Spec("ros.watchdog_timeout", float, 0.1, "PID: seconds after the newest estimate beyond "
         "which it commands zero torque", 0.0, 3600.0, low_open=True),
    Spec("ros.startup_timeout", float, 30.0, "plant: wall seconds to wait for the observer and "
         "PID to connect before starting; wip-bringup: seconds a node may stay silent in a "
         "lifecycle transition (one compiling its core says so every few seconds)", 0.0,
         3600.0, low_open=True),
    Spec("ros.torque_scale", float, 1.0, "command topic [N m] per model torque unit u; exact "
         "lockstep equality with wip-simulate needs a power of two", 0.0, G, low_open=True),
    Spec("ros.imu_frame", str, "imu_link", "frame_id the IMU messages must carry"),
    Spec("ros.wheel_joint", str, "wheel_joint", "joint name of the wheel encoder and command"),
    Spec("ros.future_tolerance", float, 0.5, "observer: stamps later than now + this [s] are "
         "rejected", 0.0, 3600.0),
    Spec("ros.max_rate", float, 34.9, "observer: |gyro| above this [rad/s] is rejected "
         "(2000 deg/s full scale)", 0.0, G, low_open=True),
    Spec("ros.max_accel", float, 156.9, "observer: |specific force| component above this "
         "[m/s^2] is rejected (16 g)", 0.0, G, low_open=True),
    Spec("ros.max_wheel_velocity", float, 1000.0, "observer: |encoder velocity| above this "
         "[rad/s] is rejected", 0.0, G, low_open=True),
    Spec("ros.diagnostics_period", float, 1.0, "wall seconds between /diagnostics messages",
         0.0, 3600.0, low_open=True),
    Spec("ros.trace_csv", str, "", "plant: if set, write one row per control period "
         "(wip-simulate's t..contact columns), and one at a fall, to this file"),
    Spec("ros.recorders", int, 0, "subscribers besides the loop's own nodes (recorders) that "
         "every published topic must have before the run starts (plant, observer and PID "
         "wait for them)", 0, 100),
    Spec("ros.cpu", int, -1, "CPU every thread of the node is pinned to (-1 = the scheduler "
         "chooses); the lockstep chain runs one node at a time, and on a VM waking a thread "
         "on another, idle CPU costs more than the node's own work (docs/ros.md)", -1, 4095),
    Spec("ros.realtime_priority", int, 0, "SCHED_FIFO priority of every thread of the plant "
         "(1-96; 0 = normal scheduling); the observer runs one above, the PID two above, so "
         "each preempts the node that sends it a message. Needs root or CAP_SYS_NICE, refused "
         "with a warning otherwise", 0, 96),
    Spec("ros.autostart", bool, True, "configure and activate the node at start-up (a "
         "managed node left to itself); wip-bringup and the launch file set it false and drive "
         "the lifecycle transitions through the lifecycle_msgs services"),
    Spec("ros.markers_hz", float, 0.0, "plant: publish the robot as a "
         "visualization_msgs/MarkerArray on wip/markers (and its wheel frame on "
         "wip/markers/wheel_frame) this many times per second of plant time (lockstep: "
         "simulated time, so a bag is deterministic), only while subscribed; 0 = off",
         0.0, 1000.0),
    Spec("ros.controller", str, "wip_pid", "plant: the node whose commands drive the wheel "
         "(name, or /namespace/name); commands of any other publisher are refused and "
         "reported. Empty: every publisher is taken (your own controller, ros2 topic pub)"),
    Spec("ros.sensor_drop_rate", float, 0.0, "observer: fraction of IMU and encoder messages "
         "dropped on arrival (injected loss, seeded by seed; each topic its own stream); a "
         "period without a complete reading is forecast (UKF) or held (docs/reliability.md)",
         0.0, 1.0),
    Spec("ros.sensor_read", str, "period", "observer, realtime on the wall clock: 'period' = the "
         "sensor topics queue between control instants and are read once per control period "
         "(from an eighth of a period before each instant until it is estimated), each "
         "message at its own arrival time (wip_ros.period_read); 'message' = each message "
         "is taken as it arrives (always so in lockstep and on sim time)",
         choices=("period", "message")),
    Spec("ros.sensor_queue_depth", int, 100, "observer, ros.sensor_read 'period': messages "
         "kept per sensor topic between two reads; more than the messages of one control "
         "period (a full queue is counted as sensor_queue_full: older ones may be lost)",
         1, 10000),
]}

SPECS: dict[str, Spec] = {**params.SPECS, **ROS_SPECS}

# What each node reads: every node its mode, diagnostics, scheduling and lifecycle knobs, and
# the torque scale of the command topic (wip_ros.wire.Units).
_COMMON = ("ros.mode", "ros.diagnostics_period", "ros.recorders", "ros.cpu",
           "ros.realtime_priority", "ros.autostart", "ros.torque_scale")
NODE_GROUPS: dict[str, tuple] = {
    # The plant warms up, steps and reads its own sensors; observer.method says whether the
    # observer reads the true state (the plant waits for that subscription).
    "plant": ("model", "control", "initial", "sensors", "observer.method", *_COMMON,
              "ros.duration", "ros.sensor_rate_hz", "ros.command_timeout",
              "ros.torque_zero_after", "ros.startup_timeout", "ros.imu_frame",
              "ros.wheel_joint", "ros.trace_csv", "ros.markers_hz", "ros.controller"),
    # The observer warms up the whole loop it estimates (wip_core.harness.loop.warm_up).
    "observer": ("model", "control", "initial", "sensors", "observer", *_COMMON,
                 "ros.future_tolerance", "ros.max_rate", "ros.max_accel",
                 "ros.max_wheel_velocity", "ros.imu_frame", "ros.wheel_joint",
                 "ros.controller", "ros.sensor_drop_rate", "ros.sensor_read",
                 "ros.sensor_queue_depth"),
    # The PID checks its gains on the linearised plant (wip_core.control.stability).
    "pid": ("model", "control", "initial", *_COMMON, "ros.future_tolerance", "ros.max_rate",
            "ros.watchdog_timeout"),
}


def node_names(role: str) -> list[str]:
    """Return the parameter names role's node declares, in table order."""
    wanted = NODE_GROUPS[role]
    return [n for n in SPECS if n in wanted or params.group_of(n) in wanted]


def validate(values: dict[str, Any], strict: bool = True) -> dict[str, Any]:
    """wip_core.params.validate over both tables: a ros.* typo is an error here too."""
    return params.validate(values, strict, SPECS, foreign=())


def load(path: str | None = None, overrides=(), strict: bool = True) -> dict[str, Any]:
    """wip_core.params.load over both tables."""
    return params.load(path, overrides, strict, SPECS, foreign=())


def typed(values: dict[str, Any]):
    """wip_core.params.typed over both tables: a node's parameters as frozen groups."""
    return params.typed(values, SPECS)
