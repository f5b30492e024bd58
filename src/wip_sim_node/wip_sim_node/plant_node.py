"""wip-plant: the simulated WIP as a ROS 2 node over wip_sim_node.runner.PlantRunner.

The runner (ROS-free) does the stepping, the torque hold, the deadline and zeroing policy, the
fall and the trace.

This node turns the runner's readings into messages: 'synchronous' sensors publish the gyro
with the specific force on wip/imu; 'drivers' publish wip/imu (gyro only), wip/accel
(specific force only) and wip/wheel/joint_states, each at its driver's instants; with
sensors.accel_definition 'paper' the paper's channels also go out, on wip/paper_accel. It
publishes /clock in lockstep, takes the commands of ros.controller only (wip_ros.commander),
and runs the realtime loop in a thread of its own. With ros.markers_hz > 0 it draws the robot
for Foxglove / RViz (RobotMarkers below, geometry from wip_sim_node.markers).

Managed (wip_ros.managed): activation starts the run once the observer and the PID are
connected; deactivation pauses it (the physics stops with the sensors) and activation resumes
it. At the end of the run (duration, or a fall) the plant deactivates itself, so a manager
(wip-bringup) sees the end on the standard transition_event topic.
"""
from __future__ import annotations

import math
import sys
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import AccelWithCovarianceStamped, Point, TransformStamped
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.event_handler import SubscriptionEventCallbacks
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import ColorRGBA, Float64MultiArray
from visualization_msgs.msg import Marker, MarkerArray

from wip_core import loop, wire
from wip_core.params import typed
from wip_ros import contract as C
from wip_ros import convert as M
from wip_ros.commander import CommandGuard, Endpoint, qualify
from wip_ros.managed import ManagedNode
from wip_ros import ros_params as RP
from wip_ros.node_params import declare
from wip_ros.runtime import Throttled, Usage, run

from .markers import SURFACE_POINTS, WHEEL_WIDTH, MarkerSchedule, RobotShape
from .runner import PlantRunner, fall_message

GRAPH_PERIOD_S = 0.2           # how often the command topic's publishers are checked


class PlantNode(ManagedNode):
    role = "plant"

    def __init__(self):
        super().__init__("wip_plant")
        p = self.p = declare(self, self.role)
        cfg = self.cfg = typed(p, RP.SPECS)
        self.mode = cfg.ros.mode
        if self.mode == "realtime":
            # The sample loop runs in its own thread; the C++ events executor keeps the GIL
            # while it waits, the classic one releases it in rcl_wait. A short switch interval
            # hands the GIL to the woken loop thread promptly.
            self.executor_kind = "single"
            sys.setswitchinterval(2e-4)
        loop.warm_up({**p, "observer.method": "exact"})   # the plant's own code only
        self.units = wire.Units.from_params(p)
        self.frame, self.joint = cfg.ros.imu_frame, cfg.ros.wheel_joint
        self.drivers = cfg.sensors.timing == "drivers"
        self.guard = CommandGuard(qualify(cfg.ros.controller, self.get_namespace()))
        self.rejects = Throttled(self.get_logger())
        self.usage = Usage()
        self.pub_diag = self.create_publisher(DiagnosticArray, C.DIAGNOSTICS, 10)
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(cfg.ros.diagnostics_period, self.publish_diagnostics,
                          clock=self._steady)
        self._level = None
        self.runner = None
        self.started_wall = self.finished_wall = None
        self.startup_failed = False
        self.paused_s = 0.0         # wall seconds deactivated during the run
        self._paused_at = None
        self._stop = threading.Event()
        self._thread = None
        self._startup = self._timeout_timer = self._monitor = None
        # Realtime: the loop thread finds the end of the run and hands it to the executor
        # thread (the classic executor's guard condition), which makes the transition.
        self._end = (self.create_guard_condition(self.end_run) if self.mode == "realtime"
                     else None)

    def configure(self) -> None:
        p, cfg = self.p, self.cfg
        sq = C.sensor_pub_qos(self.mode)
        pub = self.create_lifecycle_publisher
        self.pub_imu = pub(Imu, C.IMU, sq)
        self.pub_accel = pub(Imu, C.ACCEL, sq) if self.drivers else None
        self.pub_paper = (pub(AccelWithCovarianceStamped, C.PAPER_ACCEL, sq)
                          if cfg.sensors.accel_definition == "paper" else None)
        self.pub_wheel = pub(JointState, C.WHEEL, sq)
        self.pub_true = pub(JointState, C.TRUE_STATE, C.pub_qos(self.mode))
        self.pub_clock = (pub(ClockMsg, C.CLOCK, C.pub_qos(self.mode))
                          if self.mode == "lockstep" else None)
        self.pub_markers = self.pub_wheel_frame = None
        if cfg.ros.markers_hz > 0.0:
            self.pub_markers = pub(MarkerArray, C.MARKERS, C.pub_qos(self.mode))
            self.pub_wheel_frame = pub(TransformStamped, C.MARKERS_WHEEL_FRAME,
                                       C.pub_qos(self.mode))
            self.shape = RobotShape(p)
            self.marker_schedule = MarkerSchedule(cfg.ros.markers_hz)
            self.marker_msgs = RobotMarkers(self.shape.r, self.shape.rod)
        # One message per publisher, refilled (publish serializes at once).
        self._imu_msg, self._wheel_msg, self._true_msg = Imu(), JointState(), JointState()
        self._accel_msg, self._paper_msg = Imu(), AccelWithCovarianceStamped()
        self._clock_msg = ClockMsg()
        self.sub_cmd = self.create_subscription(
            Float64MultiArray, C.COMMAND, self.on_command,
            C.command_sub_qos(self.mode, not self.guard.open),
            event_callbacks=SubscriptionEventCallbacks(incompatible_qos=self.on_incompatible))
        self._graph = self.create_timer(GRAPH_PERIOD_S, self.check_graph, clock=self._steady)
        self.runner = PlantRunner(p, self.mode, self)
        r = self.runner
        self.get_logger().info(
            f"mode={self.mode} period={r.period_s * 1e3:.3f} ms "
            f"samples/period={r.n_sub} (sensor rate {1.0 / r.sample_s:.1f} Hz) "
            f"T={r.T:.6g} s sensors={cfg.sensors.model} torque from "
            f"{self.guard.controller or 'any publisher'}")

    def activate(self) -> None:
        if self.started_wall is None:
            self._startup = self.create_timer(0.05, self.check_peers, clock=self._steady)
            self._startup_t0 = time.monotonic()
            return
        if self._paused_at is not None:
            self.paused_s += time.monotonic() - self._paused_at
            self._paused_at = None
        self.get_logger().info("resumed")
        self.resume()

    def deactivate(self) -> None:
        if self._startup is not None:
            self.destroy_timer(self._startup)
            self._startup = None
        if self.started_wall is None or self.finished_wall is not None:
            return
        self._paused_at = time.monotonic()
        if self.mode == "lockstep":
            self.runner.waiting = False
            self._timeout_timer.cancel()
        else:
            self._stop.set()
            if self._thread is not None and self._thread is not threading.current_thread():
                self._thread.join(5.0)
        self.get_logger().info("paused (deactivated)")

    def cleanup(self) -> None:
        for pub in self.sensor_pubs() + [self.pub_true, self.pub_clock] + self.marker_pubs():
            if pub is not None:
                self.destroy_lifecycle_publisher(pub)
        for sub in (self.sub_cmd, self._monitor):
            if sub is not None:
                self.destroy_subscription(sub)
        self.destroy_timer(self._graph)
        self.sub_cmd = self._monitor = None
        self.runner.close()

    # -- the one commander (wip_ros.commander) ---------------------------------------------
    def check_graph(self) -> None:
        found = [Endpoint(qualify(e.node_name, e.node_namespace), bytes(e.endpoint_gid).hex(),
                          C.offers_command_contract(e.qos_profile))
                 for e in self.get_publishers_info_by_topic(self.sub_cmd.topic_name)]
        came, went = self.guard.endpoints(found)
        for e in came:
            self.get_logger().error(
                f"{e.node} publishes on {self.sub_cmd.topic_name}: only "
                f"{self.guard.controller} drives the wheel (ros.controller); "
                + ("it offers the command contract, so its commands cannot be told apart"
                   if e.contract else "its commands are refused"))
        for e in went:
            self.get_logger().info(f"{e.node} no longer publishes commands")
        if self.guard.watching and self._monitor is None:
            self._monitor = self.create_subscription(
                Float64MultiArray, C.COMMAND, self.on_monitored, C.BEST_EFFORT,
                event_callbacks=SubscriptionEventCallbacks(incompatible_qos=lambda e: None))
        elif not self.guard.watching and self._monitor is not None:
            self.destroy_subscription(self._monitor)
            self._monitor = None
        self.guard.settle(self._monitor is not None
                          and self._monitor.get_publisher_count() >= len(found))
        # A new other publisher goes out at once, not at the next diagnostics period.
        if self.guard.status()[0] == M.ERROR and self._level != M.ERROR:
            self.publish_diagnostics()

    def on_monitored(self, msg) -> None:
        self.guard.seen()

    def on_incompatible(self, event) -> None:
        self.rejects.reject("incompatible_qos", f"a command publisher does not offer the "
                            f"command contract ({event.last_policy_kind.name}): none of its "
                            "commands reach the plant")

    # -- start-up: wait until the observer and the PID are connected --------------------------
    def peers_ready(self) -> bool:
        rec = self.cfg.ros.recorders
        exact = self.cfg.observer.method == "exact"
        # The observer reads the true state (exact) or the sensors; recorders read everything.
        if self.pub_true.get_subscription_count() < rec + exact:
            return False
        if min(p.get_subscription_count() for p in self.sensor_pubs()) < rec + (not exact):
            return False
        clock = self.pub_clock
        if rec and clock is not None and clock.get_subscription_count() < rec + 1:
            return False
        if rec and any(p.get_subscription_count() < rec for p in self.marker_pubs()):
            return False
        self.check_graph()
        if not (self.guard.open or self.guard.controller_present):
            return False
        cmd = self.sub_cmd.topic_name
        # Matched (not just discovered) publisher of the command: the PID's first command
        # must not go into an endpoint that has not matched ours yet.
        if self.sub_cmd.get_publisher_count() < 1 or self.count_subscribers(cmd) < 1 + rec:
            return False
        est = self.resolve_topic_name(C.ESTIMATE)
        return self.count_publishers(est) >= 1 and self.count_subscribers(est) >= 1 + rec

    def check_peers(self) -> None:
        if self.peers_ready():
            self.destroy_timer(self._startup)
            self._startup = None
            # Endpoint matching trails graph discovery a little.
            time.sleep(0.3)
            self.start()
        elif time.monotonic() - self._startup_t0 > self.cfg.ros.startup_timeout:
            self.destroy_timer(self._startup)
            self._startup = None
            self.get_logger().error("observer/PID not connected after "
                                    f"{self.cfg.ros.startup_timeout} s; giving up")
            self.startup_failed = True
            self.done = True

    def start(self) -> None:
        self.started_wall = time.monotonic()
        self.usage.active()
        self.get_logger().info("peers connected; running")
        if self.mode == "lockstep":
            self._timeout_timer = self.create_timer(self.cfg.ros.command_timeout,
                                                    self.on_timeout, clock=self._steady)
            self.runner.lockstep_start()
        else:
            self.resume()

    def resume(self) -> None:
        if self.mode == "lockstep":
            self._timeout_timer.reset()
            self.runner.lockstep_resume()
            return
        self._stop.clear()
        self._thread = threading.Thread(target=self.runner.realtime_loop, args=(self._stop,),
                                        name="plant-loop", daemon=True)
        self._thread.start()

    # -- the runner's outputs --------------------------------------------------------------------
    def sensor_pubs(self) -> list:
        pubs = [self.pub_imu, self.pub_wheel, self.pub_accel, self.pub_paper]
        return [p for p in pubs if p is not None]

    def marker_pubs(self) -> list:
        return [p for p in (self.pub_markers, self.pub_wheel_frame) if p is not None]

    def true_state(self, s, t_s: float) -> None:
        if self.pub_true.get_subscription_count():
            self.pub_true.publish(M.named_msg(t_s, M.true_state_values(s), self._true_msg))
        # Markers on plant time (s.t), stamped as the true state they draw.
        if self.pub_markers is not None and self.marker_schedule.due(s.t * self.runner.T):
            mk, fr = (self.pub_markers.get_subscription_count(),
                      self.pub_wheel_frame.get_subscription_count())
            if mk or fr:
                g = self.shape.geometry(s, s.t * self.runner.T)
                if mk:
                    self.pub_markers.publish(self.marker_msgs.array(g, t_s))
                if fr:
                    self.pub_wheel_frame.publish(self.marker_msgs.wheel_frame(g, t_s))

    def clock_tick(self, t_s: float) -> None:
        self.pub_clock.publish(M.clock_msg(t_s, self._clock_msg))
        self._timeout_timer.reset()

    def warn(self, message: str) -> None:
        self.get_logger().warning(message)

    def reading(self, r, t_s: float) -> None:
        """Publish one wip_core.wire.SiSample as its messages.

        A topic nobody subscribes to is not built. Synchronous: the gyro with the specific
        force on wip/imu.
        """
        if r.gyro is not None or (r.sensor is None and r.force is not None):
            if self.pub_imu.get_subscription_count():
                force = r.force if r.sensor is None else None
                self.pub_imu.publish(M.imu_msg(t_s, self.frame, r.gyro, force, r.var_gyro,
                                               r.var_force, self._imu_msg))
        if r.sensor == "accel" and self.pub_accel.get_subscription_count():
            self.pub_accel.publish(M.imu_msg(t_s, self.frame, None, r.force, 0.0, r.var_force,
                                             self._accel_msg))
        if r.paper is not None and self.pub_paper.get_subscription_count():
            self.pub_paper.publish(M.paper_accel_msg(t_s, r.paper, r.var_paper,
                                                     self._paper_msg))
        if r.encoder_angle is not None and self.pub_wheel.get_subscription_count():
            self.pub_wheel.publish(M.wheel_msg(t_s, self.joint, r.encoder_angle,
                                               r.encoder_velocity, self._wheel_msg))

    # -- commands ------------------------------------------------------------------------------
    def on_command(self, msg: Float64MultiArray) -> None:
        if not self.guard.accept():
            self.rejects.reject("not_controller", f"a command offering the contract while "
                                f"{self.guard.controller} is not on the graph")
            return
        try:
            tau = M.parse_command(msg)
            u = self.units.torque_from_si(tau)
            lim = self.cfg.torque_limit
            if lim > 0.0 and abs(u) > lim * (1.0 + 1e-12):
                # The PID clips to torque_limit: more is not a command of this loop.
                raise M.Rejected("out_of_range", f"effort {tau:g} N m beyond torque_limit "
                                 f"{lim:g} (x ros.torque_scale)")
        except M.Rejected as e:
            self.rejects.reject(e.kind, e.detail)
            return
        self.runner.command(u)

    def on_timeout(self) -> None:
        if not self.done:
            self.runner.timeout()

    # -- end of run ----------------------------------------------------------------------------
    def end(self) -> None:
        r = self.runner
        if r.fallen:
            self.get_logger().error(f"pendulum fell: {fall_message(r.fall_at)}; ending the run")
        self.finished_wall = time.monotonic()
        self.usage.stop()
        if self._end is not None:
            self._end.trigger()
        else:
            self.end_run()

    def end_run(self) -> None:
        """End the run: deactivate, then see the last messages delivered.

        A manager sees the deactivation on transition_event and stops the observer and the PID
        before their watchdogs take the silence for a fault.
        """
        if self.state == "active":
            self.trigger_deactivate()
        self.publish_diagnostics()
        # The last samples and the final status (ERROR on a fall) must reach every reliable
        # reader before the process goes: a recorder that is behind could otherwise lose them
        # with the writer.
        end = time.monotonic() + 2.0
        for pub in (self.pub_true, self.pub_imu, self.pub_wheel, self.pub_clock, self.pub_diag,
                    *self.marker_pubs()):
            if pub is None:
                continue
            try:
                pub.wait_for_all_acked(Duration(seconds=max(0.0, end - time.monotonic())))
            except Exception:   # the context may be shutting down
                pass
        self.done = True

    def finish(self) -> None:
        self._stop.set()
        if self.finished_wall is None:
            self.finished_wall = time.monotonic()
        if self.runner is not None:
            self.runner.close()

    def exit_code(self) -> int:
        fallen = self.runner is not None and self.runner.fallen
        return 1 if fallen or self.startup_failed else 0

    # -- reporting -----------------------------------------------------------------------------
    def stats(self) -> dict:
        if self.runner is None:      # never configured
            return {"mode": self.mode, "started": False, "fallen": False, "fall": None,
                    "rejected_by_kind": {}, "final": {}}
        st = self.runner.stats()
        wall = ((self.finished_wall or time.monotonic()) - self.started_wall
                if self.started_wall else 0.0)
        st.update({"mode": self.mode, "wall_s": wall,
                   "sensor_rate_hz": st["samples"] / wall if wall > 0 else 0.0,
                   "periods_per_s": st["periods"] / wall if wall > 0 else 0.0,
                   "rejected": self.rejects.total, "rejected_by_kind": dict(self.rejects.counts),
                   "started": self.started_wall is not None, "paused_s": self.paused_s})
        return st

    def summary(self) -> dict:
        level, message, values = self.guard.status()
        return {**self.stats(), "command_level": level, "command_status": message,
                "command": values}

    def publish_diagnostics(self) -> None:
        st = self.stats()
        if self.runner is None:
            level, msg = M.OK, "not configured"
        elif st["fallen"]:
            level, msg = M.ERROR, "fallen: " + fall_message(st["fall"])
        else:
            level = M.WARN if st["deadline_misses"] or st["timeouts"] or st["zeroed"] else M.OK
            msg = (f"{st['periods']} periods, {st['deadline_misses']} misses, "
                   f"{st['timeouts']} timeouts")
        c_level, c_msg, c_values = self.guard.status()
        if c_level > level:
            level, msg = c_level, c_msg
        elif c_level:
            msg += "; " + c_msg
        if self.state != "active" and self.finished_wall is None:
            msg = f"{self.state} (lifecycle): {msg}"
        self._level = level
        st.update(c_values, lifecycle_state=self.state)
        flat = M.flat_values({k: v for k, v in st.items() if v is not None})
        try:
            self.pub_diag.publish(M.diagnostics_msg(time.time(), "wip_plant: loop", level, msg,
                                                    flat))
        except Exception:  # the context may already be shut down at the very end
            pass


# -- markers -------------------------------------------------------------------------------------
def _rgba(r: float, g: float, b: float, a: float = 1.0) -> ColorRGBA:
    return ColorRGBA(r=r, g=g, b=b, a=a)


class RobotMarkers:
    """The robot as a visualization_msgs/MarkerArray, from a markers.RobotGeometry.

    Namespace "wip", frame "world" (contract.MARKER_FRAME, REP 103: x forward, z up, the wheel
    axle along y), action ADD, lifetime 0 (until replaced), frame_locked false; the same six
    ids every time, so each array replaces the last:

    0 wheel: CYLINDER at the wheel centre, its axis along y (rotated 90 deg about x),
      diameter 2 r, width markers.WHEEL_WIDTH r;
    1 rod: LINE_LIST from the centre to the bob (length l);
    2 bob: SPHERE at the pendulum's tip;
    3 surface: LINE_STRIP, the contact path SURFACE_HALF_SPAN l either side of the wheel;
    4 spoke: LINE_LIST from the centre to the rim point that was on top at beta = 0 (shows
      beta), on the wheel's -y face;
    5 label: TEXT_VIEW_FACING above the bob: t, u, beta' and the contact mode.

    wheel_frame() is the matching geometry_msgs/TransformStamped world -> wip_wheel (the
    wheel centre, world axes), for a 3D view to follow. The messages are refilled in place
    (publish serializes at once).
    """

    NS = "wip"
    WHEEL, ROD, BOB, SURFACE, SPOKE, LABEL = range(6)

    def __init__(self, r: float, rod: float):
        self.r, self.rod = r, rod
        w = WHEEL_WIDTH * r
        self.face_y = -(0.5 * w + 0.01 * r)
        spec = ((Marker.CYLINDER, (2 * r, 2 * r, w), _rgba(0.25, 0.25, 0.28)),
                (Marker.LINE_LIST, (0.03 * rod, 0.0, 0.0), _rgba(0.65, 0.65, 0.7)),
                (Marker.SPHERE, (0.16 * rod,) * 3, _rgba(0.85, 0.2, 0.15)),
                (Marker.LINE_STRIP, (0.08 * r, 0.0, 0.0), _rgba(0.55, 0.4, 0.25)),
                (Marker.LINE_LIST, (0.08 * r, 0.0, 0.0), _rgba(1.0, 0.75, 0.1)),
                (Marker.TEXT_VIEW_FACING, (0.0, 0.0, 0.1 * rod), _rgba(0.1, 0.45, 0.9)))
        self.msg = MarkerArray()
        for i, (kind, scale, color) in enumerate(spec):
            m = Marker()
            m.header.frame_id = C.MARKER_FRAME
            m.ns, m.id, m.type, m.action = self.NS, i, kind, Marker.ADD
            m.scale.x, m.scale.y, m.scale.z = scale
            m.color = color
            m.frame_locked = False
            m.pose.orientation.w = 1.0
            self.msg.markers.append(m)
        # The cylinder's axis (its z) along the axle: 90 deg about x.
        q = self.msg.markers[self.WHEEL].pose.orientation
        q.x = q.w = math.sqrt(0.5)
        self.msg.markers[self.ROD].points = [Point(), Point()]
        self.msg.markers[self.SPOKE].points = [Point(), Point()]
        self.msg.markers[self.SURFACE].points = [Point() for _ in range(SURFACE_POINTS)]
        self.frame = TransformStamped()
        self.frame.header.frame_id = C.MARKER_FRAME
        self.frame.child_frame_id = C.WHEEL_FRAME
        self.frame.transform.rotation.w = 1.0

    def array(self, g, t_s: float) -> MarkerArray:
        st = M.stamp(t_s)
        mk = self.msg.markers
        for m in mk:
            m.header.stamp = st
        (cx, cz), (tx, tz), (sx, sz) = g.centre, g.tip, g.spoke
        p = mk[self.WHEEL].pose.position
        p.x, p.z = cx, cz
        a, b = mk[self.ROD].points
        a.x, a.z, b.x, b.z = cx, cz, tx, tz
        p = mk[self.BOB].pose.position
        p.x, p.z = tx, tz
        for pt, (x, z) in zip(mk[self.SURFACE].points, g.surface):
            pt.x, pt.z = x, z
        a, b = mk[self.SPOKE].points
        a.x, a.z, b.x, b.z = cx, cz, sx, sz
        a.y = b.y = self.face_y
        p = mk[self.LABEL].pose.position
        p.x, p.z = tx, tz + 0.3 * self.rod
        contact = {0: "stuck", 1: "rolling +", -1: "rolling -"}.get(g.contact, str(g.contact))
        mk[self.LABEL].text = (f"t = {g.t:.1f} ({g.t_s:.2f} s)\nu = {g.u:+.5f}\n"
                               f"beta' = {g.beta_dot:+.5f} {contact}")
        return self.msg

    def wheel_frame(self, g, t_s: float) -> TransformStamped:
        f = self.frame
        f.header.stamp = M.stamp(t_s)
        f.transform.translation.x, f.transform.translation.z = g.centre
        return f


def main(argv=None) -> int:
    return run(PlantNode, "wip-plant", argv)


if __name__ == "__main__":
    raise SystemExit(main())
