"""The observer node's /diagnostics level and message, ROS-free.

The fusion front end says how the estimate stands (starved, stale, out of range: its level);
the node adds what it saw itself since the last periodic status (rejected messages, the
encoder slipping) and its lifecycle state. A change of level is published at once; the
periodic status also starts the next window of rejections.
"""
from __future__ import annotations

from wip_ros.wire import OK, WARN


class ObserverStatus:
    """The rules that turn the node's summary into (level, message)."""

    def __init__(self):
        self.rejected_mark = 0      # rejections counted up to the last periodic status
        self.frozen = None          # the front end's status when last deactivated
        self.level = None           # the level last published

    def deactivated(self, front_end_status) -> None:
        """Keep the front end's status of the moment: the one reported while inactive."""
        self.frozen = front_end_status

    def activated(self) -> None:
        self.frozen = None

    def front_end(self, now):
        """Return the front end's status to report: now's, or the one when deactivated.

        now is a function giving the current status (None for the exact seam).
        """
        return now() if self.frozen is None else self.frozen

    def judge(self, summary: dict, state: str, slip_now: bool) -> tuple[int, str]:
        """Return (level, message) for the node's summary in lifecycle state state.

        The front end's level (summary 'level' and 'status', absent for the exact seam, which
        is OK with its count of updates), raised to WARN when messages were rejected or the
        encoder slips since the last periodic status. Not active: OK, saying the state and,
        if it was active before, the status when deactivated.
        """
        recent = summary["rejected"] - self.rejected_mark
        if "fusion" in summary:
            level, message = summary["level"], summary["status"]
        else:
            level, message = OK, f"{summary['updates']} updates"
        if level == OK and (recent or slip_now):
            level = WARN
            message += f", {recent} rejected" if recent else ", encoder slipping"
        if state != "active":
            message = f"{state} (lifecycle)" + (
                f"; when deactivated: {message}" if self.frozen is not None else "")
            level = OK
        return level, message

    def published(self, level: int, periodic: bool, rejected_total: int) -> None:
        """Note a published status; a periodic one starts the next window of rejections."""
        self.level = level
        if periodic:
            self.rejected_mark = rejected_total

    def changed(self, level: int) -> bool:
        """Whether level differs from the one last published (then publish it at once)."""
        return level != self.level
