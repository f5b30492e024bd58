"""Message values -> the core observer through the fusion front end. No ROS import.

The estimator is wip_core.estimation.make_observer(p), the seam the headless loop uses
(observer.method): 'exact' reads the true state, the others read the sensor topics through
wip_core.estimation.fusion.FusionFrontEnd, one estimate per control instant:

* lockstep: the instants are k dt of sim time, and instant k is estimated once every input
  topic has delivered its messages of periods 0..k (sensing.timing says how many; a dropped
  or refused message counts, so loss never stalls the loop) and, for a filter that forecasts
  with the command, once the command of instant k-1 came;
* realtime: wip_core.estimation.fusion.ControlClock, anchored on the first stamp.

Stamps (ns) become model time by whole control periods plus the remainder, so a stamp at a
control instant is k dt exactly, as in the headless loop.

Injected loss (ros.sensor_drop_rate, docs/reliability.md): each arriving, valid sensor message
is dropped with that probability, one numpy PCG64 stream per role seeded by (seed, role), so
the interleaving of the callbacks cannot change which are dropped and a lockstep run is
reproducible.
"""
from __future__ import annotations

import math
from math import isfinite

import numpy as np

from wip_core import params
from wip_ros import wire
from wip_ros.wire import Rejected
from wip_core.estimation import COVARIANCE_ORDER, make_observer
from wip_core.estimation.fusion import NAN2, TOL_S, ControlClock, FusionFrontEnd, Measurement
from wip_core.dynamics.model import TRUE_STATE_NAMES, TrueSample
from wip_core.sensing.timing import Schedule


class Bridge:
    def __init__(self, cfg: params.Config, topics: dict):
        """Set up the bridge from the node's parameters cfg and its input topics.

        topics: the node's input topic names by role ('imu', 'accel', 'paper_accel',
        'wheel'), as the front end reports them.
        """
        cfg = params.config(cfg)
        self.cfg = cfg
        self.units = wire.Units.from_params(cfg)
        self.obs = make_observer(cfg)
        self.uses_true_state = self.obs.needs_truth
        self.fe = None if self.uses_true_state else FusionFrontEnd(cfg, self.obs)
        self.takes_command = self.obs.takes_command
        self.dt = cfg.dt
        self.T = self.units.T
        self.period_ns = int(round(self.dt * self.T * 1e9))
        self.ns_per_unit = self.T * 1e9
        self.lockstep = cfg.ros.mode == "lockstep"
        self.first_ns = 0 if self.lockstep else None
        self.paper = cfg.sensors.accel_definition == "paper"
        self.topics = topics
        self.clock = ControlClock(self.dt, cfg.observer.fusion.max_wait / self.T)
        self.k = 0                          # lockstep: the next instant to estimate
        self.arrived = {r: 0 for r in topics}
        self.schedule = Schedule(cfg)
        self.expected = self._expected()
        self.commands = 0
        self.latest = 0.0                   # lockstep: the newest stamp, the front end's now
        self.drop_rate = cfg.ros.sensor_drop_rate
        self._drop_rng = {r: np.random.default_rng([cfg.seed, 0x5EED, i])
                          for i, r in enumerate(topics)}
        self.dropped = {r: 0 for r in topics}
        self._sa = None                     # units.accel_scales, once asked for
        self._now_ns, self._now = None, 0.0     # the newest now() conversion
        # realtime: before this arrival time (ns) no instant can be due (due() returns []).
        self.due_from_ns = 0

    def drop(self, role: str) -> bool:
        """Whether this message of role is lost (injected loss)."""
        if self.drop_rate <= 0.0 or self._drop_rng[role].random() >= self.drop_rate:
            return False
        self.dropped[role] += 1
        return True

    def describe(self) -> str:
        src = "the true state" if self.uses_true_state else "the sensor topics"
        return f"{self.cfg.observer.method} ({type(self.obs).__name__}) on {src}"

    def slip_diagnostics(self) -> dict:
        """Return the slip detector's counters (UKF/EKF), else nothing."""
        return self.obs.slip.diagnostics() if self.obs.slip is not None else {}

    @staticmethod
    def state_names(n: int) -> list:
        names = COVARIANCE_ORDER
        return list(names) if len(names) == n else [f"x{i}" for i in range(n)]

    # -- time -----------------------------------------------------------------------------------
    def model_time(self, ns: int) -> float:
        """Return the model time of stamp ns (the first stamp seen is 0 in realtime).

        Divided by the time unit itself, not by the period rounded to whole ns: that is
        0.21 ns short of the plant's, and after 4700 periods (106 s) the plant's sample at an
        instant would no longer be at it.
        """
        if self.first_ns is None:
            self.first_ns = ns
        return (ns - self.first_ns) / self.ns_per_unit

    def stamp_ns(self, t: float) -> int:
        """Return the ns stamp of model time t (a control instant: the plant's own rounding)."""
        return (self.first_ns or 0) + int(round(t * self.T * 1e9))

    def next_instant_ns(self) -> int | None:
        """Return the time (ns) of the next realtime control instant to estimate.

        On the stamps' clock as model_time reads it; None before the first message.
        """
        if self.first_ns is None:
            return None
        return self.first_ns + int(round(self.clock.k * self.dt * self.ns_per_unit))

    # -- inputs ---------------------------------------------------------------------------------
    def _expected(self) -> dict:
        """Return, for lockstep, role -> the sensor stream whose messages gate an instant.

        A combined IMU message is counted once, as the gyro's.
        """
        streams = {"imu": "gyro", "wheel": "encoder"}
        if self.paper:
            streams["paper_accel"] = "accel"
        elif not self.schedule.synchronous:
            streams["accel"] = "accel"
        return {role: stream for role, stream in streams.items() if role in self.topics}

    def sensor(self, role: str, ns: int, now_ns: int, gyro=None, accel=None, angle=None,
               rate=math.nan, saturated: tuple = (), effort=math.nan) -> str:
        """Take one sensor message's values; return '' or why it was not taken.

        The values are SI (None: not measured), with the channels at their full scale
        (wire.saturated_channels); effort: the wheel's torque up to the stamp (NaN: none).
        """
        self.arrived[role] += 1
        nan = math.nan
        u = self.units
        g = u.rate_from_si(gyro) if gyro is not None else nan
        acc = NAN2
        if accel is not None and (role == "paper_accel") == self.paper:
            sa = self._accel_scales()
            acc = (accel[0] / sa[0], accel[1] / sa[1])
        a = angle if angle is not None else nan
        m = Measurement(self.topics[role], self.model_time(ns), g, acc, a, u.rate_from_si(rate),
                        saturated, u.torque_from_si(effort))
        if self.lockstep:
            self.latest = max(self.latest, m.stamp)
        # Measurement.quantities() empty, without building its tuple (the front end does).
        if not (isfinite(g) or isfinite(a) or (isfinite(acc[0]) and isfinite(acc[1]))):
            self.fe.ignored(m.topic)
            return "not_used"
        return self.fe.add(m, self.now(now_ns))

    def _accel_scales(self) -> tuple:
        if self._sa is None:
            self._sa = self.units.accel_scales
        return self._sa

    def refused(self, role: str, now_ns: int) -> None:
        """Count a message refused for its values (or dropped): it arrived, it is not usable."""
        self.arrived[role] += 1
        self.fe.refused(self.topics[role], self.now(now_ns))

    def now(self, now_ns: int) -> float:
        """Return the front end's clock: sim time in lockstep (newest stamp), else the node's."""
        if self.lockstep:
            return self.latest
        if self.first_ns is None:
            return 0.0
        # A message's callback asks for its now twice (the front end, then the due instants);
        # first_ns never changes once set, so the last conversion stands.
        if now_ns != self._now_ns:
            self._now_ns, self._now = now_ns, self.model_time(now_ns)
        return self._now

    def command(self, u: float, now_ns: int) -> None:
        """Take the PID's torque, held from the instant it answers (lockstep) or from now."""
        self.commands += 1
        if self.fe is None:
            return
        t = (self.k - 1) * self.dt if self.lockstep else self.now(now_ns)
        self.fe.command(u, t)

    # -- estimates ------------------------------------------------------------------------------
    def due(self, now_ns: int, wall_ns: int | None = None) -> list:
        """Return the control instants (model time) to estimate now, in order.

        wall_ns: realtime, the time it is actually (now_ns is a message's arrival when read per
        period): an instant due more than a period before it finds the observer behind.
        """
        if self.fe is None:
            return []
        out = []
        if self.lockstep:
            while self._lockstep_ready(self.k):
                out.append(self.k * self.dt)
                self.k += 1
                if self.takes_command:
                    break          # the next instant waits for this one's command
            return out
        if self.first_ns is None:
            return out
        now = self.now(now_ns)
        clock = self.clock
        clock.start(0.0)
        # Most messages fall between two instants: ControlClock.due's first test (nothing is
        # due before the next instant, and nothing skipped), without the call.
        if now < clock.t0 + clock.k * clock.dt - self.fe.tol:
            return out
        while (t := clock.due(self.fe, now)) is not None:
            out.append(t)
        if out and wall_ns is not None:
            wall = self.model_time(wall_ns)
            for t in out:
                self.fe.late(t, wall)
        # Twice the front end's tolerance early: a bound, due() makes the exact test.
        self.due_from_ns = self.next_instant_ns() - 2 * int(TOL_S * 1e9)
        return out

    @property
    def fuses_ahead(self) -> bool:
        """Whether fuse_ready does anything: a realtime sequential (Kalman) front end."""
        return self.fe is not None and not self.lockstep and self.fe.sequential

    def fuse_ready(self, now_ns: int) -> None:
        """Realtime: fuse ahead what the next instant will fuse and nothing can precede."""
        if self.fuses_ahead and self.clock.t0 is not None:
            c = self.clock
            self.fe.fuse_ready(c.t0 + c.k * c.dt, self.now(now_ns))

    def _lockstep_ready(self, k: int) -> bool:
        if self.takes_command and self.commands < k:
            return False
        return all(self.arrived[role] >= self.schedule.count_until(stream, k)
                   for role, stream in self.expected.items())

    def estimate(self, t: float):
        return self.fe.estimate(t)

    def status(self, now_ns: int):
        now = self.k * self.dt if self.lockstep else self.now(now_ns)
        level, message, values = self.fe.status(now)
        if not self.lockstep:
            values["control_instants_skipped"] = self.clock.skipped
        values.update(self.obs.health())
        return level, message, values

    def update_true(self, values: dict):
        missing = [k for k in TRUE_STATE_NAMES if k not in values]
        if missing:
            raise Rejected("bad_length", f"true state lacks {missing}")
        kw = {k: values[k] for k in TRUE_STATE_NAMES}
        kw["contact"] = int(kw["contact"])
        return self.obs.update(TrueSample(t=math.nan, **kw))


def make_bridge(cfg: params.Config, topics: dict) -> Bridge:
    return Bridge(cfg, topics)
