"""wip-pid: the paper's discrete PID (wip_core.control.pid.DiscretePID) on /wip/estimate.

Which estimates are used, the one-per-period rule, the rejections and the watchdog are
wip_pid_node.guard's (ROS-free); this node unpacks the estimate, calls it and the PID, and
packs the command. An invalid estimate holds the last command and leaves the integral alone
(as wip_core.harness.loop.closed_loop does); the watchdog runs on the node clock (sim time in
lockstep). Gains k1, k2, k3, torque_limit, allow_unstable_gains and ros.watchdog_timeout change
at runtime (ros2 param set), each checked against its Spec; a refused value keeps the old one.
Gains whose linearised closed loop is unstable (control.stability) are refused, at start-up
and at runtime, with the spectral radius in the reason, unless allow_unstable_gains; the
margin is in /diagnostics.

Managed (wip_ros.managed): inactive, it neither reads estimates nor commands, so the plant
holds and then zeroes the torque as for a dead controller; activated again it resumes with the
integral A it had (the trapezoid restarts). Its commands offer the command contract
(wip_ros.contract), which binds the plant to it.
"""
from __future__ import annotations

import time

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.clock import Clock, ClockType
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from wip_ros import wire
from wip_core.control.pid import DiscretePID
from wip_core.control.stability import check_gains
from wip_ros import contract
from wip_ros import convert
from wip_ros.managed import ManagedNode
from wip_ros.matching import graph_counts, unmatched
from wip_ros import ros_params
from wip_ros.node_params import declare, on_update
from wip_ros.runtime import Throttled, Usage, run, wall_or_node_clock_ns

from .guard import EstimateGuard, allowed_gains, control_status, latency_summary

MUTABLE = ("k1", "k2", "k3", "torque_limit", "allow_unstable_gains", "ros.watchdog_timeout")


class PidNode(ManagedNode):
    role = "pid"

    def __init__(self):
        super().__init__("wip_pid")
        values = self.values = declare(self, self.role, MUTABLE)    # kept current by on_update
        cfg = self.cfg = ros_params.typed(values)
        self.mode = cfg.ros.mode
        self.units = wire.Units.from_params(cfg)
        self.guard = EstimateGuard(int(round(cfg.dt * self.units.T * 1e9)),
                                   int(round(cfg.ros.future_tolerance * 1e9)),
                                   cfg.ros.max_rate * self.units.T,   # rad/s -> model units
                                   cfg.ros.watchdog_timeout)
        self.gains = self.check_gains(cfg)
        self.pid = DiscretePID.from_params(cfg)
        self.rejects = Throttled(self.get_logger())
        self.usage = Usage()
        self.commands = 0
        self.invalid = 0
        self.u = 0.0
        self.latencies: list[float] = []
        self._cmd_msg = Float64MultiArray()
        self.pub_cmd = self._watchdog = self._gate = self._sub = None
        self.pub_diag = self.create_publisher(DiagnosticArray, contract.DIAGNOSTICS, 10)
        self._now_ns = wall_or_node_clock_ns(self)
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(cfg.ros.diagnostics_period, self.publish_diagnostics,
                          clock=self._steady)
        on_update(self, values, self.apply, self.check_gains)

    def check_gains(self, cfg):
        return allowed_gains(cfg, self.get_logger().warning)

    def configure(self) -> None:
        self.pub_cmd = self.create_lifecycle_publisher(Float64MultiArray, contract.COMMAND,
                                                       contract.command_pub_qos(self.mode))

    def activate(self) -> None:
        self.pid.restart()
        self.guard.restart()
        self.start_watchdog()
        # Estimates are read only once the command reaches the plant and every recorder
        # (matched, not just discovered): the observer waits for this subscription, the
        # plant for the observer's, so no first command goes to an unmatched endpoint.
        self._gate = self.create_timer(0.05, self.subscribe_when_matched, clock=self._steady)

    def deactivate(self) -> None:
        for t in (self._watchdog, self._gate):
            if t is not None:
                self.destroy_timer(t)
        if self._sub is not None:
            self.destroy_subscription(self._sub)
        self._watchdog = self._gate = self._sub = None

    def cleanup(self) -> None:
        self.destroy_lifecycle_publisher(self.pub_cmd)
        self.pub_cmd = None

    def start_watchdog(self) -> None:
        """Start the watchdog, checked twice per ros.watchdog_timeout on the node clock.

        The node clock is sim time in lockstep. A stale estimate is answered within 1.5
        timeouts, and a lockstep period does not pay a timer callback of its own (at 0.1 s the
        check comes every fifth period).
        """
        if self._watchdog is not None:
            self.destroy_timer(self._watchdog)
        self._watchdog = self.create_timer(self.cfg.ros.watchdog_timeout / 2.0, self.watchdog)

    def subscribe_when_matched(self) -> None:
        if self.pub_cmd.get_subscription_count() < 1 + self.cfg.ros.recorders:
            return
        if self.mode == "lockstep" and unmatched(graph_counts(self, (self.pub_cmd,))):
            return
        self._gate.cancel()
        self._sub = self.create_subscription(JointState, contract.ESTIMATE, self.on_estimate,
                                             contract.sub_qos(self.mode))

    def apply(self, changed: dict) -> None:
        for k in ("k1", "k2", "k3", "torque_limit"):
            if k in changed:
                setattr(self.pid, k, changed[k])
        self.cfg = ros_params.typed(self.values)
        self.gains = check_gains(self.cfg)    # allowed: on_update checked it
        if "ros.watchdog_timeout" in changed:
            self.guard.timeout_ns = changed["ros.watchdog_timeout"] * 1e9
            if self._watchdog is not None:
                self.start_watchdog()
        self.get_logger().info("parameters updated: " +
                               ", ".join(f"{k}={v!r}" for k, v in changed.items()))

    def on_estimate(self, msg: JointState) -> None:
        self.usage.active()
        was_stale = self.guard.stale
        try:
            ns = convert.stamp_ns(msg.header.stamp)
            v = convert.parse_named(msg)
            valid = self.guard.take(ns, v, self._now_ns())
        except convert.Rejected as e:
            self.rejects.reject(e.kind, e.detail)
            return
        if valid is None:
            return
        if was_stale:
            self.get_logger().info("estimate back: PID control resumed")
        if valid:
            self.u = self.pid.update(v["alpha"], v["alpha_dot"])
        else:
            self.invalid += 1    # hold the last command, integral untouched
        self.pub_cmd.publish(convert.command_msg(self.units.torque_to_si(self.u), self._cmd_msg))
        self.commands += 1
        if self.mode == "realtime":
            # Sensor stamp of the sample this command answers -> command handed to DDS.
            self.latencies.append((time.time_ns() - ns) * 1e-9)

    def watchdog(self) -> None:
        zero, trip = self.guard.watchdog(self.get_clock().now().nanoseconds)
        if trip:
            self.get_logger().warning(
                "estimate stale for more than "
                f"{self.cfg.ros.watchdog_timeout} s: commanding zero torque")
        if zero:
            self.pub_cmd.publish(convert.command_msg(0.0))

    def summary(self) -> dict:
        out = {"commands": self.commands, "skipped": self.guard.skipped,
               "invalid_estimates": self.invalid, "watchdog_trips": self.guard.watchdog_trips,
               "stale": self.guard.stale, "rejected": self.rejects.total,
               "rejected_by_kind": dict(self.rejects.counts), "u": self.u, "A": self.pid.A,
               "k1": self.pid.k1, "k2": self.pid.k2, "k3": self.pid.k3,
               "spectral_radius": self.gains.radius, "stability_margin": self.gains.margin}
        return {**out, **latency_summary(self.latencies)}

    def publish_diagnostics(self) -> None:
        st = self.summary()
        level, message = control_status(st, self.gains, self.state)
        flat = convert.flat_values({**st, "lifecycle_state": self.state})
        self.pub_diag.publish(convert.diagnostics_msg(time.time(), "wip_pid: control", level,
                                                      message, flat))


def main(argv=None) -> int:
    return run(PidNode, "wip-pid", argv)


if __name__ == "__main__":
    raise SystemExit(main())
