"""The plant's outgoing topics: the runner's readings and true state as messages.

``PlantTopics`` is the runner's ``Outputs`` (wip_sim_node.runner): 'synchronous' sensors
publish the gyro with the specific force on wip/imu; 'drivers' publish wip/imu (gyro only),
wip/accel (specific force only) and wip/wheel/joint_states, each at its driver's instants; with
sensors.accel_definition 'paper' the paper's channels also go out, on wip/paper_accel. It
publishes /clock in lockstep, and with ros.markers_hz > 0 it draws the robot for Foxglove /
RViz (wip_sim_node.marker_msgs over wip_sim_node.markers' geometry). A topic nobody subscribes
to is not built (the sensor topics' subscribers are counted once per control period). The sensor
messages go out as bytes patched into their serialized form (wip_ros.cdr_layout), the same
bytes as the wip_ros.convert builders' messages serialized.
"""
from __future__ import annotations

import math
import time

from geometry_msgs.msg import AccelWithCovarianceStamped, TransformStamped
from rclpy.duration import Duration
from rclpy.serialization import serialize_message
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import Imu, JointState
from visualization_msgs.msg import MarkerArray

from wip_core import params
from wip_ros import wire
from wip_ros import contract
from wip_ros import convert
from wip_ros.cdr_layout import Layouts

from .marker_msgs import RobotMarkers
from .markers import MarkerSchedule, RobotShape
from .status import Peers


class PlantTopics:
    """The plant's lifecycle publishers: the sensor topics and the true state as patched bytes.

    tick(t_s) is called after each /clock message, end() at the end of the run and warn(text)
    for the runner's warnings: the node's timer, transition and log.
    """

    def __init__(self, node, cfg: params.Config, mode: str, tick, end, warn):
        cfg, pub = node.cfg, node.create_lifecycle_publisher
        self.node, self._tick, self.end, self.warn = node, tick, end, warn
        self.units = wire.Units.from_params(cfg)
        self.T = self.units.T
        self.frame, self.joint = cfg.ros.imu_frame, cfg.ros.wheel_joint
        sq, q = contract.sensor_pub_qos(mode), contract.pub_qos(mode)
        self.imu = pub(Imu, contract.IMU, sq)
        self.accel = pub(Imu, contract.ACCEL, sq) if cfg.sensors.timing == "drivers" else None
        self.paper = (pub(AccelWithCovarianceStamped, contract.PAPER_ACCEL, sq)
                      if cfg.sensors.accel_definition == "paper" else None)
        self.wheel = pub(JointState, contract.WHEEL, sq)
        self.true = pub(JointState, contract.TRUE_STATE, q)
        self.clock = pub(ClockMsg, contract.CLOCK, q) if mode == "lockstep" else None
        self.markers = self.wheel_frame = None
        if cfg.ros.markers_hz > 0.0:
            self.markers = pub(MarkerArray, contract.MARKERS, q)
            self.wheel_frame = pub(TransformStamped, contract.MARKERS_WHEEL_FRAME, q)
            self.shape = RobotShape(cfg)
            self.marker_schedule = MarkerSchedule(cfg.ros.markers_hz)
            self.marker_msgs = RobotMarkers(self.shape.r, self.shape.rod)
        self._clock_msg = ClockMsg()
        self._layouts = Layouts(serialize_message)
        self._sensor_subs = None    # (imu, accel, paper, wheel) subscribers, once per period
        self.command = (0.0, 0.0)       # the newest command taken: (N m, model units)

    def sensor_pubs(self) -> list:
        return [p for p in (self.imu, self.wheel, self.accel, self.paper) if p is not None]

    def marker_pubs(self) -> list:
        return [p for p in (self.markers, self.wheel_frame) if p is not None]

    def all(self) -> list:
        """Every publisher, the sensors' first."""
        return [*self.sensor_pubs(), self.true, *(p for p in [self.clock] if p is not None),
                *self.marker_pubs()]

    def peers(self, guard, sub_cmd) -> Peers:
        """Return the counts the start-up rule reads (wip_sim_node.status.waiting_for)."""
        node = self.node
        est = node.resolve_topic_name(contract.ESTIMATE)
        return Peers(
            true_state=self.true.get_subscription_count(),
            sensors=min(p.get_subscription_count() for p in self.sensor_pubs()),
            clock=None if self.clock is None else self.clock.get_subscription_count(),
            markers=tuple(p.get_subscription_count() for p in self.marker_pubs()),
            controller=guard.open or guard.controller_present,
            command_publishers=sub_cmd.get_publisher_count(),
            command_subscribers=node.count_subscribers(sub_cmd.topic_name),
            estimate_publishers=node.count_publishers(est),
            estimate_subscribers=node.count_subscribers(est))

    def destroy(self) -> None:
        for pub in self.all():
            self.node.destroy_lifecycle_publisher(pub)

    def flush(self, seconds: float, extra=()) -> None:
        """Wait up to seconds in all until every reliable reader has acknowledged the last."""
        deadline = time.monotonic() + seconds
        for pub in (*self.all(), *extra):
            try:
                pub.wait_for_all_acked(Duration(seconds=max(0.0, deadline - time.monotonic())))
            except Exception:   # the context may be shutting down
                pass

    # -- wip_sim_node.runner.Outputs ---------------------------------------------------------
    def clock_tick(self, t_s: float) -> None:
        self.clock.publish(convert.clock_msg(t_s, self._clock_msg))
        self._tick()

    def true_state(self, s, t_s) -> None:
        self._sensor_subs = None
        if self.true.get_subscription_count():
            self.true.publish(self._layouts.pack_named(t_s, convert.true_state_values(s)))
        # Markers on plant time (s.t), stamped as the true state they draw.
        if self.markers is not None and self.marker_schedule.due(s.t * self.T):
            mk, fr = (self.markers.get_subscription_count(),
                      self.wheel_frame.get_subscription_count())
            if mk or fr:
                g = self.shape.geometry(s, s.t * self.T)
                if mk:
                    self.markers.publish(self.marker_msgs.array(g, t_s))
                if fr:
                    self.wheel_frame.publish(self.marker_msgs.wheel_frame(g, t_s))

    def reading(self, r, t_s, effort: float) -> None:
        """Publish one wip_ros.wire.SiSample as its messages."""
        if self._sensor_subs is None:
            self._sensor_subs = tuple(p is not None and p.get_subscription_count() > 0
                                      for p in (self.imu, self.accel, self.paper, self.wheel))
        imu, accel, paper, wheel = self._sensor_subs
        if imu and (r.gyro is not None or (r.sensor is None and r.force is not None)):
            force = r.force if r.sensor is None else None
            self.imu.publish(self._imu_bytes(t_s, r.gyro, force, r.var_gyro, r.var_force))
        if accel and r.sensor == "accel":
            self.accel.publish(self._imu_bytes(t_s, None, r.force, 0.0, r.var_force))
        if paper and r.paper is not None:
            layout = self._layouts.get(("paper",), lambda t, y, x, vy, vx: (
                convert.paper_accel_msg(t, (y, x), (vy, vx))), 4)
            self.paper.publish(layout.pack(t_s, *r.paper, *r.var_paper))
        if wheel and r.encoder_angle is not None:
            # The command's own value when it is the torque held: the observer converts it as
            # it converts the command, to the same bits.
            tau = (self.command[0] if effort == self.command[1]
                   else self.units.torque_to_si(effort))
            self.wheel.publish(self._wheel_bytes(t_s, r.encoder_angle, r.encoder_velocity, tau))

    def _imu_bytes(self, t_s, gyro, force, var_gyro, var_force) -> bytes:
        has_gyro, has_force = gyro is not None, force is not None
        layout = self._layouts.get(("imu", has_gyro, has_force), lambda t, g, fz, fx, vg, vz, vx: (
            convert.imu_msg(t, self.frame, g if has_gyro else None,
                            (fz, fx) if has_force else None, vg, (vz, vx))), 6)
        return layout.pack(t_s, gyro if has_gyro else 0.0, *(force if has_force else (0.0, 0.0)),
                           var_gyro, *var_force)

    def _wheel_bytes(self, t_s, angle, velocity, effort) -> bytes:
        # An empty velocity or effort field is a shape of its own.
        has_v, has_e = math.isfinite(velocity), math.isfinite(effort)
        layout = self._layouts.get(("wheel", has_v, has_e), lambda t, a, v, e: convert.wheel_msg(
            t, self.joint, a, v if has_v else math.nan, effort=e if has_e else math.nan), 3)
        return layout.pack(t_s, angle, velocity, effort)
