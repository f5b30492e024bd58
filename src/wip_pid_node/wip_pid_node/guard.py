"""Which estimates the PID uses, and when it must command zero.

The policy is ROS-free, so it is tested without DDS (test/test_pid_guard.py);
wip_pid_node.pid_node only unpacks and packs.

* An estimate is rejected (wip_ros.wire.Rejected, with the counter's kind) when it lacks
  'valid', is valid without alpha/alpha_dot, has |alpha| > pi or |alpha'| beyond the gyro range,
  is stamped not after the last one used or later than now + the future tolerance.
* One command per control period: an estimate stamped less than half a period after the last
  one used is skipped (counted).
* The watchdog: while the newest estimate is older than the timeout the PID commands zero
  torque; the first time is counted as a trip (and logged by the node), until estimates
  return. Before the first estimate it commands zero too, counted from the first time the
  clock runs, and that is no trip (start-up, or an observer that never came).

``allowed_gains`` is the gains check at start-up and at runtime, ``latency_summary`` the
sensor->command latency's percentiles and ``control_status`` the level and message of the
PID's /diagnostics.
"""
from __future__ import annotations

import math

from wip_core import params
from wip_core.control.stability import check_gains
from wip_ros.wire import OK, WARN, Rejected, check_stamp


def allowed_gains(cfg: params.Config, warn):
    """Check the linearised loop of cfg's gains (wip_core.control.stability); return the check.

    ParameterError if unstable and not allow_unstable_gains; allowed, warn(reason).
    """
    cfg = params.config(cfg)
    g = check_gains(cfg)
    if not g.stable:
        if not cfg.allow_unstable_gains:
            raise params.ParameterError("k1, k2, k3", (cfg.k1, cfg.k2, cfg.k3),
                                        f"gains with a stable loop: {g.reason} (set "
                                        "allow_unstable_gains for experiments)")
        warn(f"allow_unstable_gains: {g.reason}")
    return g


def latency_summary(latencies_s: list) -> dict:
    """p50, p99 and max of the latencies [s], in ms; none without latencies."""
    if not latencies_s:
        return {}
    lat = sorted(latencies_s)

    def pct(q):     # numpy's default (linear) percentile
        x = (len(lat) - 1) * q / 100.0
        i = math.floor(x)
        return lat[i] + (lat[min(i + 1, len(lat) - 1)] - lat[i]) * (x - i)

    return {"latency_p50_ms": pct(50) * 1e3, "latency_p99_ms": pct(99) * 1e3,
            "latency_max_ms": lat[-1] * 1e3}


class EstimateGuard:
    def __init__(self, period_ns: int, future_ns: int, max_alpha_dot: float, timeout_s: float):
        self.period_ns = period_ns
        self.future_ns = future_ns
        self.max_alpha_dot = max_alpha_dot      # model units (rad per time unit)
        self.timeout_ns = timeout_s * 1e9
        self.skipped = 0
        self.watchdog_trips = 0
        self.restart()

    def restart(self) -> None:
        """Start afresh (activation): no estimate used yet."""
        self.stale = False
        self._last_used_ns = None
        self._last_rx = None       # clock ns of the newest estimate used
        self._t_first = None

    def take(self, stamp_ns: int, values: dict, now_ns: int) -> bool | None:
        """Return the estimate's validity if it is to be used now, None if skipped.

        It is skipped when too soon after the last one; raises Rejected. now_ns: the clock the
        watchdog reads.
        """
        if "valid" not in values:
            raise Rejected("bad_length", "estimate without 'valid'")
        valid = values["valid"] != 0.0
        if valid and not ("alpha" in values and "alpha_dot" in values):
            raise Rejected("bad_length", f"valid estimate without alpha/alpha_dot: {list(values)}")
        if valid and (abs(values["alpha"]) > math.pi
                      or abs(values["alpha_dot"]) > self.max_alpha_dot):
            raise Rejected("out_of_range", f"estimate alpha={values['alpha']:g} "
                           f"alpha_dot={values['alpha_dot']:g} beyond pi / "
                           f"{self.max_alpha_dot:g} (ros.max_rate)")
        last = self._last_used_ns
        if last is not None and stamp_ns <= last:
            raise Rejected("out_of_order", f"estimate stamp {stamp_ns * 1e-9:.9f} s not after "
                           f"{last * 1e-9:.9f} s")
        check_stamp(stamp_ns, now_ns, self.future_ns, "estimate")
        if last is not None and stamp_ns - last < self.period_ns // 2:
            self.skipped += 1
            return None
        self._last_used_ns = stamp_ns
        self._last_rx = now_ns
        self.stale = False
        return valid

    def watchdog(self, now_ns: int) -> tuple[bool, bool]:
        """(command zero now, this is a new trip)."""
        if self._last_rx is None:
            if now_ns == 0:          # sim time before the first /clock
                return False, False
            if self._t_first is None:
                self._t_first = now_ns
            return now_ns - self._t_first > self.timeout_ns, False
        if now_ns - self._last_rx <= self.timeout_ns:
            return False, False
        trip = not self.stale
        if trip:
            self.stale = True
            self.watchdog_trips += 1
        return True, trip


def control_status(st: dict, gains, lifecycle: str) -> tuple[int, str]:
    """Return the level and message of the PID's /diagnostics.

    st: the node's summary (commands, stale, rejected); gains: its control.stability check.
    Active, a stale estimate or a rejection is WARN; unstable gains (allowed) are WARN in
    every state; the message ends with the stability margin, or the reason it is unstable.
    """
    active = lifecycle == "active"
    level = WARN if active and (st["stale"] or st["rejected"]) else OK
    if not gains.stable:
        level = WARN
    message = (f"{lifecycle} (lifecycle): no commands" if not active else
               "estimate stale: zero torque" if st["stale"] else f"{st['commands']} commands")
    message += (f", stability margin {gains.margin:.4g}" if gains.stable else
                f"; {gains.reason} (allow_unstable_gains)")
    return level, message
