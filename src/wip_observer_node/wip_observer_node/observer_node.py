"""wip-observer: pairs IMU and encoder readings by stamp, rejects bad ones, runs the core
observer once per control period and publishes the estimate (thin wrapper around wip_core).

Rejected (counted per kind, logged at a throttled rate, never passed on): NaN/Inf, values
beyond the sensor range (ros.max_*), stamps out of order or later than now +
ros.future_tolerance, a wrong IMU frame_id or wheel joint name, JointState arrays of
mismatched length. The estimator is wip_core.simulate.make_observer (observer.method);
'exact' reads /wip/true_state (the noise-free seam). An estimator that forecasts with the
commanded torque (the UKF) also gets the command topic; in lockstep a period's reading then
waits for the previous period's command, as in the headless loop.

Injected loss (ros.sensor_drop_rate, docs/reliability.md): each arriving, valid IMU and
encoder message is dropped with that probability (numpy PCG64 seeded by (seed, topic), so a
lockstep run is reproducible). A dropped message still marks its stamp: in lockstep a period
whose reading is incomplete goes to the estimator as a reading without values, on which the
UKF forecasts and the inversion holds (valid = 0: the PID holds its command); in realtime the
next complete sample of the period is used.
"""
from __future__ import annotations

import math
import time

import numpy as np

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import Float64MultiArray

from wip_ros import contract as C
from wip_ros import convert as M
from wip_ros.node_params import declare_all
from wip_ros.runtime import Throttled, Usage, run, wall_or_node_clock_ns

from . import core_bridge as B


class ObserverNode(Node):
    role = "observer"     # its place in the loop (wip_ros.scheduling.CHAIN_RANK)

    def __init__(self):
        super().__init__("wip_observer")
        p = self.p = declare_all(self)
        self.mode = p["ros.mode"]
        self.done = False
        self.bridge = B.make_bridge(p)
        self.T = self.bridge.units.T
        self.period_ns = int(round(p["dt"] * self.T * 1e9))
        self.tol_ns = int(round(p["ros.pairing_tolerance"] * 1e9))
        self.future_ns = int(round(p["ros.future_tolerance"] * 1e9))
        self.rejects = Throttled(self.get_logger())
        self.usage = Usage()
        self._now_ns = wall_or_node_clock_ns(self)
        self._est_msg = JointState()
        self.updates = 0
        self.invalid = 0
        self.slip_now = False       # the newest estimate says the encoder is slipping
        self.paired = 0
        self.unpaired = 0
        self._imu = None     # (stamp_ns, gyro, accel)
        self._wheel = None   # (stamp_ns, angle, velocity)
        self._last_ns = {"imu": -1, "wheel": -1, "true": -1}
        self._next_update_ns = None
        self.drop_rate = p["ros.sensor_drop_rate"]
        # One stream per topic: the interleaving of IMU and encoder callbacks cannot change
        # which messages are dropped.
        self._drop_rng = {k: np.random.default_rng([p["seed"], 0x5EED, i])
                          for i, k in enumerate(("imu", "wheel"))}
        self.dropped = {"imu": 0, "wheel": 0}
        self.missing = 0       # periods whose reading was incomplete (dropped or rejected)
        self.forecasts = 0     # of those, estimates the method still gave as valid (UKF)

        sq = C.sub_qos(self.mode)
        self.pub_est = self.create_publisher(JointState, C.ESTIMATE, C.pub_qos(self.mode))
        self.pub_cov = self.create_publisher(Float64MultiArray, C.ESTIMATE_COVARIANCE,
                                             C.pub_qos(self.mode))
        self.pub_diag = self.create_publisher(DiagnosticArray, C.DIAGNOSTICS, 10)
        self.commands = 0
        self._pending = None
        self.sub_cmd = None
        if self.bridge.command is not None:
            self.sub_cmd = self.create_subscription(Float64MultiArray, C.COMMAND,
                                                    self.on_command, sq)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        # The plant starts once its sensor topics are matched. Subscribing to them only after
        # the estimate reaches a reader (the PID) and, for the UKF, the PID's command reaches
        # us, means the plant cannot start while a link of the loop is still unmatched: in
        # lockstep a lost first estimate held the loop until the PID's watchdog (six command
        # timeouts, then a fall), in realtime the uncontrolled pendulum fell in 0.6 s (CI).
        self._gate = self.create_timer(0.05, self.subscribe_when_matched, clock=steady)
        self.create_timer(p["ros.diagnostics_period"], self.publish_diagnostics, clock=steady)
        self.get_logger().info(f"observer: {self.bridge.describe()}")

    def subscribe_inputs(self, sq) -> None:
        if self.bridge.uses_true_state:
            # The exact seam does not read the sensors: not subscribing saves a lockstep period
            # two callbacks.
            self.create_subscription(JointState, C.TRUE_STATE, self.on_true, sq)
        else:
            self.create_subscription(Imu, C.IMU, self.on_imu, sq)
            self.create_subscription(JointState, C.WHEEL, self.on_wheel, sq)

    def subscribe_when_matched(self) -> None:
        if self.pub_est.get_subscription_count() < 1 + self.p["ros.recorders"]:
            return
        if self.sub_cmd is not None and self.sub_cmd.get_publisher_count() < 1:
            return
        self._gate.cancel()
        self.subscribe_inputs(C.sub_qos(self.mode))

    # -- checks common to every input --------------------------------------------------------
    def check_stamp(self, key: str, ns: int) -> None:
        if ns <= self._last_ns[key]:
            raise M.Rejected("out_of_order", f"{key} stamp {ns * 1e-9:.9f} s not after "
                             f"{self._last_ns[key] * 1e-9:.9f} s")
        now = self._now_ns()
        if ns > now + self.future_ns:
            raise M.Rejected("future_stamp", f"{key} stamp {ns * 1e-9:.6f} s is "
                             f"{(ns - now) * 1e-9:.3g} s in the future")

    def on_imu(self, msg: Imu) -> None:
        self.usage.active()
        self.take("imu", msg, lambda: M.parse_imu(msg, self.p["ros.imu_frame"],
                                                   self.p["ros.max_rate"],
                                                   self.p["ros.max_accel"]))

    def on_wheel(self, msg: JointState) -> None:
        self.take("wheel", msg, lambda: M.parse_wheel(msg, self.p["ros.wheel_joint"],
                                                      self.p["ros.max_wheel_velocity"]))

    def take(self, key: str, msg, parse) -> None:
        """Check the values, then the stamp. A message whose values are rejected (or that is
        dropped) but whose stamp is good still marks its sample, as a reading without values:
        in lockstep the period then gets a forecast or a held estimate instead of stalling the
        loop until the plant's command timeout."""
        ns = M.stamp_ns(msg.header.stamp)
        try:
            a, b = parse()
        except M.Rejected as e:
            self.rejects.reject(e.kind, e.detail)
            try:
                self.check_stamp(key, ns)
            except M.Rejected:
                return          # counted once, under the value's kind
            entry = (ns, None, None)
        else:
            try:
                self.check_stamp(key, ns)
            except M.Rejected as e:
                self.rejects.reject(e.kind, e.detail)
                return
            entry = (ns, a, b) if not self.drop(key) else (ns, None, None)
        self._last_ns[key] = ns
        if key == "imu":
            self._imu = entry
        else:
            self._wheel = entry
        self.try_pair()

    def drop(self, key: str) -> bool:
        if self.drop_rate <= 0.0 or self._drop_rng[key].random() >= self.drop_rate:
            return False
        self.dropped[key] += 1
        return True

    def try_pair(self) -> None:
        if self._imu is None or self._wheel is None:
            return
        d = self._imu[0] - self._wheel[0]
        if abs(d) > self.tol_ns:
            # Keep the newer one; the older can no longer find a partner.
            if d < 0:
                self._imu = None
            else:
                self._wheel = None
            self.unpaired += 1
            return
        imu, wheel = self._imu, self._wheel
        self._imu = self._wheel = None
        complete = imu[1] is not None and wheel[1] is not None
        if complete:
            self.paired += 1
        elif self.mode != "lockstep":
            return     # realtime: a later sample of this period will do
        ns = imu[0]
        if not self.due(ns):
            return
        if self.bridge.uses_true_state:
            return   # the exact seam updates on /wip/true_state
        if (self.bridge.command is not None and self.mode == "lockstep"
                and self.commands < self.updates):
            self._pending = (imu, wheel)   # the previous period's command comes first
            return
        self.update(imu, wheel)

    def on_command(self, msg: Float64MultiArray) -> None:
        try:
            u = self.bridge.units.torque_from_si(M.parse_command(msg))
        except M.Rejected as e:
            self.rejects.reject(e.kind, e.detail)
            return
        self.commands += 1
        self.bridge.command(u)
        if self._pending is not None and self.commands >= self.updates:
            imu, wheel = self._pending
            self._pending = None
            self.update(imu, wheel)

    def update(self, imu, wheel) -> None:
        ns = imu[0]
        if imu[1] is None or wheel[1] is None:
            self.missing += 1
            est = self.bridge.update_missing(ns, self.period_ns)
            if est is not None and est.valid:
                self.forecasts += 1
            self.publish(ns, est, counted=False)
            return
        try:
            est = self.bridge.update_sensors(ns, self.period_ns, imu[1], imu[2], wheel[1],
                                             wheel[2])
        except B.Rejected as e:
            self.rejects.reject(e.kind, e.detail)
            return
        except (ValueError, ArithmeticError) as e:  # the core refused this reading
            self.rejects.reject("observer_error", repr(e))
            return
        self.publish(ns, est)

    def due(self, ns: int) -> bool:
        """Once per control period: the first reading at or after the next period's stamp."""
        if self._next_update_ns is not None and ns < self._next_update_ns - self.tol_ns:
            return False
        nxt = (self._next_update_ns or ns) + self.period_ns
        # After a gap (or a restart) re-align on this reading rather than catch up.
        self._next_update_ns = nxt if nxt > ns else ns + self.period_ns
        return True

    def on_true(self, msg: JointState) -> None:
        self.usage.active()
        try:
            ns = M.stamp_ns(msg.header.stamp)
            values = M.parse_named(msg)
            self.check_stamp("true", ns)
            est = self.bridge.update_true(values)
        except (M.Rejected, B.Rejected) as e:
            self.rejects.reject(e.kind, e.detail)
            return
        self._last_ns["true"] = ns
        self.publish(ns, est)

    def publish(self, ns: int, est, counted: bool = True) -> None:
        """counted=False: a period without a reading (injected loss), counted as missing."""
        if est is None:
            return
        self.updates += 1
        if not est.valid and counted:
            self.invalid += 1
            self.rejects.reject("invalid_estimate", getattr(est, "reason", "") or "invalid")
        self.slip_now = bool(getattr(est, "slip", False))
        t_s = ns * 1e-9
        self.pub_est.publish(M.named_msg(t_s, M.estimate_values(est), self._est_msg))
        cov = getattr(est, "covariance", None)
        if cov is not None:
            names = self.bridge.state_names(len(cov))
            msg = M.covariance_msg(names, cov)
            if all(map(math.isfinite, msg.data)):
                self.pub_cov.publish(msg)

    # -- reporting ---------------------------------------------------------------------------
    def summary(self) -> dict:
        return {"updates": self.updates, "invalid_estimates": self.invalid,
                "paired": self.paired, "unpaired": self.unpaired,
                "rejected": self.rejects.total, "rejected_by_kind": dict(self.rejects.counts),
                "dropped_imu": self.dropped["imu"], "dropped_wheel": self.dropped["wheel"],
                "missing_readings": self.missing, "forecasts": self.forecasts,
                "method": self.bridge.describe(), "slip_flagged_now": int(self.slip_now),
                **self.bridge.slip_diagnostics()}

    def publish_diagnostics(self) -> None:
        st = self.summary()
        level = M.WARN if st["rejected"] or st["invalid_estimates"] or self.slip_now else M.OK
        flat = {k: v for k, v in st.items() if k != "rejected_by_kind"}
        flat.update({f"rejected.{k}": v for k, v in st["rejected_by_kind"].items()})
        self.pub_diag.publish(M.diagnostics_msg(time.time(), "wip_observer: estimate", level,
                                                f"{st['updates']} updates, "
                                                f"{st['rejected']} rejected", flat))

    def finish(self) -> None:
        pass

    def exit_code(self) -> int:
        return 0


def main(argv=None) -> int:
    return run(ObserverNode, "wip-observer", argv)


if __name__ == "__main__":
    raise SystemExit(main())
