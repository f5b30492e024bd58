"""When a periodic timer meant for at_ns + k period_ns has fallen out of phase. No ROS import.

rclpy's periodic timer is periodic from the moment it is made, so a timer made at a call that
was itself late (a busy executor at start-up, the first estimate's dispatch) is late by as much
at every call of the run: 1.8-3.2 ms in some runs here and not in others, and with it every
period's sensor->command latency. A node checks each call against the schedule and makes the
timer again in phase when every call of a window was late.
"""
from __future__ import annotations

from wip_ros.period_read import delay_to_phase

WINDOW = 8      # calls; the least lateness of a window's calls is its scheduling floor


class PhaseKeeper:
    """Lateness of a timer's calls against at_ns + k period_ns; tolerance_ns: what is late."""

    def __init__(self, at_ns: int, period_ns: int, tolerance_ns: int):
        if period_ns <= 0 or not 0 <= tolerance_ns < period_ns // 2:
            raise ValueError(f"PhaseKeeper: period {period_ns} ns, tolerance {tolerance_ns} ns")
        self.at_ns, self.period_ns, self.tolerance_ns = at_ns, period_ns, tolerance_ns
        self._least = None          # the least lateness of the window's calls so far
        self._calls = 0
        self.rephased = 0

    def late_ns(self, now_ns: int) -> int:
        """Return how late now is after the nearest phase point (negative: before it)."""
        late = (now_ns - self.at_ns) % self.period_ns
        return late - self.period_ns if late > self.period_ns // 2 else late

    def delay_ns(self, now_ns: int) -> int:
        """Return the delay (ns, in (0, period]) from now to the next phase point."""
        return delay_to_phase(self.at_ns, now_ns, self.period_ns)

    def called(self, now_ns: int) -> bool:
        """Note a call at now; return True if the timer must be made again in phase."""
        late = self.late_ns(now_ns)
        self._least = late if self._least is None else min(self._least, late)
        self._calls += 1
        if self._calls < WINDOW:
            return False
        out = self._least > self.tolerance_ns
        self._calls, self._least = 0, None
        self.rephased += out
        return out


class PhasedTimers:
    """A node's timers, each calling back once per period at at_ns + k period_ns.

    A one-shot timer finds the phase and makes the periodic one at its call; a periodic timer
    late at every call of a window (PhaseKeeper) is made again that way. The delay is taken
    from the time now, not from a caller's. node: create_timer / destroy_timer (rclpy's), on
    clock; now_ns: the clock at_ns is on.
    """

    def __init__(self, node, period_ns: int, tolerance_ns: int, now_ns, clock):
        self.node, self.period_ns, self.tolerance_ns = node, period_ns, tolerance_ns
        self.now_ns, self.clock = now_ns, clock
        self.timers: list = []
        self.rephased = 0           # timers made again in phase

    def add(self, at_ns: int, callback) -> None:
        node, clock, period_s = self.node, self.clock, self.period_ns * 1e-9
        keeper = PhaseKeeper(at_ns, self.period_ns, self.tolerance_ns)
        i = len(self.timers)
        self.timers.append(None)

        def arm():
            delay = keeper.delay_ns(self.now_ns())
            self.timers[i] = node.create_timer(delay * 1e-9, once, clock=clock)

        def once():
            node.destroy_timer(self.timers[i])
            self.timers[i] = node.create_timer(period_s, periodic, clock=clock)
            callback()

        def periodic():
            if keeper.called(self.now_ns()):
                self.rephased += 1
                node.destroy_timer(self.timers[i])
                arm()
            callback()

        arm()

    def destroy(self) -> None:
        for t in self.timers:
            self.node.destroy_timer(t)
        self.timers = []
