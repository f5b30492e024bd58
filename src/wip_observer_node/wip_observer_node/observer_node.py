"""wip-observer: the sensor topics -> one state estimate per control period.

A thin wrapper around wip_core: the fusion front end, the observer of observer.method.

Inputs (REP 145: a field whose covariance[0] is -1 is not measured on that topic; each
quantity is taken from whichever topic measures it, so a combined IMU and separate drivers
both work with no parameter change): wip/imu and wip/accel (sensor_msgs/Imu: the gyro and/or
the specific force), wip/paper_accel (the paper's accelerometer, used when
sensors.accel_definition is 'paper'), wip/wheel/joint_states (counted angle, rate if given).
Each message is fused at its own stamp (core_bridge, wip_core.estimation.fusion). 'exact' reads
wip/true_state instead. The ROS-free parts: .intake parses and checks each message (the
rejections are listed there), .reader reads the topics per control period in realtime,
.estimates counts what goes out and .status judges it on /diagnostics; .inputs holds the
subscriptions.

Managed (wip_ros.managed): inactive, it reads nothing and publishes no estimate, and its status
is the one it had when deactivated; each activation after the first starts a fresh estimator
(the one it had has missed the motion meanwhile).
"""
from __future__ import annotations

import math
import time

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.clock import Clock, ClockType
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from wip_core.compiled.precompile import warm
from wip_ros import contract
from wip_ros import convert
from wip_ros.cdr_layout import Layouts
from wip_ros.managed import ManagedNode
from wip_ros import ros_params
from wip_ros.node_params import declare
from wip_ros.phase_keeper import PhasedTimers
from wip_ros.runtime import Throttled, Usage, run, wall_or_node_clock_ns

from . import core_bridge
from .estimates import Estimates
from .inputs import INPUTS, ObserverInputs, read_per_period
from .intake import Intake
from .status import ObserverStatus

STATUS_PERIOD_S = 0.1     # how often the diagnostics level is checked (published on a change)
# A read timer is made again in phase when late by more than this at every call of a window
# (most of what reader.WAKE_EARLY_NS leaves it).
REPHASE_NS = 800_000


class ObserverNode(ManagedNode):
    role = "observer"
    ends_itself = False         # only a signal or shutdown ends it (wip_ros.runtime.spin)

    def __init__(self):
        super().__init__("wip_observer")
        cfg = self.cfg = ros_params.typed(declare(self, self.role))
        self.mode = cfg.ros.mode
        self.names = {r: self.resolve_topic_name(t) for r, (_, t) in INPUTS.items()}
        self.bridge = core_bridge.make_bridge(cfg, self.names)
        self.rejects = Throttled(self.get_logger())
        self.intake = Intake(cfg, self.bridge.units, self.names, self.rejects,
                             self.get_logger().error)
        self.usage = Usage()
        self.now_ns = wall_or_node_clock_ns(self)
        self._est_bytes = Layouts(serialize_message)
        self.estimates = Estimates(self.mode == "realtime", self.rejects, self.publish)
        self.status = ObserverStatus()
        self.pub_est = self.pub_cov = self.inputs = None
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.phased = PhasedTimers(self, self.bridge.period_ns, REPHASE_NS, self.now_ns,
                                   self._steady)
        self.reads_per_period = read_per_period(self)
        self.pub_diag = self.create_publisher(DiagnosticArray, contract.DIAGNOSTICS, 10)
        self.create_timer(cfg.ros.diagnostics_period, self.publish_diagnostics,
                          clock=self._steady)
        self.create_timer(STATUS_PERIOD_S, self.check_level, clock=self._steady)
        self.get_logger().info(f"observer: {self.bridge.describe()}")

    def configure(self) -> None:
        from wip_core.harness.loop import warm_up     # the loop's code, loaded when configured
        warm(lambda: warm_up(self.cfg), " for the observer", self.get_logger().info)
        q = contract.pub_qos(self.mode)
        self.pub_est = self.create_lifecycle_publisher(JointState, contract.ESTIMATE, q)
        self.pub_cov = self.create_lifecycle_publisher(
            Float64MultiArray, contract.ESTIMATE_COVARIANCE, q)

    def activate(self) -> None:
        if self.activations > 1:
            self.bridge = core_bridge.make_bridge(self.cfg, self.names)
        self.status.activated()
        self.inputs = ObserverInputs(self, self.bridge, self.phased, self._steady)

    def deactivate(self) -> None:
        self.status.deactivated(self.status_now())
        self.inputs.destroy()

    def cleanup(self) -> None:
        for pub in (self.pub_est, self.pub_cov):
            self.destroy_lifecycle_publisher(pub)
        self.pub_est = self.pub_cov = None

    # -- sensor messages ---------------------------------------------------------------------
    # take_sensor() runs per message at the sensor rate (a few kHz in all): the values go to the
    # bridge as they are, without an intermediate dict or closure.
    def on_message(self, role: str, msg) -> None:
        now = self.now_ns()
        self.take_sensor(role, msg, now)
        self.estimate_due(now)

    def take_sensor(self, role: str, msg, now: int) -> None:
        self.usage.active()
        self.intake.sensor(self.bridge, role, msg, now)

    def on_command(self, msg: Float64MultiArray) -> None:
        now = self.now_ns()
        self.take_command(msg, now)
        self.estimate_due(now)

    def take_command(self, msg, now: int) -> None:
        """Take a command read with the sensors, at its reception stamp now (ns)."""
        u = self.intake.command(msg)
        if u is not None:
            self.bridge.command(u, now)

    def estimate_due(self, now: int) -> None:
        self.estimates.due(self.bridge, now, self.now_ns())
        if self.inputs.reader is None:
            self.inputs.anchored()      # read per message: the realtime check after max_wait

    def on_true(self, msg: JointState) -> None:
        self.usage.active()
        try:
            ns = convert.stamp_ns(msg.header.stamp)
            values = convert.parse_named(msg)
            est = self.bridge.update_true(values)
        except convert.Rejected as e:
            self.rejects.reject(e.kind, e.detail)
            return
        self.estimates.take(ns, est)

    def publish(self, ns: int, est) -> None:
        self.pub_est.publish(self._est_bytes.pack_named(ns, convert.estimate_values(est)))
        cov = est.covariance
        if cov is not None and self.pub_cov.get_subscription_count():
            names = self.bridge.state_names(len(cov))
            msg = convert.covariance_msg(names, cov)
            if all(map(math.isfinite, msg.data)):
                self.pub_cov.publish(msg)

    # -- reporting ---------------------------------------------------------------------------
    def summary(self) -> dict:
        b = self.bridge
        out = {**self.estimates.counts(), "rejected": self.rejects.total,
               "rejected_by_kind": dict(self.rejects.counts),
               "dropped": {b.topics[k]: v for k, v in b.dropped.items() if v},
               "method": b.describe(),
               "sensor_read": "period" if self.reads_per_period else "message",
               **b.slip_diagnostics(), **(self.inputs.read_counts() if self.inputs else {})}
        status = self.status.front_end(self.status_now)
        if status is not None:
            level, message, values = status
            out.update({"level": level, "status": message, "fusion": values})
        return out

    def status_now(self):
        """Return the front end's (level, message, values) when active; None for the exact seam."""
        if self.bridge.fe is None:
            return None
        return self.bridge.status(self.now_ns())

    def diagnostics(self):
        """Return (level, message, values) by the status rules (status.ObserverStatus)."""
        st = self.summary()
        level, message = self.status.judge(st, self.state, self.estimates.slip_now)
        return level, message, convert.flat_values({**st, "lifecycle_state": self.state})

    def publish_diagnostics(self, periodic: bool = True) -> None:
        level, message, flat = self.diagnostics()
        self.status.published(level, periodic, self.rejects.total)
        self.pub_diag.publish(convert.diagnostics_msg(time.time(), "wip_observer: estimate", level,
                                                      message, flat))

    def check_level(self) -> None:
        """Publish a change of level at once, not at the next diagnostics period."""
        if self.status.changed(self.diagnostics()[0]):
            self.publish_diagnostics(periodic=False)


def main(argv=None) -> int:
    return run(ObserverNode, "wip-observer", argv)


if __name__ == "__main__":
    raise SystemExit(main())
