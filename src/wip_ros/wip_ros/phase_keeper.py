"""When a periodic timer meant for at_ns + k period_ns has fallen out of phase. No ROS import.

rclpy's periodic timer is periodic from the moment it is made, so a timer made at a call that
was itself late (a busy executor at start-up, the first estimate's dispatch) is late by as much
at every call of the run: 1.8-3.2 ms in some runs here and not in others, and with it every
period's sensor->command latency. A node checks each call against the schedule and makes the
timer again in phase when every call of a window was late.
"""
from __future__ import annotations

from wip_core.period_read import delay_to_phase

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
