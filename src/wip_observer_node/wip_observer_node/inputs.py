"""The observer's subscriptions while active, and in realtime its timers in phase.

The sensor topics (or the true state) and the command; the timers keep the control instants'
phase.
The plant starts once its sensor topics are matched. Subscribing to them only after the
estimate reaches a reader (the PID) and, for a filter that takes the command, the PID's command
reaches us, means the plant cannot start while a link of the loop is still unmatched.
Realtime on the wall clock the sensor topics and the command are read per control period
(wip_ros.sensor_queues, wip_observer_node.reader), each message at its DDS reception stamp;
lockstep waits on each message and sim time has no arrival stamps, so there each message is a
callback.
"""
from __future__ import annotations

from functools import partial

from geometry_msgs.msg import AccelWithCovarianceStamped
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import Float64MultiArray

from wip_ros.period_read import MARGIN_NS, PeriodRead
from wip_ros import contract
from wip_ros import rcl_raw
from wip_ros.matching import graph_counts, unmatched
from wip_ros.sensor_queues import SensorQueues

from .reader import PeriodReader

INPUTS = {"imu": (Imu, contract.IMU), "accel": (Imu, contract.ACCEL),
          "paper_accel": (AccelWithCovarianceStamped, contract.PAPER_ACCEL),
          "wheel": (JointState, contract.WHEEL)}


def read_per_period(node) -> bool:
    """Return whether node reads its sensor topics per control period (ros.sensor_read).

    Realtime on the wall clock only, and only where rclpy lets a subscription be read outside
    the executor (wip_ros.rcl_raw); where it does not, each message is taken as it arrives,
    and the log says so.
    """
    asked = (node.cfg.ros.sensor_read == "period" and node.mode == "realtime"
             and not node.get_parameter("use_sim_time").value)
    if asked and not rcl_raw.available():
        node.get_logger().warning(
            "ros.sensor_read 'period' needs a subscription read outside the executor, which "
            "this rclpy does not offer (wip_ros.rcl_raw): each sensor message is taken as it "
            "arrives")
        return False
    return asked


class ObserverInputs:
    """Made at activation, destroyed at deactivation; node is the ObserverNode."""

    def __init__(self, node, bridge, phased, clock):
        self.node, self.bridge, self.phased, self.clock = node, bridge, phased, clock
        cfg = node.cfg
        self.subs, self.sub_cmd, self.command_queue = [], None, None
        self.queues = self.period_read = self.reader = self._poll = None
        self.phased_on = False      # the realtime timers keep the control instants' phase
        self.built_by_rclpy = 0     # by the period read's queues once destroyed (fallbacks)
        if bridge.takes_command:
            q = contract.command_sub_qos(node.mode, bool(cfg.ros.controller))
            if node.reads_per_period:
                # Read with the sensors, in order of arrival at its DDS reception stamp: the
                # filter switches the torque in after the first sample to arrive after it
                # (estimation.fusion), and a callback runs later than that on a busy machine.
                self.command_queue = SensorQueues(
                    node, {"command": (Float64MultiArray, contract.COMMAND)}, q,
                    cfg.ros.sensor_queue_depth)
            else:
                self.sub_cmd = node.create_subscription(Float64MultiArray, contract.COMMAND,
                                                        node.on_command, q)
        self._gate = node.create_timer(0.05, self.subscribe_when_matched, clock=clock)

    def subscribe_when_matched(self) -> None:
        node = self.node
        if node.pub_est.get_subscription_count() < 1 + node.cfg.ros.recorders:
            return
        if node.mode == "lockstep" and unmatched(
                graph_counts(node, (node.pub_est, node.pub_cov))):
            return
        if self.sub_cmd is not None and self.sub_cmd.get_publisher_count() < 1:
            return
        if self.command_queue is not None and self.command_queue.publishers() < 1:
            return
        self._gate.cancel()
        self.subscribe(contract.sub_qos(node.mode))

    def subscribe(self, sq) -> None:
        node, sub = self.node, self.node.create_subscription
        if self.bridge.uses_true_state:
            # The exact seam does not read the sensors: not subscribing saves a lockstep period
            # two callbacks.
            self.subs = [sub(JointState, contract.TRUE_STATE, node.on_true, sq)]
            return
        roles = ["imu", "accel", "wheel"]
        if node.cfg.sensors.accel_definition == "paper":
            roles.append("paper_accel")
        if not node.reads_per_period:
            self.subs = [sub(INPUTS[r][0], INPUTS[r][1], partial(node.on_message, r), sq)
                         for r in roles]
            return
        r = node.cfg.ros
        self.queues = SensorQueues(node, {role: INPUTS[role] for role in roles}, sq,
                                   r.sensor_queue_depth)
        self.period_read = PeriodRead(self.bridge.period_ns,
                                      int(round(node.cfg.observer.fusion.max_wait * 1e9)),
                                      r.sensor_queue_depth)
        self.reader = PeriodReader(self.bridge, self.period_read, self.queues, self.command_queue,
                                   node.take_sensor, node.take_command, node.estimate_due,
                                   node.now_ns, node.rejects, node.names)
        # Unphased until the first message anchors the control instants (start_control_timer).
        self._poll = node.create_timer(self.bridge.period_ns * 1e-9, self.poll, clock=self.clock)

    def poll(self) -> None:
        if self.reader is None:
            return          # a timer that fired as the node was deactivated
        self.reader.read_sensors()
        self.anchored()

    def anchored(self) -> None:
        """Start the realtime timers once the first message anchors the control instants.

        Read per period: the reader's (PeriodReader.phases). Otherwise a check max_wait after
        each instant, so that an instant whose topics are late is still estimated
        (ControlClock.due).
        """
        b, node = self.bridge, self.node
        if self.phased_on or b.first_ns is None or node.mode != "realtime":
            return
        self.phased_on = True
        if self._poll is not None:
            node.destroy_timer(self._poll)
            self._poll = None
        if self.reader is not None:
            for at_ns, callback in self.reader.phases():
                self.phased.add(at_ns, callback)
        else:
            wait = int(node.cfg.observer.fusion.max_wait * 1e9) + MARGIN_NS
            self.phased.add(b.first_ns + wait, lambda: node.estimate_due(node.now_ns()))

    def read_counts(self) -> dict:
        """Return the period read's counts for the summary; none when read per message."""
        if self.period_read is None:
            return {}
        names = {**self.node.names, "command": contract.COMMAND}
        built = self.queues.fallbacks if self.queues is not None else self.built_by_rclpy
        return {**self.period_read.diagnostics(names), "sensor_messages_built_by_rclpy": built,
                "read_timer_rephased": self.phased.rephased}

    def destroy(self) -> None:
        """Destroy every subscription and timer (the counts stay)."""
        node = self.node
        for t in (self._gate, self._poll):
            if t is not None:
                node.destroy_timer(t)
        self.phased.destroy()
        if self.reader is not None:
            self.reader.stop()
        for sub in self.subs + ([self.sub_cmd] if self.sub_cmd is not None else []):
            node.destroy_subscription(sub)
        if self.queues is not None:
            self.built_by_rclpy = self.queues.fallbacks
            self.queues.destroy()
        if self.command_queue is not None:
            self.command_queue.destroy()
        self.subs, self.sub_cmd, self.queues, self.command_queue = [], None, None, None
        self.reader = self._gate = self._poll = None
