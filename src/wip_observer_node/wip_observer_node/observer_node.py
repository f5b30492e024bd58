"""wip-observer: the sensor topics -> one state estimate per control period.

A thin wrapper around wip_core: the fusion front end, the observer of observer.method.

Inputs (REP 145: a field whose covariance[0] is -1 is not measured on that topic; each
quantity is taken from whichever topic measures it, so a combined IMU and separate drivers
both work with no parameter change): wip/imu and wip/accel (sensor_msgs/Imu: the gyro and/or
the specific force), wip/paper_accel (the paper's accelerometer, used when
sensors.accel_definition is 'paper'), wip/wheel/joint_states (counted angle, rate if given).
Each message is fused at its own stamp (core_bridge, wip_core.fusion). 'exact' reads
wip/true_state instead. In realtime on the wall clock the sensor topics are read once per
control period, from shortly before each instant until it is estimated (ros.sensor_read
'period': wip_ros.sensor_queues on the schedule of wip_core.period_read), each message at its
DDS reception stamp; else the executor hands each message over as it arrives.

Rejected (counted per kind, logged at a throttled rate, never passed on): NaN/Inf, values
beyond the sensor range (ros.max_*), stamps later than now + ros.future_tolerance, a wrong
frame_id or wheel joint name, JointState arrays of mismatched length; the front end adds
out-of-order and late stamps per topic; the period read adds messages neither rosbags nor
rclpy can build (malformed) and full queues. Injected loss (ros.sensor_drop_rate): core_bridge.

Managed (wip_ros.managed): inactive, it reads nothing and publishes no estimate, and its status
is the one it had when deactivated; each activation after the first starts a fresh estimator
(the one it had has missed the motion meanwhile).
"""
from __future__ import annotations

import math
import time
from functools import partial

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import AccelWithCovarianceStamped
from rclpy.clock import Clock, ClockType
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import Float64MultiArray

from wip_core.estimation import Why
from wip_core.period_read import MARGIN_NS, PeriodRead
from wip_core.precompile import warm
from wip_core.wire import check_stamp, other_clock, saturated_channels
from wip_ros import contract
from wip_ros import convert
from wip_ros.managed import ManagedNode
from wip_ros.matching import graph_counts, unmatched
from wip_ros import ros_params
from wip_ros.node_params import declare
from wip_ros.phase_keeper import PhaseKeeper
from wip_ros.runtime import Throttled, Usage, run, wall_or_node_clock_ns
from wip_ros.sensor_queues import SensorQueues

from . import core_bridge
from .status import ObserverStatus

INPUTS = {"imu": (Imu, contract.IMU), "accel": (Imu, contract.ACCEL),
          "paper_accel": (AccelWithCovarianceStamped, contract.PAPER_ACCEL),
          "wheel": (JointState, contract.WHEEL)}
STATUS_PERIOD_S = 0.1     # how often the diagnostics level is checked (published on a change)
# The read per period sleeps until this long before the instant (time.sleep overshoots by
# 0.15 ms typically, 0.9 ms at p99 here), and its timer is made again in phase when late by
# more than REPHASE_NS at every call of a window (half of what the sleep leaves it).
WAKE_EARLY_NS = 1_000_000
REPHASE_NS = 800_000


class ObserverNode(ManagedNode):
    role = "observer"
    ends_itself = False         # only a signal or shutdown ends it (wip_ros.runtime.spin)

    def __init__(self):
        super().__init__("wip_observer")
        p = self.p = declare(self, self.role)
        cfg = self.cfg = ros_params.typed(p)
        self.mode = cfg.ros.mode
        self.names = {r: self.resolve_topic_name(t) for r, (_, t) in INPUTS.items()}
        self.bridge = core_bridge.make_bridge(p, self.names)
        self.future_ns = int(round(cfg.ros.future_tolerance * 1e9))
        # The parameters are read-only: the limits each message is checked against, read once.
        r = cfg.ros
        self._imu_limits = (r.imu_frame, r.max_rate, r.max_accel)
        self._wheel_limits = (r.wheel_joint, r.max_wheel_velocity)
        self.rejects = Throttled(self.get_logger())
        self.usage = Usage()
        self._now_ns = wall_or_node_clock_ns(self)
        self._est_msg = JointState()
        self.updates = 0
        self.invalid = 0
        self.unestimated = 0        # realtime control instants with no estimate (starved)
        self._warned_clock = set()  # topics said to be stamped on another clock (wire.other_clock)
        self.slip_now = False       # the newest estimate says the encoder is slipping
        self.status = ObserverStatus()
        self.pub_est = self.pub_cov = self.sub_cmd = self._gate = None
        self._phase_timers = []           # realtime: the timers in the control instants' phase
        self.rephased = 0                 # phase timers made again in phase (PhaseKeeper)
        self._subs = []
        # Realtime on the wall clock, the sensor topics are read per control period
        # (ros.sensor_read); lockstep waits on each message, and sim time has no arrival stamps.
        self.reads_per_period = (cfg.ros.sensor_read == "period" and self.mode == "realtime"
                                 and not self.get_parameter("use_sim_time").value)
        self.queues = self.period_read = None
        self.command_queue = None   # read per period: the command, taken with its reception stamp
        self._phased = False        # the realtime timer keeps the control instants' phase
        self._built_by_rclpy = 0     # the last period read's (SensorQueues.fallbacks)
        self._parse = {"imu": self._parse_imu, "accel": self._parse_imu,
                       "paper_accel": self._parse_paper_accel, "wheel": self._parse_wheel}
        self.pub_diag = self.create_publisher(DiagnosticArray, contract.DIAGNOSTICS, 10)
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(cfg.ros.diagnostics_period, self.publish_diagnostics,
                          clock=self._steady)
        self.create_timer(STATUS_PERIOD_S, self.check_level, clock=self._steady)
        self.get_logger().info(f"observer: {self.bridge.describe()}")

    def configure(self) -> None:
        warm(self.p, " for the observer", self.get_logger().info)
        q = contract.pub_qos(self.mode)
        self.pub_est = self.create_lifecycle_publisher(JointState, contract.ESTIMATE, q)
        self.pub_cov = self.create_lifecycle_publisher(
            Float64MultiArray, contract.ESTIMATE_COVARIANCE, q)

    def activate(self) -> None:
        if self.activations > 1:
            self.bridge = core_bridge.make_bridge(self.p, self.names)
        self.status.activated()
        if self.bridge.takes_command:
            q = contract.command_sub_qos(self.mode, bool(self.cfg.ros.controller))
            if self.reads_per_period:
                # Read with the sensors, in order of arrival at its DDS reception stamp: the
                # filter switches the torque in after the first sample to arrive after it
                # (wip_core.fusion), and a callback runs later than that on a busy machine.
                self.command_queue = SensorQueues(
                    self, {"command": (Float64MultiArray, contract.COMMAND)}, q,
                    self.cfg.ros.sensor_queue_depth)
            else:
                self.sub_cmd = self.create_subscription(Float64MultiArray, contract.COMMAND,
                                                        self.on_command, q)
        # The plant starts once its sensor topics are matched. Subscribing to them only after
        # the estimate reaches a reader (the PID) and, for the UKF, the PID's command reaches
        # us, means the plant cannot start while a link of the loop is still unmatched.
        self._gate = self.create_timer(0.05, self.subscribe_when_matched, clock=self._steady)

    def deactivate(self) -> None:
        self.status.deactivated(self.status_now())
        for t in [self._gate, *self._phase_timers]:
            if t is not None:
                self.destroy_timer(t)
        for sub in self._subs + ([self.sub_cmd] if self.sub_cmd is not None else []):
            self.destroy_subscription(sub)
        if self.queues is not None:
            self._built_by_rclpy = self.queues.fallbacks
            self.queues.destroy()
        if self.command_queue is not None:
            self.command_queue.destroy()
        self._gate = self.sub_cmd = self.queues = self.command_queue = None
        self._phase_timers = []
        self._phased = False
        self._subs = []

    def cleanup(self) -> None:
        for pub in (self.pub_est, self.pub_cov):
            self.destroy_lifecycle_publisher(pub)
        self.pub_est = self.pub_cov = None

    def subscribe_inputs(self, sq) -> None:
        sub = self.create_subscription
        if self.bridge.uses_true_state:
            # The exact seam does not read the sensors: not subscribing saves a lockstep period
            # two callbacks.
            self._subs = [sub(JointState, contract.TRUE_STATE, self.on_true, sq)]
            return
        roles = ["imu", "accel", "wheel"]
        if self.cfg.sensors.accel_definition == "paper":
            roles.append("paper_accel")
        if not self.reads_per_period:
            self._subs = [sub(INPUTS[r][0], INPUTS[r][1], partial(self.on_message, r), sq)
                          for r in roles]
            return
        r = self.cfg.ros
        self.queues = SensorQueues(self, {role: INPUTS[role] for role in roles}, sq,
                                   r.sensor_queue_depth)
        self.period_read = PeriodRead(self.bridge.period_ns,
                                      int(round(self.cfg.observer.fusion.max_wait * 1e9)),
                                      r.sensor_queue_depth)
        # Unphased until the first message anchors the control instants (start_control_timer).
        poll = self.create_timer(self.bridge.period_ns * 1e-9, self.read_sensors,
                                 clock=self._steady)
        self._phase_timers = [poll]

    def subscribe_when_matched(self) -> None:
        if self.pub_est.get_subscription_count() < 1 + self.cfg.ros.recorders:
            return
        if self.mode == "lockstep" and unmatched(
                graph_counts(self, (self.pub_est, self.pub_cov))):
            return
        if self.sub_cmd is not None and self.sub_cmd.get_publisher_count() < 1:
            return
        if self.command_queue is not None and self.command_queue.publishers() < 1:
            return
        self._gate.cancel()
        self.subscribe_inputs(contract.sub_qos(self.mode))

    # -- sensor messages ---------------------------------------------------------------------
    # take_sensor() runs per message at the sensor rate (a few kHz in all): the values go to the
    # bridge as they are, without an intermediate dict or closure.
    def on_message(self, role: str, msg) -> None:
        now = self._now_ns()
        self.take_sensor(role, msg, now)
        self.estimate_due(now)

    def read_sensors(self) -> None:
        """Read the queued sensor messages at a control instant, then wait for its own.

        wip_core.period_read says how long; each message is handled at its arrival time.
        """
        b, q, pr = self.bridge, self.queues, self.period_read
        if q is None:
            return          # a timer that fired as the node was deactivated
        while True:
            self.read_queued()
            now = self._now_ns()
            self.estimate_due(now)
            wait = pr.wait_ns(b.next_instant_ns(), now)
            if not wait:
                break
            q.wait(wait)
        if not self._phased and b.first_ns is not None:
            self.start_control_timer()

    def read_ahead(self) -> bool:
        """Read and fuse the backlog without waiting; False if the node was deactivated.

        Mid-period for a Kalman filter, and first thing at the pre-read (read_period).
        """
        if self.queues is None:
            return False
        self.read_queued()
        now = self._now_ns()
        self.estimate_due(now)
        self.bridge.fuse_ready(now)
        return True

    def read_period(self) -> None:
        """Read and fuse the backlog pre_read_ns before a control instant, then the instant's.

        Between the two it sleeps until WAKE_EARLY_NS before the instant: one timer per period,
        whose call may be late by up to pre_read_ns - WAKE_EARLY_NS at no cost to the latency.
        """
        if not self.read_ahead():
            return
        rest = self.bridge.next_instant_ns() - WAKE_EARLY_NS - self._now_ns()
        if 0 < rest <= self.period_read.pre_read_ns:
            time.sleep(rest * 1e-9)
        self.read_sensors()

    def read_queued(self) -> None:
        b, pr, take = self.bridge, self.period_read, self.take_sensor
        batches = self.queues.take()
        if self.command_queue is not None:
            batches.update(self.command_queue.take())
        for now, role, msg in pr.merged(batches):
            if role == "command":
                self.take_command(msg, now)
                continue
            take(role, msg, now)
            if now >= b.due_from_ns:
                self.estimate_due(now)
        for role in pr.last_full:
            self.rejects.reject("sensor_queue_full", f"{self.names.get(role, contract.COMMAND)}: "
                                f"{pr.depth} messages in one read, older ones may be lost "
                                "(ros.sensor_queue_depth)")

    def take_sensor(self, role: str, msg, now: int) -> None:
        """Take one sensor message of role that arrived at now (ns)."""
        self.usage.active()
        try:
            if isinstance(msg, Exception):        # SensorQueues could not build it
                raise convert.Rejected("malformed", f"{self.names[role]}: {msg!r}")
            gyro, accel, angle, rate, saturated, effort = self._parse[role](msg)
            ns = convert.stamp_ns(msg.header.stamp)
            check_stamp(ns, now, self.future_ns, role)
            if self.mode == "realtime" and role not in self._warned_clock:
                why = other_clock(ns, now, self.names[role])
                if why:
                    self._warned_clock.add(role)
                    self.get_logger().error(why)
        except convert.Rejected as e:
            self.rejects.reject(e.kind, e.detail)
            self.bridge.refused(role, now)
            return
        b = self.bridge
        if b.drop(role):
            b.refused(role, now)
            return
        why = b.sensor(role, ns, now, gyro, accel, angle, rate, saturated, effort)
        # A late message is normal on a robot (counted per topic by the front end); a stamp
        # going back is not.
        if why == "out_of_order":
            self.rejects.reject(why, f"{b.topics[role]} stamp {ns * 1e-9:.9f} s")

    def _parse_imu(self, msg) -> tuple:
        frame, max_rate, max_accel = self._imu_limits
        gyro, accel = convert.parse_imu(msg, frame, max_rate, max_accel)
        return (gyro, accel, None, math.nan, saturated_channels(gyro, accel, max_rate, max_accel),
                math.nan)

    def _parse_paper_accel(self, msg) -> tuple:
        accel = convert.parse_paper_accel(msg, self._imu_limits[2])
        return None, accel, None, math.nan, (), math.nan

    def _parse_wheel(self, msg) -> tuple:
        angle, rate, effort = convert.parse_wheel(msg, *self._wheel_limits)
        return None, None, angle, rate, (), effort

    def on_command(self, msg: Float64MultiArray) -> None:
        try:
            u = self.bridge.units.torque_from_si(convert.parse_command(msg))
        except convert.Rejected as e:
            self.rejects.reject(e.kind, e.detail)
            return
        now = self._now_ns()
        if self.queues is not None:
            self.read_queued()      # what arrived before the command is taken before it
        self.bridge.command(u, now)
        self.estimate_due(now)

    def take_command(self, msg, now: int) -> None:
        """Take a command read with the sensors, at its reception stamp now (ns)."""
        try:
            u = self.bridge.units.torque_from_si(convert.parse_command(msg))
        except convert.Rejected as e:
            self.rejects.reject(e.kind, e.detail)
            return
        self.bridge.command(u, now)

    # -- one estimate per control instant ------------------------------------------------------
    def estimate_due(self, now: int) -> None:
        for t in self.bridge.due(now, self._now_ns()):
            try:
                est = self.bridge.estimate(t)
            except (ValueError, ArithmeticError) as e:   # the core refused this instant
                self.rejects.reject("observer_error", repr(e))
                self.unestimated += 1
                continue
            if self.mode == "realtime" and est.status is Why.STALE:
                # No estimate could be made: none goes out, so the PID's watchdog zeroes the
                # torque (an invalid estimate would make it hold the last one). Lockstep
                # publishes it: the loop waits for every period's command.
                self.unestimated += 1
                continue
            self.publish(self.bridge.stamp_ns(t), est)
        if not self._phased and self.queues is None and self.mode == "realtime" and \
                self.bridge.first_ns is not None:
            self.start_control_timer()

    def start_control_timer(self) -> None:
        """Start the realtime timers: once per period each, in the control instants' phase.

        Read per period: read_period, period_read.pre_read_ns before each instant, and for a
        Kalman filter read_ahead half a period before.
        Otherwise a check max_wait after each instant. So an instant whose topics are late is
        still estimated (ControlClock.due).
        """
        b = self.bridge
        self._phased = True
        for t in self._phase_timers:
            self.destroy_timer(t)
        self._phase_timers = []
        if self.queues is not None:
            self._phased_timer(b.first_ns - self.period_read.pre_read_ns, self.read_period)
            if b.fuses_ahead:
                # A Kalman filter's work grows with the samples: half of it mid-period.
                self._phased_timer(b.first_ns - b.period_ns // 2, self.read_ahead)
        else:
            def check():
                self.estimate_due(self._now_ns())
            wait = int(self.cfg.observer.fusion.max_wait * 1e9) + MARGIN_NS
            self._phased_timer(b.first_ns + wait, check)

    def _phased_timer(self, at_ns: int, callback) -> None:
        """Call callback once per control period from the next at_ns + k period on.

        A one-shot timer finds the phase and makes the periodic one at its call; a periodic
        timer late at every call of a window (PhaseKeeper) is made again that way. The delay
        is taken from the time now, not from a caller's.
        """
        keeper = PhaseKeeper(at_ns, self.bridge.period_ns, REPHASE_NS)
        period_s, steady = self.bridge.period_ns * 1e-9, self._steady
        i = len(self._phase_timers)
        self._phase_timers.append(None)

        def arm():
            delay = keeper.delay_ns(self._now_ns())
            self._phase_timers[i] = self.create_timer(delay * 1e-9, once, clock=steady)

        def once():
            self.destroy_timer(self._phase_timers[i])
            self._phase_timers[i] = self.create_timer(period_s, periodic, clock=steady)
            callback()

        def periodic():
            if keeper.called(self._now_ns()):
                self.rephased += 1
                self.destroy_timer(self._phase_timers[i])
                arm()
            callback()

        arm()

    def on_true(self, msg: JointState) -> None:
        self.usage.active()
        try:
            ns = convert.stamp_ns(msg.header.stamp)
            values = convert.parse_named(msg)
            est = self.bridge.update_true(values)
        except convert.Rejected as e:
            self.rejects.reject(e.kind, e.detail)
            return
        self.publish(ns, est)

    def publish(self, ns: int, est) -> None:
        self.updates += 1
        if not est.valid:
            self.invalid += 1
            self.rejects.reject("invalid_estimate", est.reason or "invalid")
        self.slip_now = est.slip
        self.pub_est.publish(convert.named_msg(ns, convert.estimate_values(est), self._est_msg))
        cov = est.covariance
        if cov is not None and self.pub_cov.get_subscription_count():
            names = self.bridge.state_names(len(cov))
            msg = convert.covariance_msg(names, cov)
            if all(map(math.isfinite, msg.data)):
                self.pub_cov.publish(msg)

    # -- reporting ---------------------------------------------------------------------------
    def summary(self) -> dict:
        out = {"updates": self.updates, "invalid_estimates": self.invalid,
               "instants_without_estimate": self.unestimated,
               "rejected": self.rejects.total, "rejected_by_kind": dict(self.rejects.counts),
               "dropped": {self.bridge.topics[k]: v for k, v in self.bridge.dropped.items()
                           if v},
               "method": self.bridge.describe(), "slip_flagged_now": int(self.slip_now),
               "sensor_read": "period" if self.reads_per_period else "message",
               **self.bridge.slip_diagnostics()}
        if self.period_read is not None:
            out.update(self.period_read.diagnostics({**self.names, "command": contract.COMMAND}))
            out["sensor_messages_built_by_rclpy"] = (self.queues.fallbacks if self.queues
                                                     else self._built_by_rclpy)
            out["read_timer_rephased"] = self.rephased
        status = self.status.front_end(self.status_now)
        if status is not None:
            level, message, values = status
            out.update({"level": level, "status": message, "fusion": values})
        return out

    def status_now(self):
        """Return the front end's (level, message, values) when active; None for the exact seam."""
        if self.bridge.fe is None:
            return None
        return self.bridge.status(self._now_ns())

    def diagnostics(self):
        """Return (level, message, values) by the status rules (status.ObserverStatus)."""
        st = self.summary()
        level, message = self.status.judge(st, self.state, self.slip_now)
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

    def finish(self) -> None:
        pass

    def exit_code(self) -> int:
        return 0


def main(argv=None) -> int:
    return run(ObserverNode, "wip-observer", argv)


if __name__ == "__main__":
    raise SystemExit(main())
