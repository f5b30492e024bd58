"""wip-plant: the simulated WIP as a ROS 2 node over wip_sim_node.runner.PlantRunner.

The runner (ROS-free) does the stepping, the torque hold, the deadline and zeroing policy, the
fall and the trace.

This node turns the runner's readings into messages: 'synchronous' sensors publish the gyro
with the specific force on wip/imu; 'drivers' publish wip/imu (gyro only), wip/accel
(specific force only) and wip/wheel/joint_states, each at its driver's instants; with
sensors.accel_definition 'paper' the paper's channels also go out, on wip/paper_accel. It
publishes /clock in lockstep, takes the commands of ros.controller only (wip_ros.commander),
and runs the realtime loop in a thread of its own. With ros.markers_hz > 0 it draws the robot
for Foxglove / RViz (wip_sim_node.marker_msgs over wip_sim_node.markers' geometry).

Managed (wip_ros.managed): activation starts the run once the observer and the PID are
connected; deactivation pauses it (the physics stops with the sensors) and activation resumes
it. At the end of the run (duration, or a fall) the plant deactivates itself, so a manager
(wip-bringup) sees the end on the standard transition_event topic.
"""
from __future__ import annotations

import sys
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import AccelWithCovarianceStamped, TransformStamped
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.event_handler import SubscriptionEventCallbacks
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import Float64MultiArray
from visualization_msgs.msg import MarkerArray

from wip_core import wire
from wip_core.precompile import warm
from wip_ros import contract
from wip_ros import convert
from wip_ros.command_graph import CommandWatch
from wip_ros.commander import CommandGuard, qualify
from wip_ros.managed import ManagedNode
from wip_ros.matching import graph_counts, unmatched
from wip_ros import ros_params
from wip_ros.node_params import declare
from wip_ros.runtime import Throttled, Usage, run

from .marker_msgs import RobotMarkers
from .markers import MarkerSchedule, RobotShape
from .runner import PlantRunner, fall_message
from .status import Peers, RunClock, loop_status, waiting_for


class PlantNode(ManagedNode):
    role = "plant"

    def __init__(self):
        super().__init__("wip_plant")
        p = self.p = declare(self, self.role)
        cfg = self.cfg = ros_params.typed(p)
        self.mode = cfg.ros.mode
        if self.mode == "realtime":
            # The sample loop runs in its own thread; the C++ events executor keeps the GIL
            # while it waits, the classic one releases it in rcl_wait. A short switch interval
            # hands the GIL to the woken loop thread promptly.
            self.executor_kind = "single"
            sys.setswitchinterval(2e-4)
        self.units = wire.Units.from_params(p)
        self.frame, self.joint = cfg.ros.imu_frame, cfg.ros.wheel_joint
        self.drivers = cfg.sensors.timing == "drivers"
        self.guard = CommandGuard(qualify(cfg.ros.controller, self.get_namespace()))
        self.rejects = Throttled(self.get_logger())
        self.usage = Usage()
        self.pub_diag = self.create_publisher(DiagnosticArray, contract.DIAGNOSTICS, 10)
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(cfg.ros.diagnostics_period, self.publish_diagnostics,
                          clock=self._steady)
        self.runner = None
        self.run_clock = RunClock()
        self.startup_failed = False
        self._stop = threading.Event()
        self._thread = None
        self._startup = self._timeout_timer = None
        # Realtime: the loop thread finds the end of the run and hands it to the executor
        # thread (the classic executor's guard condition), which makes the transition.
        self._end = (self.create_guard_condition(self.end_run) if self.mode == "realtime"
                     else None)

    def configure(self) -> None:
        p, cfg = self.p, self.cfg
        warm({**p, "observer.method": "exact"}, " for the plant", self.get_logger().info)
        sq = contract.sensor_pub_qos(self.mode)
        pub = self.create_lifecycle_publisher
        self.pub_imu = pub(Imu, contract.IMU, sq)
        self.pub_accel = pub(Imu, contract.ACCEL, sq) if self.drivers else None
        self.pub_paper = (pub(AccelWithCovarianceStamped, contract.PAPER_ACCEL, sq)
                          if cfg.sensors.accel_definition == "paper" else None)
        self.pub_wheel = pub(JointState, contract.WHEEL, sq)
        self.pub_true = pub(JointState, contract.TRUE_STATE, contract.pub_qos(self.mode))
        self.pub_clock = (pub(ClockMsg, contract.CLOCK, contract.pub_qos(self.mode))
                          if self.mode == "lockstep" else None)
        self.pub_markers = self.pub_wheel_frame = None
        if cfg.ros.markers_hz > 0.0:
            self.pub_markers = pub(MarkerArray, contract.MARKERS, contract.pub_qos(self.mode))
            self.pub_wheel_frame = pub(TransformStamped, contract.MARKERS_WHEEL_FRAME,
                                       contract.pub_qos(self.mode))
            self.shape = RobotShape(p)
            self.marker_schedule = MarkerSchedule(cfg.ros.markers_hz)
            self.marker_msgs = RobotMarkers(self.shape.r, self.shape.rod)
        # One message per publisher, refilled (publish serializes at once).
        self._imu_msg, self._wheel_msg, self._true_msg = Imu(), JointState(), JointState()
        self._command = (0.0, 0.0)       # the newest command taken: (N m, model units)
        self._accel_msg, self._paper_msg = Imu(), AccelWithCovarianceStamped()
        self._clock_msg = ClockMsg()
        self.sub_cmd = self.create_subscription(
            Float64MultiArray, contract.COMMAND, self.on_command,
            contract.command_sub_qos(self.mode, not self.guard.open),
            event_callbacks=SubscriptionEventCallbacks(incompatible_qos=self.on_incompatible))
        self.watch = CommandWatch(self, self.guard, self.sub_cmd.topic_name, self._steady,
                                  self.publish_diagnostics)
        self.runner = PlantRunner(p, self.mode, self)
        r = self.runner
        self.get_logger().info(
            f"mode={self.mode} period={r.period_s * 1e3:.3f} ms "
            f"samples/period={r.n_sub} (sensor rate {1.0 / r.sample_s:.1f} Hz) "
            f"T={r.T:.6g} s sensors={cfg.sensors.model} torque from "
            f"{self.guard.controller or 'any publisher'}")

    def activate(self) -> None:
        if self.run_clock.started is None:
            self._startup = self.create_timer(0.05, self.check_peers, clock=self._steady)
            self._startup_t0 = time.monotonic()
            return
        self.run_clock.resume()
        self.get_logger().info("resumed")
        self.resume()

    def deactivate(self) -> None:
        if self._startup is not None:
            self.destroy_timer(self._startup)
            self._startup = None
        if not self.run_clock.running:
            return
        self.run_clock.pause()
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
        self.destroy_subscription(self.sub_cmd)
        self.watch.destroy()
        self.sub_cmd = None
        self.runner.close()

    # -- the one commander (wip_ros.commander, wip_ros.command_graph) -----------------------
    def on_incompatible(self, event) -> None:
        self.rejects.reject("incompatible_qos", f"a command publisher does not offer the "
                            f"command contract ({event.last_policy_kind.name}): none of its "
                            "commands reach the plant")

    # -- start-up: wait until the observer and the PID are connected (status.waiting_for) ----
    def peers(self) -> Peers:
        self.watch.check()
        est = self.resolve_topic_name(contract.ESTIMATE)
        return Peers(
            true_state=self.pub_true.get_subscription_count(),
            sensors=min(p.get_subscription_count() for p in self.sensor_pubs()),
            clock=None if self.pub_clock is None else self.pub_clock.get_subscription_count(),
            markers=tuple(p.get_subscription_count() for p in self.marker_pubs()),
            controller=self.guard.open or self.guard.controller_present,
            command_publishers=self.sub_cmd.get_publisher_count(),
            command_subscribers=self.count_subscribers(self.sub_cmd.topic_name),
            estimate_publishers=self.count_publishers(est),
            estimate_subscribers=self.count_subscribers(est))

    def check_peers(self) -> None:
        missing = waiting_for(self.peers(), self.cfg.ros.recorders,
                              self.cfg.observer.method == "exact")
        if missing is None and self.mode == "lockstep":
            pubs = self.sensor_pubs() + [self.pub_true, self.pub_clock] + self.marker_pubs()
            missing = unmatched(graph_counts(self, pubs))
        if missing is None:
            self.destroy_timer(self._startup)
            self._startup = None
            # Endpoint matching trails graph discovery a little.
            time.sleep(0.3)
            self.start()
        elif time.monotonic() - self._startup_t0 > self.cfg.ros.startup_timeout:
            self.destroy_timer(self._startup)
            self._startup = None
            self.get_logger().error(f"observer/PID not connected after "
                                    f"{self.cfg.ros.startup_timeout} s (waiting for "
                                    f"{missing}); giving up")
            self.startup_failed = True
            self.done = True

    def start(self) -> None:
        self.run_clock.start()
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

    def true_state(self, s, t_s) -> None:
        if self.pub_true.get_subscription_count():
            self.pub_true.publish(convert.named_msg(
                t_s, convert.true_state_values(s), self._true_msg))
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
        self.pub_clock.publish(convert.clock_msg(t_s, self._clock_msg))
        self._timeout_timer.reset()

    def warn(self, message: str) -> None:
        self.get_logger().warning(message)

    def reading(self, r, t_s, effort: float) -> None:
        """Publish one wip_core.wire.SiSample as its messages.

        A topic nobody subscribes to is not built. Synchronous: the gyro with the specific
        force on wip/imu.
        """
        if r.gyro is not None or (r.sensor is None and r.force is not None):
            if self.pub_imu.get_subscription_count():
                force = r.force if r.sensor is None else None
                self.pub_imu.publish(convert.imu_msg(t_s, self.frame, r.gyro, force, r.var_gyro,
                                                     r.var_force, self._imu_msg))
        if r.sensor == "accel" and self.pub_accel.get_subscription_count():
            self.pub_accel.publish(convert.imu_msg(t_s, self.frame, None, r.force, 0.0,
                                                   r.var_force, self._accel_msg))
        if r.paper is not None and self.pub_paper.get_subscription_count():
            self.pub_paper.publish(convert.paper_accel_msg(t_s, r.paper, r.var_paper,
                                                           self._paper_msg))
        if r.encoder_angle is not None and self.pub_wheel.get_subscription_count():
            # The command's own value when it is the torque held: the observer converts it as
            # it converts the command, to the same bits.
            tau = (self._command[0] if effort == self._command[1]
                   else self.units.torque_to_si(effort))
            self.pub_wheel.publish(convert.wheel_msg(t_s, self.joint, r.encoder_angle,
                                                     r.encoder_velocity, self._wheel_msg, tau))

    # -- commands ------------------------------------------------------------------------------
    def on_command(self, msg: Float64MultiArray) -> None:
        if not self.guard.accept(self.watch.check, time.monotonic()):
            self.rejects.reject("not_controller", f"a command offering the contract while "
                                f"{self.guard.controller} is not on the graph")
            return
        try:
            tau = convert.parse_command(msg)
            u = self.units.torque_from_si(tau)
            lim = self.cfg.torque_limit
            if lim > 0.0 and abs(u) > lim * (1.0 + 1e-12):
                # The PID clips to torque_limit: more is not a command of this loop.
                raise convert.Rejected("out_of_range", f"effort {tau:g} N m beyond torque_limit "
                                       f"{lim:g} (x ros.torque_scale)")
        except convert.Rejected as e:
            self.rejects.reject(e.kind, e.detail)
            return
        self._command = (tau, u)
        self.runner.command(u)

    def on_timeout(self) -> None:
        if not self.done:
            self.runner.timeout()

    # -- end of run ----------------------------------------------------------------------------
    def end(self) -> None:
        r = self.runner
        if r.fallen:
            self.get_logger().error(f"pendulum fell: {fall_message(r.fall_at)}; ending the run")
        self.run_clock.finish()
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
        self.run_clock.finish()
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
        st.update(self.run_clock.rates(st["samples"], st["periods"]), mode=self.mode,
                  rejected=self.rejects.total, rejected_by_kind=dict(self.rejects.counts))
        return st

    def summary(self) -> dict:
        level, message, values = self.guard.status()
        return {**self.stats(), "command_level": level, "command_status": message,
                "command": values}

    def publish_diagnostics(self) -> None:
        st = self.stats()
        c_level, c_msg, c_values = self.guard.status()
        level, msg = loop_status(st if self.runner is not None else None, (c_level, c_msg),
                                 self.state, self.run_clock.finished is not None)
        st.update(c_values, lifecycle_state=self.state)
        flat = convert.flat_values({k: v for k, v in st.items() if v is not None})
        try:
            self.pub_diag.publish(convert.diagnostics_msg(time.time(), "wip_plant: loop", level,
                                                          msg, flat))
        except Exception:  # the context may already be shut down at the very end
            pass


def main(argv=None) -> int:
    return run(PlantNode, "wip-plant", argv)


if __name__ == "__main__":
    raise SystemExit(main())
