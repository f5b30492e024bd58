"""What the plant node decides from graph counts and clocks; no ROS import.

``waiting_for`` is the start-up rule (the run starts once the observer, the PID and every
recorder are connected) and ``StartupWait`` its timeout, ``command_torque`` the command
policy, ``RunClock`` the run's wall time without its pauses, and ``loop_status`` the level and
message of the plant's /diagnostics.
test/test_plant_runner.py checks them alone.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

from wip_ros.wire import ERROR, OK, Rejected, WARN

from .runner import fall_message


@dataclass(frozen=True)
class Peers:
    """Subscription and publisher counts the plant reads off the graph."""

    true_state: int                 # subscriptions of wip/true_state
    sensors: int                    # the fewest subscriptions of a sensor topic
    clock: int | None               # lockstep: subscriptions of /clock (None: realtime)
    markers: tuple = ()             # subscriptions of each marker topic
    controller: bool = True         # the commander rule is met (open, or ros.controller seen)
    command_publishers: int = 0     # publishers matched with the plant's command subscription
    command_subscribers: int = 0    # subscriptions of the command topic (the plant's included)
    estimate_publishers: int = 0
    estimate_subscribers: int = 0


def waiting_for(peers: Peers, recorders: int, exact: bool) -> str | None:
    """Return None once the run can start, else the first thing it still waits for.

    The observer reads the true state (exact) or the sensors; each of the ``recorders``
    reads every topic. The command publisher must be matched, not just discovered: the PID's
    first command must not go to an endpoint that has not matched the plant's yet.
    """
    if peers.true_state < recorders + exact:
        return "the observer's wip/true_state subscription" if exact else "a recorder"
    if peers.sensors < recorders + (not exact):
        return "the observer's sensor subscriptions"
    if recorders and peers.clock is not None and peers.clock < recorders + 1:
        return "a recorder of /clock"
    if recorders and any(n < recorders for n in peers.markers):
        return "a recorder of the markers"
    if not peers.controller:
        return "the controller named by ros.controller"
    if peers.command_publishers < 1:
        return "a command publisher (the PID)"
    if peers.command_subscribers < 1 + recorders:
        return "a recorder of the command"
    if peers.estimate_publishers < 1:
        return "the observer's estimate"
    if peers.estimate_subscribers < 1 + recorders:
        return "the PID's estimate subscription"
    return None


@dataclass
class StartupWait:
    """How long the plant has waited for its peers (waiting_for), against ros.startup_timeout."""

    timeout_s: float
    clock: object = time.monotonic
    since: float = 0.0

    def __post_init__(self):
        self.since = self.clock()

    def check(self, missing: str | None) -> str | None:
        """Return None while the run may still start, else the error that ends the wait."""
        if missing is None or self.clock() - self.since <= self.timeout_s:
            return None
        return (f"observer/PID not connected after {self.timeout_s} s (waiting for "
                f"{missing}); giving up")


def command_torque(tau: float, units, torque_limit: float) -> float:
    """Return the torque in model units of a command of tau N m, or raise Rejected.

    The PID clips to torque_limit (model units, 0 = none): more is not a command of this loop.
    """
    u = units.torque_from_si(tau)
    if torque_limit > 0.0 and abs(u) > torque_limit * (1.0 + 1e-12):
        raise Rejected("out_of_range", f"effort {tau:g} N m beyond torque_limit "
                       f"{torque_limit:g} (x ros.torque_scale)")
    return u


@dataclass
class RunClock:
    """The run's wall time [s] from its start to its end, the time deactivated left out."""

    clock: object = time.monotonic
    started: float | None = None
    finished: float | None = None
    paused_s: float = 0.0
    _paused_at: float | None = field(default=None, repr=False)

    def start(self) -> None:
        self.started = self.clock()

    def pause(self) -> None:
        self._paused_at = self.clock()

    def resume(self) -> None:
        if self._paused_at is not None:
            self.paused_s += self.clock() - self._paused_at
            self._paused_at = None

    def finish(self) -> None:
        if self.finished is None:
            self.finished = self.clock()

    @property
    def running(self) -> bool:
        return self.started is not None and self.finished is None

    def wall_s(self) -> float:
        if self.started is None:
            return 0.0
        return (self.finished if self.finished is not None else self.clock()) - self.started

    def rates(self, samples: int, periods: int) -> dict:
        wall = self.wall_s()
        return {"wall_s": wall, "sensor_rate_hz": samples / wall if wall > 0 else 0.0,
                "periods_per_s": periods / wall if wall > 0 else 0.0,
                "started": self.started is not None, "paused_s": self.paused_s}


def loop_status(st: dict | None, command: tuple, lifecycle: str, finished: bool
                ) -> tuple[int, str]:
    """Return the level and message of the plant's /diagnostics.

    st: the runner's stats (None: not configured); command: the commander's (level,
    message). A fall is ERROR; deadline misses, timeouts or a zeroed torque WARN; a worse
    commander status takes the message, a milder one is appended. Outside the active state,
    before the end, the message says which state.
    """
    if st is None:
        level, msg = OK, "not configured"
    elif st["fallen"]:
        level, msg = ERROR, "fallen: " + fall_message(st["fall"])
    else:
        level = WARN if st["deadline_misses"] or st["timeouts"] or st["zeroed"] else OK
        msg = (f"{st['periods']} periods, {st['deadline_misses']} misses, "
               f"{st['timeouts']} timeouts")
    c_level, c_msg = command
    if c_level > level:
        level, msg = c_level, c_msg
    elif c_level:
        msg += "; " + c_msg
    if lifecycle != "active" and not finished:
        msg = f"{lifecycle} (lifecycle): {msg}"
    return level, msg


def run_stats(runner, run_clock: RunClock, mode: str, rejects) -> dict:
    """Return the plant's summary counts: the runner's, its rates and the commands rejected."""
    if runner is None:      # never configured
        return {"mode": mode, "started": False, "fallen": False, "fall": None,
                "rejected_by_kind": {}, "final": {}}
    st = runner.stats()
    st.update(run_clock.rates(st["samples"], st["periods"]), mode=mode,
              rejected=rejects.total, rejected_by_kind=dict(rejects.counts))
    return st


def diagnostics(st: dict, configured: bool, command: tuple, lifecycle: str, finished: bool
                ) -> tuple[int, str, dict]:
    """Return the plant's /diagnostics: level and message (loop_status), and its values.

    st: run_stats; command: the commander's (level, message, values).
    """
    c_level, c_msg, c_values = command
    level, msg = loop_status(st if configured else None, (c_level, c_msg), lifecycle, finished)
    values = {**st, **c_values, "lifecycle_state": lifecycle}
    return level, msg, {k: v for k, v in values.items() if v is not None}
