"""wip-plant: the simulated WIP as a ROS 2 node (thin wrapper around wip_core.model.Plant).

realtime: a wall-clock loop thread integrates in steps of 1/ros.sensor_rate_hz (rounded to a
whole number per control period) and holds the newest command (zero-order hold); a period
whose command did not arrive before the next period starts is a deadline miss.
lockstep: publishes /clock once per control period and advances only once that period's
command arrived (or ros.command_timeout passed: the last command is held, counted).

Sensors (sensors.timing): 'synchronous' reads every sensor at each step (lockstep: at each
control instant) and publishes the gyro with the specific force on wip/imu; 'drivers' reads
the gyro, the accelerometer and the encoder on wip_core.timing's schedule, each at its own
instants and stamped with its own offset and jitter, on wip/imu (gyro only), wip/accel
(specific force only) and wip/wheel/joint_states (realtime: a sample goes out at the first
step at or after its instant). With sensors.accel_definition 'paper' the paper's channels
also go out, on wip/paper_accel. The lockstep sequence is that of
wip_core.simulate.closed_loop, so the trajectory is the headless one, bit for bit.

Managed (wip_ros.managed): activation starts the run once the observer and the PID are
connected; deactivation pauses it (the physics stops with the sensors) and activation resumes
it. At the end of the run (duration, or a fall) the plant deactivates itself, so a manager
(wip-bringup) sees the end on the standard transition_event topic. Torque is taken only from
ros.controller (wip_ros.commander).
"""
from __future__ import annotations

import sys
import threading
import time

from rclpy.clock import Clock, ClockType
from rclpy.event_handler import SubscriptionEventCallbacks
from rosgraph_msgs.msg import Clock as ClockMsg
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import AccelWithCovarianceStamped
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import Float64MultiArray

from wip_core import wire
from wip_core.model import Plant
from wip_core.simulate import format_row
from wip_core.timing import Sampler, Schedule
from wip_ros import contract as C
from wip_ros import convert as M
from wip_ros.commander import CommandGuard, Endpoint, qualify
from wip_ros.managed import ManagedNode
from wip_ros.node_params import declare_all
from wip_ros.runtime import Throttled, Usage, run

from .sensing import SensorPath

SPIN_BEFORE_PERIOD_S = 1e-3   # 4 % of one core at the default 22.6 ms period
TRACE_COLUMNS = ("t", "A", "alpha", "alpha_dot", "beta", "beta_dot", "u", "contact")


GRAPH_PERIOD_S = 0.2           # how often the command topic's publishers are checked


class PlantNode(ManagedNode):
    role = "plant"

    def __init__(self):
        super().__init__("wip_plant")
        p = self.p = declare_all(self)
        self.mode = p["ros.mode"]
        if self.mode == "realtime":
            # The sample loop runs in its own thread; the C++ events executor keeps the GIL
            # while it waits, the classic one releases it in rcl_wait. A short switch interval
            # hands the GIL to the woken loop thread promptly.
            self.executor_kind = "single"
            sys.setswitchinterval(2e-4)
        self._stop = threading.Event()
        self._thread = None
        dt = p["dt"]
        T = wire.Units.from_params(p).T
        self.n_sub = max(1, round(dt * T * p["ros.sensor_rate_hz"])) if self.mode == "realtime" else 1
        self.sub_dt = dt / self.n_sub
        # Compile (or load from numba's cache) before the loop starts, not in its first period.
        warm = Plant(p)
        SensorPath(p, self.sub_dt).read(warm.sample())
        warm.advance(0.0)
        self.units = wire.Units.from_params(p)
        self.T = self.units.T
        self.period_s = dt * self.T
        self.sample_s = self.period_s / self.n_sub
        self.periods = int(round(p["ros.duration"] / dt)) if p["ros.duration"] > 0 else -1
        self.frame, self.joint = p["ros.imu_frame"], p["ros.wheel_joint"]
        self.drivers = not Schedule(p).synchronous
        self.guard = CommandGuard(qualify(p["ros.controller"], self.get_namespace()))
        self.rejects = Throttled(self.get_logger())
        self.usage = Usage()
        self.pub_diag = self.create_publisher(DiagnosticArray, C.DIAGNOSTICS, 10)
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(p["ros.diagnostics_period"], self.publish_diagnostics,
                          clock=self._steady)
        self._level = None

        # counters
        self.deadline_misses = 0    # realtime: a period without a new command
        self.timeouts = 0           # lockstep: a period whose command did not come in time
        self.zeroed = 0             # periods in which the plant zeroed the torque itself
        self.commands = 0
        self.samples = 0
        self.skipped = 0            # realtime samples not published because the loop was late
        self.fallen = False
        self.fall_at = None         # (t, alpha) of the sample found beyond fall_limit
        self.started_wall = None
        self.finished_wall = None
        self.paused_s = 0.0         # wall seconds deactivated during the run
        self._paused_at = None
        self.plant = None
        self._trace = None

        # latest command (written by the executor thread, read by the realtime loop)
        self._cmd_seq = 0
        self._cmd_u = 0.0
        self._cmd_wall = None
        self._waiting = False
        self._published_seq = 0
        self._last_cmd_plant_t = 0.0   # plant time (s) of the last command taken
        self._startup = self._timeout_timer = self._monitor = None
        self._inside = []
        self._rt_i = 0               # realtime: samples done (the loop resumes from here)
        self._rt_next = None         # realtime: (sample, readings, inside) not yet published
        # Realtime: the loop thread finds the end of the run and hands it to the executor
        # thread (the classic executor's guard condition), which makes the transition.
        self._end = (self.create_guard_condition(self.end_run) if self.mode == "realtime"
                     else None)

    def configure(self) -> None:
        p = self.p
        self.plant = Plant(dict(p, dt=self.sub_dt, h=min(p["h"], self.sub_dt)) if self.n_sub > 1
                           else p)
        self.sensors = SensorPath(p, self.sub_dt)
        schedule = Schedule(p)
        self.sampler = Sampler(schedule, self.plant, self.sensors.read) if self.drivers else None
        sq = C.sensor_pub_qos(self.mode)
        pub = self.create_lifecycle_publisher
        self.pub_imu = pub(Imu, C.IMU, sq)
        self.pub_accel = pub(Imu, C.ACCEL, sq) if self.drivers else None
        self.pub_paper = (pub(AccelWithCovarianceStamped, C.PAPER_ACCEL, sq)
                          if p["sensors.accel_definition"] == "paper" else None)
        self.pub_wheel = pub(JointState, C.WHEEL, sq)
        self.pub_true = pub(JointState, C.TRUE_STATE, C.pub_qos(self.mode))
        self.pub_clock = (pub(ClockMsg, C.CLOCK, C.pub_qos(self.mode))
                          if self.mode == "lockstep" else None)
        # One message per publisher, refilled (publish serializes at once).
        self._imu_msg, self._wheel_msg, self._true_msg = Imu(), JointState(), JointState()
        self._accel_msg, self._paper_msg = Imu(), AccelWithCovarianceStamped()
        self._clock_msg = ClockMsg()
        self.sub_cmd = self.create_subscription(
            Float64MultiArray, C.COMMAND, self.on_command,
            C.command_sub_qos(self.mode, not self.guard.open),
            event_callbacks=SubscriptionEventCallbacks(incompatible_qos=self.on_incompatible))
        self._graph = self.create_timer(GRAPH_PERIOD_S, self.check_graph, clock=self._steady)
        if p["ros.trace_csv"]:
            self._trace = open(p["ros.trace_csv"], "w", encoding="utf-8")
            self._trace.write(",".join(TRACE_COLUMNS) + "\n")
        self.get_logger().info(
            f"mode={self.mode} period={self.period_s * 1e3:.3f} ms "
            f"samples/period={self.n_sub} (sensor rate {1.0 / self.sample_s:.1f} Hz) "
            f"T={self.T:.6g} s sensors={p['sensors.model']} torque from "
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
            self._waiting = False
            if self._timeout_timer is not None:
                self._timeout_timer.cancel()
        else:
            self._stop.set()
            if self._thread is not None and self._thread is not threading.current_thread():
                self._thread.join(5.0)
        self.get_logger().info("paused (deactivated)")

    def cleanup(self) -> None:
        for pub in self.sensor_pubs() + [self.pub_true, self.pub_clock]:
            if pub is not None:
                self.destroy_lifecycle_publisher(pub)
        for sub in (self.sub_cmd, self._monitor):
            if sub is not None:
                self.destroy_subscription(sub)
        self.destroy_timer(self._graph)
        self.sub_cmd = self._monitor = None
        if self._trace:
            self._trace.close()
            self._trace = None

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
        if self.guard.status()[0] != (self._level or 0) and self.guard.status()[0] == M.ERROR:
            self.publish_diagnostics()

    def on_monitored(self, msg) -> None:
        self.guard.seen()

    def on_incompatible(self, event) -> None:
        self.rejects.reject("incompatible_qos", f"a command publisher does not offer the "
                            f"command contract ({event.last_policy_kind.name}): none of its "
                            "commands reach the plant")

    # -- start-up: wait until the observer and the PID are connected --------------------------
    def peers_ready(self) -> bool:
        rec = self.p["ros.recorders"]
        exact = self.p["observer.method"] == "exact"
        # The observer reads the true state (exact) or the sensors; recorders read everything.
        if self.pub_true.get_subscription_count() < rec + exact:
            return False
        if min(p.get_subscription_count() for p in self.sensor_pubs()) < rec + (not exact):
            return False
        if rec and self.pub_clock is not None and self.pub_clock.get_subscription_count() < rec + 1:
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
        elif time.monotonic() - self._startup_t0 > self.p["ros.startup_timeout"]:
            self.destroy_timer(self._startup)
            self._startup = None
            self.get_logger().error("observer/PID not connected after "
                                    f"{self.p['ros.startup_timeout']} s; giving up")
            self.startup_failed = True
            self.done = True

    def start(self) -> None:
        self.started_wall = time.monotonic()
        self.usage.active()
        self.get_logger().info("peers connected; running")
        if self.mode == "lockstep":
            self._timeout_timer = self.create_timer(self.p["ros.command_timeout"],
                                                    self.on_timeout, clock=self._steady)
            self.lockstep_publish()
        else:
            self.resume()

    def resume(self) -> None:
        if self.mode == "lockstep":
            if self._cmd_seq != self._published_seq:    # the period's command came meanwhile
                self.lockstep_finish(self._cmd_u)
            else:
                self._waiting = True
                self._timeout_timer.reset()
            return
        self._stop.clear()
        self._thread = threading.Thread(target=self.realtime_loop, name="plant-loop",
                                        daemon=True)
        self._thread.start()

    # -- publishing ---------------------------------------------------------------------------
    def sensor_pubs(self) -> list:
        pubs = [self.pub_imu, self.pub_wheel, self.pub_accel, self.pub_paper]
        return [p for p in pubs if p is not None]

    def publish_sample(self, s, r: dict, t_s: float, with_true: bool) -> None:
        """Synchronous: r = self.sensors.read(s), read on every sample, published or not (the
        noise draws stay those of the headless loop); the true state on period samples."""
        if r is not None:
            self.publish_reading(r, t_s)
        if with_true and self.pub_true.get_subscription_count():
            self.pub_true.publish(M.named_msg(t_s, M.true_state_values(s), self._true_msg))

    def publish_reading(self, r: dict, t_s: float) -> None:
        """One reading as its messages (a topic nobody subscribes to is not built)."""
        sensor = r["sensor"]
        if "gyro" in r or (sensor is None and "force" in r):
            if self.pub_imu.get_subscription_count():
                force = r.get("force") if sensor is None else None
                self.pub_imu.publish(M.imu_msg(t_s, self.frame, r.get("gyro"), force,
                                               r.get("var_gyro", 0.0),
                                               r.get("var_force", (0.0, 0.0)), self._imu_msg))
        if "force" in r and sensor == "accel" and self.pub_accel.get_subscription_count():
            self.pub_accel.publish(M.imu_msg(t_s, self.frame, None, r["force"], 0.0,
                                             r["var_force"], self._accel_msg))
        if "paper" in r and self.pub_paper.get_subscription_count():
            self.pub_paper.publish(M.paper_accel_msg(t_s, r["paper"], r["var_paper"],
                                                     self._paper_msg))
        if "encoder_angle" in r and self.pub_wheel.get_subscription_count():
            self.pub_wheel.publish(M.wheel_msg(t_s, self.joint, r["encoder_angle"],
                                               r["encoder_velocity"], self._wheel_msg))
        self.samples += 1

    def advance_reading(self, u: float, t_end: float) -> list:
        """Advance one plant step holding u: [(stamp s, reading)] of the drivers inside it."""
        if self.sampler is None:
            self.plant.advance(u)
            return []
        return [(smp.stamp * self.T, r) for smp, r in self.sampler.advance(u, t_end)]

    def read_at(self, s) -> list:
        """The readings at sample s: all sensors (synchronous) or the drivers due at s.t."""
        if self.sampler is None:
            return [(s.t * self.T, self.sensors.read(s))]
        return [(smp.stamp * self.T, r) for smp, r in self.sampler.at(s)]

    def trace(self, s, u: float) -> None:
        if self._trace:
            self._trace.write(format_row((s.t, s.A, s.alpha, s.alpha_dot, s.beta, s.beta_dot,
                                          u, s.contact)) + "\n")

    # -- commands ------------------------------------------------------------------------------
    def on_command(self, msg: Float64MultiArray) -> None:
        if not self.guard.accept():
            self.rejects.reject("not_controller", f"a command offering the contract while "
                                f"{self.guard.controller} is not on the graph")
            return
        try:
            tau = M.parse_command(msg)
            u = self.units.torque_from_si(tau)
            lim = self.p["torque_limit"]
            if lim > 0.0 and abs(u) > lim * (1.0 + 1e-12):
                # The PID clips to torque_limit: more is not a command of this loop.
                raise M.Rejected("out_of_range", f"effort {tau:g} N m beyond torque_limit "
                                 f"{lim:g} (x ros.torque_scale)")
        except M.Rejected as e:
            self.rejects.reject(e.kind, e.detail)
            return
        self.commands += 1
        self._cmd_u = u
        self._cmd_wall = time.monotonic()
        self._cmd_seq += 1
        if self.mode == "lockstep" and self._waiting and self.state == "active":
            self._waiting = False
            self.lockstep_finish(self._cmd_u)

    # -- lockstep ------------------------------------------------------------------------------
    def lockstep_publish(self) -> None:
        s = self._sample = self.plant.sample()
        t_s = s.t * self.T
        self.pub_clock.publish(M.clock_msg(t_s, self._clock_msg))
        self._waiting = True
        self._published_seq = self._cmd_seq
        self._timeout_timer.reset()
        # The period's samples in time order: those inside it (read while advancing), then
        # those at its instant.
        for stamp_s, r in self._inside + self.read_at(s):
            self.publish_reading(r, stamp_s if self.drivers else t_s)
        self._inside = []
        self.publish_sample(s, None, t_s, True)

    def on_timeout(self) -> None:
        if not self._waiting or self.done:
            return
        self._waiting = False
        self.timeouts += 1
        self.rejects.logger.warning(f"no command within {self.p['ros.command_timeout']} s "
                                    f"at t={self._sample.t:g}: holding the last one "
                                    f"({self.timeouts} timeouts)")
        u = self.plant.u
        if (self._sample.t * self.T - self._last_cmd_plant_t) > self.p["ros.torque_zero_after"]:
            u = 0.0
            self.zeroed += 1
        self.lockstep_finish(u, timed_out=True)

    def lockstep_finish(self, u: float, timed_out: bool = False) -> None:
        s = self._sample
        if not timed_out:
            self._last_cmd_plant_t = s.t * self.T
        self.trace(s, u)
        if self.plant.fallen():
            self.fall(s)
            return
        if self.periods >= 0 and self.plant.periods >= self.periods:
            self.finish_run()
            return
        self._inside = self.advance_reading(u, (self.plant.periods + 1) * self.p["dt"])
        self.lockstep_publish()

    # -- realtime ------------------------------------------------------------------------------
    def realtime_loop(self) -> None:
        """Sample i is computed (state, readings) right after sample i-1 is advanced, so at its
        instant only the publish is left; before a period's first sample the last
        SPIN_BEFORE_PERIOD_S are spun rather than slept (a sleep here overshoots by 0.15 ms
        typically, 0.9 ms at p99), since that sample is the one the control loop answers."""
        dts = self.sample_s
        i = self._rt_i           # a resumed run goes on from its sample, stamped from now
        t0 = time.monotonic() - i * dts
        wall0 = time.time_ns() - int(round(i * dts * 1e9))
        seen = self._cmd_seq
        u_cmd = self._cmd_u
        zeroing = False
        period_had_cmd = True
        zero_after = self.p["ros.torque_zero_after"]
        if self._rt_next is None:
            s = self.plant.sample()
            self._rt_next = (s, self.read_at(s), [])   # inside: the drivers' samples of the step
        s, r, inside = self._rt_next
        wall0_s = wall0 * 1e-9
        while not self._stop.is_set():
            target = t0 + i * dts
            boundary = i % self.n_sub == 0
            lag = time.monotonic() - target
            if lag < 0:
                if boundary:
                    if lag < -SPIN_BEFORE_PERIOD_S:
                        time.sleep(-lag - SPIN_BEFORE_PERIOD_S)
                    while time.monotonic() < target:
                        pass
                else:
                    time.sleep(-lag)
                lag = 0.0
            stamp_ns = wall0 + int(round(i * dts * 1e9))
            if self.drivers:
                # A driver's sample is never skipped: it goes out late, with its own stamp.
                for stamp_s, rd in inside + r:
                    self.publish_reading(rd, wall0_s + stamp_s)
                self.publish_sample(s, None, stamp_ns * 1e-9, boundary)
            elif lag > dts and not boundary:
                # Late by more than a sample: integrate to catch up, publish only the period
                # samples (the control loop needs every one of those).
                self.skipped += 1
            else:
                self.publish_sample(s, r[0][1], stamp_ns * 1e-9, boundary)
            # A command that came during this publish still counts for the period before.
            if self._cmd_seq != seen:
                seen = self._cmd_seq
                period_had_cmd = True
                u_cmd = self._cmd_u
            if boundary and i > 0:
                if not period_had_cmd:
                    self.deadline_misses += 1
                period_had_cmd = False
            u = u_cmd
            if self._cmd_wall is not None and time.monotonic() - self._cmd_wall > zero_after:
                u = 0.0
                if not zeroing:
                    zeroing = True
                    self.zeroed += 1
                    self.get_logger().warning(f"no command for {zero_after} s: zero torque")
            else:
                zeroing = False
            if boundary:
                self.trace(s, u)
            if self.plant.fallen():
                self.fall(s)
                return
            if self.periods >= 0 and i >= self.periods * self.n_sub:
                self.finish_run()
                return
            inside = self.advance_reading(u, (i + 1) * self.plant.dt)
            i += 1
            s = self.plant.sample()
            r = self.read_at(s)
            self._rt_i, self._rt_next = i, (s, r, inside)

    # -- end of run ----------------------------------------------------------------------------
    def fall(self, s) -> None:
        self.fallen = True
        self.fall_at = {"t": s.t, "alpha": s.alpha, "fall_limit": self.p["fall_limit"]}
        self.get_logger().error(f"pendulum fell: |alpha| = {abs(s.alpha):.3g} rad > "
                                f"{self.p['fall_limit']} at t = {s.t:g}; ending the run")
        self.finish_run()

    def finish_run(self) -> None:
        self.finished_wall = time.monotonic()
        self.usage.stop()
        if self._end is not None:
            self._end.trigger()
        else:
            self.end_run()

    def end_run(self) -> None:
        """The run is over: deactivate (a manager sees it on transition_event and stops the
        observer and the PID before their watchdogs take the silence for a fault), then
        see the last messages delivered."""
        if self.state == "active":
            self.trigger_deactivate()
        self.publish_diagnostics()
        # The last samples and the final status (ERROR on a fall) must reach every reliable
        # reader before the process goes: a recorder that is behind could otherwise lose them
        # with the writer.
        from rclpy.duration import Duration
        end = time.monotonic() + 2.0
        for pub in (self.pub_true, self.pub_imu, self.pub_wheel, self.pub_clock, self.pub_diag):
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
        if self._trace:
            self._trace.close()
            self._trace = None

    def exit_code(self) -> int:
        return 1 if self.fallen or getattr(self, "startup_failed", False) else 0

    # -- reporting -----------------------------------------------------------------------------
    def stats(self) -> dict:
        if self.plant is None:      # never configured
            return {"mode": self.mode, "started": False, "fallen": False, "fall": None,
                    "rejected_by_kind": {}, "final": {}}
        y = self.plant.y
        wall = ((self.finished_wall or time.monotonic()) - self.started_wall
                if self.started_wall else 0.0)
        periods = self.plant.periods // self.n_sub
        out = {"mode": self.mode, "periods": periods, "t": self.plant.t, "wall_s": wall,
               "samples": self.samples, "skipped_samples": self.skipped,
               "sensor_rate_hz": self.samples / wall if wall > 0 else 0.0,
               "periods_per_s": periods / wall if wall > 0 else 0.0,
               "commands": self.commands, "deadline_misses": self.deadline_misses,
               "timeouts": self.timeouts, "zeroed": self.zeroed,
               "rejected": self.rejects.total, "rejected_by_kind": dict(self.rejects.counts),
               "fallen": self.fallen, "fall": self.fall_at,
               "started": self.started_wall is not None, "paused_s": self.paused_s,
               "final": {"A": y[0], "alpha": y[1], "alpha_dot": y[2], "beta": y[3],
                         "beta_dot": y[4], "contact": self.plant.mode}}
        return out

    def summary(self) -> dict:
        level, message, values = self.guard.status()
        return {**self.stats(), "command_level": level, "command_status": message,
                "command": values}

    def publish_diagnostics(self) -> None:
        st = self.stats()
        if self.plant is None:
            level, msg = M.OK, "not configured"
        elif st["fallen"]:
            level = M.ERROR
            msg = (f"fallen: |alpha| = {abs(st['fall']['alpha']):.3g} rad > fall_limit "
                   f"{st['fall']['fall_limit']} at t = {st['fall']['t']:g}")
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
        flat = {k: v for k, v in st.items() if k not in ("final", "rejected_by_kind", "fall")}
        flat.update({f"final.{k}": v for k, v in st["final"].items()})
        flat.update({f"rejected.{k}": v for k, v in st["rejected_by_kind"].items()})
        if st["fall"]:
            flat.update({f"fall.{k}": v for k, v in st["fall"].items()})
        try:
            self.pub_diag.publish(M.diagnostics_msg(time.time(), "wip_plant: loop", level, msg,
                                                    flat))
        except Exception:  # the context may already be shut down at the very end
            pass


def main(argv=None) -> int:
    return run(PlantNode, "wip-plant", argv)


if __name__ == "__main__":
    raise SystemExit(main())
