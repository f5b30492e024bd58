"""The observer's estimates of the due control instants, counted, without ROS.

One estimate per control instant (the bridge's ControlClock says which are due). In realtime an
instant that could not be estimated (stale: too little came in time) sends nothing, so the
PID's watchdog zeroes the torque (an invalid estimate would make it hold the last one);
lockstep sends it, since the loop waits for every period's command. An instant the core refuses
(ValueError, ArithmeticError) is counted and sends nothing.
"""
from __future__ import annotations

from wip_core.estimation import Why


class Estimates:
    """send(ns, est) publishes one estimate; rejects: a runtime.Throttled."""

    def __init__(self, realtime: bool, rejects, send):
        self.realtime, self.rejects, self.send = realtime, rejects, send
        self.updates = 0
        self.invalid = 0
        self.unestimated = 0        # control instants with no estimate sent
        self.slip_now = False       # the newest estimate says the encoder is slipping

    def due(self, bridge, now: int, wall_now: int) -> None:
        """Estimate and send every instant due at now (its arrival clock, ns)."""
        for t in bridge.due(now, wall_now):
            try:
                est = bridge.estimate(t)
            except (ValueError, ArithmeticError) as e:   # the core refused this instant
                self.rejects.reject("observer_error", repr(e))
                self.unestimated += 1
                continue
            if self.realtime and est.status is Why.STALE:
                self.unestimated += 1
                continue
            self.take(bridge.stamp_ns(t), est)

    def take(self, ns: int, est) -> None:
        """Count and send the estimate stamped ns."""
        self.updates += 1
        if not est.valid:
            self.invalid += 1
            self.rejects.reject("invalid_estimate", est.reason or "invalid")
        self.slip_now = est.slip
        self.send(ns, est)

    def counts(self) -> dict:
        return {"updates": self.updates, "invalid_estimates": self.invalid,
                "instants_without_estimate": self.unestimated,
                "slip_flagged_now": int(self.slip_now)}
