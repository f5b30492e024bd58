"""The observer's front end: sensor messages at their own stamps -> one estimate per instant.

One estimate per control instant. No ROS import: the observer node, wip-simulate and the tests
call the same class.

Inputs are Measurements, each from one topic at its own stamp, carrying whichever of the
quantities its topic measures (NaN: not measured there): the gyro rate, the accelerometer's
two channels (those of sensors.accel_definition), the counted wheel angle and, if the driver
gives one, the wheel rate. All times are model time (the node converts stamps).

Policies (docs/fusion.md):

* Order is checked per topic: a stamp not after the topic's previous one is rejected
  (``out_of_order``). If a topic's stamps stay behind for ``observer.fusion.restart_timeout``
  (arrival time), the driver restarted: its stamps are re-based so that their arrival lag is
  the one it had before, and it is used again (``restarts``).
* Kalman observers (UKF, EKF with observer.ukf.measure = 'raw') fuse every measurement at its
  stamp: at a control instant t_k the measurements stamped up to t_k are fused in stamp order
  (those sharing a stamp in one correction), each after a forecast to its stamp, with the
  commanded torque switched in at the instant it answers (lockstep), or after the first
  measurement to arrive after it (realtime), uncertain by its step over a sample either side;
  a measurement that reports the wheel's effort (the torque it held up to its stamp) gives the
  torque of the forecast to its stamp instead. The filter is then forecast to t_k. A
  measurement stamped before one already fused is late: dropped and counted (``late``). The
  wait before an estimate (``observer.fusion.max_wait``, ControlClock) is the reorder window.
* Methods that invert one instant (the inversion, small-angle, a UKF correcting with the
  inversion) get at t_k the newest gyro, accelerometer and encoder values stamped up to t_k,
  each at most ``observer.fusion.max_age`` old (else the estimate is invalid: ``stale``). The
  counted angle is carried to t_k with the wheel rate. The wheel rate is the driver's when it
  gives one, else counted angles differenced over a window spanning at least
  ``observer.fusion.encoder_counts`` counts or ``observer.fusion.encoder_window``.
* An encoder back after more than ``observer.fusion.stale_timeout`` of silence re-bases the
  Kalman filter's wheel on its count (KalmanObserver.rebase_encoder) instead of correcting the
  whole drift in one step.
* Starvation (status()): WARN when a quantity has had no usable measurement, a topic that
  was live has been silent, or no valid estimate was made, for ``observer.fusion.stale_timeout``,
  and when most messages of the last such window were refused, late or out of order; ERROR
  when no valid estimate was made for ``observer.fusion.error_periods`` control periods (the
  clock starts at the first message).
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import NamedTuple

from wip_core import params
from wip_core.estimation import Estimate, Observer, Reason, Why
from wip_core.sensing.sensors import Reading
from wip_core.levels import ERROR, OK, WARN

NAN2 = (math.nan, math.nan)
QUANTITIES = ("gyro", "accel", "encoder")
HISTORY = 512       # values kept per quantity (the encoder window at 1 kHz needs 100)
TOL_S = 1e-6        # stamps this close to a control instant [s] are at it (ns rounding)


class Measurement(NamedTuple):
    # A tuple, not a dataclass: the observer node builds one per message at a few kHz.
    topic: str
    stamp: float
    gyro: float = math.nan
    accel: tuple = NAN2
    angle: float = math.nan
    rate: float = math.nan
    saturated: tuple = ()            # channels at their range (the sensor model's flags)
    effort: float = math.nan         # the wheel's torque over the step ending at the stamp

    def quantities(self) -> tuple:
        out = []
        if math.isfinite(self.gyro):
            out.append("gyro")
        if math.isfinite(self.accel[0]) and math.isfinite(self.accel[1]):
            out.append("accel")
        if math.isfinite(self.angle):
            out.append("encoder")
        return tuple(out)


@dataclass
class TopicState:
    last: float | None = None        # newest accepted stamp (re-based)
    shift: float = 0.0               # added to the stamps after a restart
    lag: float = 0.0                 # arrival - stamp of the newest accepted message
    behind_since: float | None = None
    last_arrival: float | None = None
    last_usable: float | None = None
    received: int = 0
    used: int = 0
    late: int = 0
    out_of_order: int = 0
    restarts: int = 0
    rejected: int = 0                # refused by the node (values), counted here for staleness
    quantities: set = field(default_factory=set)


class FusionFrontEnd:
    """Front end feeding ``observer`` from per-topic measurements.

    ``observer`` is wip_core.estimation.make_observer's, not the exact one.
    """

    def __init__(self, cfg: params.Config, observer: Observer):
        cfg = params.config(cfg)
        self.cfg = cfg
        self.obs = observer
        T = self.T = cfg.T
        self.dt = cfg.dt
        self.tol = TOL_S / T
        self.max_age = cfg.observer.fusion.max_age / T
        self.restart_timeout = cfg.observer.fusion.restart_timeout / T
        self.stale_timeout = cfg.observer.fusion.stale_timeout / T
        self.error_periods = cfg.observer.fusion.error_periods
        self.enc_counts = cfg.observer.fusion.encoder_counts
        self.enc_window = cfg.observer.fusion.encoder_window / T
        # The range the PID accepts (wip_pid_node.guard): |alpha| <= pi, |alpha'| within the
        # gyro's (ros.max_rate, rad/s; the core alone has no gyro range).
        self.max_alpha_dot = cfg.get("ros.max_rate", math.inf) * T
        self.lsb = 2.0 * math.pi / cfg.sensors.encoder.cpr
        self.sequential = observer.sequential
        self.topics: dict[str, TopicState] = {}
        self.pending: list[Measurement] = []      # sequential: not yet fused, stamp order
        self._fused = self._failure = None         # of the fusions since the last estimate
        self.fused_until = -math.inf               # stamp of the newest fused measurement
        # Commands not yet applied: [arrival, torque, the stamp they switch after (None: the
        # next measurement to arrive tells)], and the (arrival, stamp) of the newest messages.
        self.commands: list[list] = []
        self.unsure: tuple | None = None            # (until, std) of the torque just switched
        self.arrivals: deque = deque(maxlen=HISTORY)
        self.hist = {q: deque(maxlen=HISTORY) for q in ("gyro", "accel", "angle", "rate")}
        self.latest_stamp = {q: -math.inf for q in QUANTITIES}
        self.estimates = 0
        self.invalid_run = 0                       # control periods in a row without a valid one
        self.stale = 0                             # estimates refused for a stale quantity
        self.rebased = 0                           # encoder returns after a gap (Kalman)
        self.out_of_range = 0                      # valid estimates beyond the physical range
        self.last_out_of_range = None              # instant of the newest such
        self.behind = 0                            # instants estimated more than a period late
        self.last_behind = None                    # (instant, lateness, messages pending)
        self.skipped_behind = 0                    # messages skipped while behind (sequential)
        self.first_arrival = None
        self.last_valid = None                     # instant of the newest valid estimate
        self._window = (None, 0, 0)                # (start, received, unusable) at its start
        self.last_window = (0, 0)                  # (received, unusable) of the last full one

    # -- input ----------------------------------------------------------------------------------
    def topic(self, name: str) -> TopicState:
        ts = self.topics.get(name)
        if ts is None:
            ts = self.topics[name] = TopicState()
        return ts

    def refused(self, topic: str, now: float) -> None:
        """Count a message of topic the node refused for bad values: counted, not usable."""
        ts = self.topic(topic)
        ts.rejected += 1
        ts.received += 1
        self._arrived(ts, now)

    def ignored(self, topic: str) -> None:
        """Count a message carrying nothing this observer uses: counted, not a starving topic.

        E.g. the specific force when the observer reads the paper's accelerometer.
        """
        ts = self.topic(topic)
        ts.received += 1

    def _arrived(self, ts: TopicState, now: float) -> None:
        ts.last_arrival = now
        if self.first_arrival is None:
            self.first_arrival = now

    def add(self, m: Measurement, now: float) -> str:
        """Take one measurement that arrived at now; returns '' or why it was not taken."""
        ts = self.topic(m.topic)
        ts.received += 1
        self._arrived(ts, now)
        stamp = m.stamp + ts.shift
        if ts.last is not None and stamp <= ts.last:
            if ts.behind_since is None:
                ts.behind_since = now
            if now - ts.behind_since < self.restart_timeout:
                ts.out_of_order += 1
                return "out_of_order"
            ts.restarts += 1
            ts.shift = (now - ts.lag) - m.stamp
            stamp = m.stamp + ts.shift
        ts.behind_since = None
        ts.last = stamp
        ts.lag = now - stamp
        if ts.shift:
            m = m._replace(stamp=stamp)
        if self.sequential:
            self.arrivals.append((now, stamp))
            for c in self.commands:
                if c[2] is None and now > c[0]:
                    c[2] = stamp
            if stamp < self.fused_until - self.tol:
                ts.late += 1
                return "late"
            i = len(self.pending)
            while i and self.pending[i - 1].stamp > stamp:
                i -= 1
            self.pending.insert(i, m)
        qs = m.quantities()
        ts.quantities.update(qs)
        ts.last_usable = now
        if (self.sequential and "encoder" in qs and math.isfinite(self.latest_stamp["encoder"])
                and stamp - self.latest_stamp["encoder"] > self.stale_timeout):
            # The encoder is back after a gap: the wheel the filter forecast meanwhile is
            # re-based on the count, not corrected by it in one jolt.
            self.obs.rebase_encoder()
            self.rebased += 1
        for q in qs:
            self.latest_stamp[q] = max(self.latest_stamp[q], stamp)
        if not self.sequential:
            sat = m.saturated
            if "gyro" in qs:
                self._keep("gyro", stamp, m.gyro, ts, tuple(c for c in sat if c == "gyro"))
            if "accel" in qs:
                self._keep("accel", stamp, m.accel, ts,
                           tuple(c for c in sat if c.startswith("accel")))
            if "encoder" in qs:
                self._keep("angle", stamp, m.angle, ts, ())
                if math.isfinite(m.rate):
                    self._keep("rate", stamp, m.rate, ts, ())
        return ""

    def _keep(self, q: str, stamp: float, value, ts: TopicState, sat: tuple) -> None:
        h = self.hist[q]
        if h and stamp <= h[-1][0]:
            # Two topics carry this quantity and this one is behind: the newer value stands.
            ts.late += 1
            return
        h.append((stamp, value, ts, sat))

    def command(self, u: float, t: float) -> None:
        """Take the torque that reached the robot at t, on the clock of the arrivals.

        The Kalman forecasts hold it. Sequential: at the filter's own time (lockstep: the
        instant it answers) it switches there; later (realtime: its arrival) it switches after
        the first measurement to arrive after it (docs/fusion.md).
        """
        if not self.sequential:
            self.obs.command(u)
            return
        tf = self.obs.t_filter
        if tf is None or (not self.commands and abs(t - tf) <= self.tol):
            self.obs.command(u)
            return
        after = None
        for arrival, stamp in reversed(self.arrivals):
            if arrival <= t:
                break
            after = stamp
        self.commands.append([t, u, after])

    def _spread(self, u: float) -> float:
        """Return the step u makes: the std of the held torque while its switch is unsure.

        Before the first command the robot holds no torque (the filter's torque starts at 0).
        """
        held = self.obs.u_cmd
        return abs(u - (0.0 if held is None else held))

    # -- the control instant --------------------------------------------------------------------
    def ready(self, t_k: float, now: float, max_wait: float) -> bool:
        """Every live topic has a message stamped at or after t_k, or max_wait has passed."""
        if now >= t_k + max_wait:
            return True
        live = [ts for ts in self.topics.values() if ts.last is not None
                and ts.last_arrival is not None and now - ts.last_arrival <= self.stale_timeout]
        return bool(live) and all(ts.last >= t_k - self.tol for ts in live)

    def estimate(self, t_k: float) -> Estimate:
        """Return the one estimate of control instant t_k (increasing from call to call)."""
        est = self._sequential(t_k) if self.sequential else self._aligned(t_k)
        self.estimates += 1
        usable = est.valid
        if est.valid and not (abs(est.alpha) <= math.pi
                              and abs(est.alpha_dot) <= self.max_alpha_dot):
            # The PID refuses it: not a valid estimate for the starvation rules either.
            self.out_of_range += 1
            self.last_out_of_range = t_k
            usable = False
        self.invalid_run = 0 if usable else self.invalid_run + 1
        if usable:
            self.last_valid = t_k
        return est

    def late(self, t_k: float, now: float) -> None:
        """Note that instant t_k is estimated at now (the clock of the arrivals).

        More than a period after it the observer is behind: the messages it has not fused are
        its backlog.
        """
        if now - t_k > self.dt:
            self.behind += 1
            self.last_behind = (t_k, now - t_k, len(self.pending))

    def _apply_commands(self, stamp: float) -> None:
        # A sample the robot sent before the command reached it was taken under the old torque,
        # and so, where the robot applies torque at its sample steps (the plant's zero-order
        # hold), was the first one it sent after. Two bounds hold whatever the delays: a sample
        # that arrived before the command was sent before it (the switch is no earlier than
        # the first measurement to arrive after the command), and a sample is not sent before
        # its stamp (the switch is no later than the command's arrival on the stamps' clock).
        # Arrival order alone is not enough: a driver process or DDS between the robot and the
        # observer delays the samples behind the command by milliseconds. From the first bound
        # (a sample either side) to the second, the torque has the step's variance, and the
        # samples there tell which it was.
        while self.commands and self.commands[0][2] is not None:
            arrival, u, after = self.commands[0]
            if after > stamp + self.tol:
                break
            spread = self._spread(u)
            if after >= stamp - self.tol:
                self.obs.predict_to(stamp, spread)     # to the switch: either torque
                return
            self.commands.pop(0)
            self.obs.predict_to(after, spread)
            self.obs.command(u, spread)
            self.unsure = (max(after, arrival), spread)
        if self.unsure is not None:
            until, spread = self.unsure
            if self.obs.t_filter is not None and self.obs.t_filter < until - self.tol:
                self.obs.predict_to(stamp, spread)     # a forecast that starts before it
            else:
                self.unsure = None

    def _held(self, stamp: float, effort: float) -> None:
        # The robot says which torque it held up to this sample: the forecast to it holds that,
        # whatever the commands' arrivals suggest. The commands whose switch is due by now are
        # taken (what it holds from here on); while the torque it reports is not the newest
        # command's, the switch is still to come, and the torque stays unsure by the step.
        while self.commands and self.commands[0][2] is not None \
                and self.commands[0][2] <= stamp + self.tol:
            self.obs.command(self.commands.pop(0)[1])
        self.obs.predict_to(stamp, held=effort)
        held = self.obs.u_cmd
        self.unsure = None if held is None or held == effort else (math.inf, abs(held - effort))

    def fuse_ready(self, t_next: float, now: float) -> None:
        """Fuse ahead what estimate(t_next) would fuse and nothing can precede any more.

        The pending measurements stamped before t_next that every live topic is past: the
        instant itself then has only its last samples left, and the groups and their order
        are those of estimate(t_next).
        """
        if not self.sequential or not self.pending:
            return
        live = [ts.last for ts in self.topics.values() if ts.last is not None
                and ts.last_arrival is not None and now - ts.last_arrival <= self.stale_timeout]
        if live:
            self._fuse_pending(min(min(live), t_next - 2.0 * self.tol), t_next)

    def _fuse_pending(self, lim: float, t_k: float) -> None:
        obs = self.obs
        while self.pending and self.pending[0].stamp <= lim + self.tol:
            stamp = self.pending[0].stamp
            group = []
            while self.pending and self.pending[0].stamp == stamp:
                group.append(self.pending.pop(0))
            if abs(stamp - t_k) <= self.tol:
                stamp = t_k        # a synchronous reading: at the instant exactly
            effort = next((m.effort for m in group if math.isfinite(m.effort)), None)
            if effort is None or not obs.use_command:
                self._apply_commands(stamp)
            else:
                self._held(stamp, effort)
            fused = self._fused = obs.fuse(merge(stamp, group))
            self._failure = fused.failure or self._failure
            for m in group:
                self.topics[m.topic].used += 1
            self.fused_until = max(self.fused_until, stamp)

    def _sequential(self, t_k: float) -> Estimate:
        obs = self.obs
        if self.last_behind is not None and self.last_behind[0] == t_k:
            # Behind: the messages stamped more than a period before the instant are skipped
            # (the filter forecasts over them), so that an instant costs at most a period's.
            keep = [m for m in self.pending if m.stamp >= t_k - self.dt - self.tol]
            self.skipped_behind += len(self.pending) - len(keep)
            self.pending = keep
        self._fuse_pending(t_k, t_k)
        fused, failure = self._fused, self._failure
        self._fused = self._failure = None
        self._apply_commands(t_k)
        if failure is not None:
            return obs.reject(blank(t_k), failure)
        if obs.t_filter is None:
            return obs.reject(blank(t_k), Reason(Why.STALE, "stale: no measurement yet"))
        if t_k - self.fused_until > self.max_age:
            self.stale += 1
            obs.predict_to(t_k)
            return obs.reject(blank(t_k), Reason(
                Why.STALE, f"stale: no measurement for {t_k - self.fused_until:.3g}"))
        return obs.estimate_at(t_k, fused)

    def _aligned(self, t_k: float) -> Estimate:
        lim = t_k + self.tol
        vals = {}
        stale = []
        for q in ("gyro", "accel", "angle"):
            item = newest(self.hist[q], lim)
            if item is None or t_k - item[0] > self.max_age:
                stale.append("encoder" if q == "angle" else q)
            else:
                vals[q] = item
        rate = math.nan
        if "angle" in vals:
            rate = self._rate(vals["angle"], lim)
        if stale:
            self.stale += 1
            return self.obs.reject(blank(t_k), Reason(Why.STALE, "stale: " + ",".join(stale)))
        for _stamp, _v, ts, _sat in vals.values():
            ts.used += 1
        a_stamp, angle, _ts, _sat = vals["angle"]
        if math.isfinite(rate) and t_k - a_stamp > self.tol:
            angle = angle + rate * (t_k - a_stamp)      # carried to the instant
        sat = tuple(c for q in vals.values() for c in q[3])
        r = Reading(t_k, vals["gyro"][1], tuple(vals["accel"][1]), angle, rate, sat)
        return self.obs.update(r)

    def _rate(self, angle_item, lim: float) -> float:
        """Return the driver's rate stamped with the angle, else counted angles over a window."""
        stamp, angle = angle_item[0], angle_item[1]
        r = newest(self.hist["rate"], lim)
        if r is not None and r[0] == stamp:
            return r[1]
        h = self.hist["angle"]
        need = self.enc_counts * self.lsb * (1.0 - 1e-9)
        oldest = None
        for s0, a0, *_ in reversed(h):
            if s0 >= stamp:
                continue
            if abs(angle - a0) >= need or stamp - s0 >= self.enc_window:
                return (angle - a0) / (stamp - s0)
            oldest = (s0, a0)
        if oldest is None:
            return math.nan          # a single counted angle: no rate yet
        return (angle - oldest[1]) / (stamp - oldest[0])

    # -- reporting ------------------------------------------------------------------------------
    def status(self, now: float) -> tuple[int, str, dict]:
        """(level, message, values) for /diagnostics; now in model time."""
        problems = []
        for q in QUANTITIES:
            src = [n for n, ts in self.topics.items() if q in ts.quantities]
            usable = [self.topics[n].last_usable for n in src
                      if self.topics[n].last_usable is not None]
            if not usable or now - max(usable) > self.stale_timeout:
                problems.append(f"no usable {q}")
        for n, ts in self.topics.items():
            if ts.last_arrival is not None and now - ts.last_arrival > self.stale_timeout:
                problems.append(f"{n} silent")
        if self.last_out_of_range is not None and \
                now - self.last_out_of_range <= self.stale_timeout:
            problems.append(f"{self.out_of_range} estimates out of range (|alpha| > pi or "
                            "|alpha'| beyond ros.max_rate)")
        if self.last_behind is not None and now - self.last_behind[0] <= self.stale_timeout:
            _t, lag, backlog = self.last_behind
            problems.append(f"behind: an instant estimated {lag * self.T * 1e3:.3g} ms late "
                            f"with {backlog} messages pending ({self.skipped_behind} skipped)")
        received, bad = self._unusable(now)
        if received >= 10 and 2 * bad > received:
            problems.append(f"most messages unusable ({bad} of {received} refused, late or "
                            "out of order)")
        without = None
        if self.first_arrival is not None:
            without = now - (self.first_arrival if self.last_valid is None else
                             max(self.last_valid, self.first_arrival))
            if without > self.stale_timeout:
                problems.insert(0, f"no valid estimate for {without * self.T:.3g} s")
        values = {"estimates": self.estimates, "stale_estimates": self.stale,
                  "encoder_rebased": self.rebased, "estimates_out_of_range": self.out_of_range,
                  "instants_behind": self.behind, "messages_skipped_behind": self.skipped_behind,
                  "periods_without_estimate": self.invalid_run}
        for n, ts in sorted(self.topics.items()):
            age = math.nan if ts.last_arrival is None else now - ts.last_arrival
            values.update({f"{n}.received": ts.received, f"{n}.used": ts.used,
                           f"{n}.late": ts.late, f"{n}.out_of_order": ts.out_of_order,
                           f"{n}.restarts": ts.restarts, f"{n}.rejected": ts.rejected,
                           f"{n}.age_periods": age / self.dt,
                           f"{n}.measures": ",".join(sorted(ts.quantities)) or "nothing"})
        if without is not None and without > self.error_periods * self.dt:
            return ERROR, ", ".join(problems), values
        if problems:
            return WARN, ", ".join(problems), values
        return OK, f"{self.estimates} estimates", values

    def _unusable(self, now: float) -> tuple[int, int]:
        """(received, refused + late + out of order) over the last full stale_timeout window."""
        received = sum(ts.received for ts in self.topics.values())
        bad = sum(ts.rejected + ts.late + ts.out_of_order for ts in self.topics.values())
        start, r0, b0 = self._window
        if start is None:
            self._window = (now, received, bad)
        elif now - start >= self.stale_timeout:
            self.last_window = (received - r0, bad - b0)
            self._window = (now, received, bad)
        return self.last_window


TOPIC = {"gyro": "wip/imu", "accel": "wip/accel", "encoder": "wip/wheel/joint_states"}


def measurements(r: Reading, sensor: str | None, stamp: float, counts_only: bool = False
                 ) -> list[Measurement]:
    """Return the messages a sensor reading becomes.

    sensor None = a synchronous reading (gyro and accelerometer in one IMU message);
    counts_only: the encoder gives no rate.
    """
    rate = math.nan if counts_only else r.encoder_velocity
    wheel = Measurement(TOPIC["encoder"], stamp, angle=r.encoder_angle, rate=rate)
    if sensor is None:
        return [Measurement(TOPIC["gyro"], stamp, gyro=r.gyro, accel=tuple(r.accel),
                            saturated=r.saturated), wheel]
    if sensor == "gyro":
        return [Measurement(TOPIC["gyro"], stamp, gyro=r.gyro, saturated=r.saturated)]
    if sensor == "accel":
        return [Measurement(TOPIC["accel"], stamp, accel=tuple(r.accel), saturated=r.saturated)]
    return [wheel]


def newest(h, lim: float):
    for item in reversed(h):
        if item[0] <= lim:
            return item
    return None


def blank(t: float) -> Reading:
    return Reading(t, math.nan, NAN2, math.nan, math.nan)


def merge(t: float, group) -> Reading:
    """One Reading of the measurements sharing a stamp (NaN where none measures it)."""
    g, acc, angle, rate = math.nan, NAN2, math.nan, math.nan
    sat = tuple(c for m in group for c in m.saturated)
    for m in group:
        if math.isfinite(m.gyro):
            g = m.gyro
        if math.isfinite(m.accel[0]):
            acc = tuple(m.accel)
        if math.isfinite(m.angle):
            angle, rate = m.angle, m.rate
    return Reading(t, g, acc, angle, rate, sat)


class ControlClock:
    """Control instants t_k = t_0 + k dt on the stamp clock (t_0: the first stamp seen).

    due(now) gives the instant to estimate now, if any: the next instant once the front end
    is ready for it (every live topic past it, or max_wait after it). After a gap of more than
    a period the clock skips to the newest instant instead of catching up (``skipped``).
    """

    def __init__(self, dt: float, max_wait: float):
        self.dt = dt
        self.max_wait = max_wait
        self.t0 = None
        self.k = 0
        self.skipped = 0

    def start(self, stamp: float) -> None:
        if self.t0 is None:
            self.t0 = stamp

    def due(self, fe: FusionFrontEnd, now: float):
        if self.t0 is None:
            return None
        t_k = self.t0 + self.k * self.dt
        behind = math.floor((now - self.max_wait - self.t0) / self.dt) - self.k
        if behind > 1:
            self.k += behind
            self.skipped += behind
            t_k = self.t0 + self.k * self.dt
        if now < t_k - fe.tol or not fe.ready(t_k, now, self.max_wait):
            return None
        self.k += 1
        return t_k
