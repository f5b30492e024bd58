"""The plant's one commander: which publishers of the command topic may drive the wheel.

ROS-free (the plant node passes graph endpoints and message keys in, and publishes what comes
out), so the policy is tested without DDS.

The bound controller (ros.controller) is identified on the graph by its node name; the command
contract (wip_ros.contract.COMMAND_DEADLINE) keeps the samples of publishers that do not offer
it out of the plant's command subscription. While any other publisher is on the topic, an open
"monitor" subscription sees every sample; once it is matched with every publisher, what it
sees beyond what the bound subscription takes came from the others and is counted as refused,
under the names of the others present (exact while there is one). rclpy gives no publisher
identity per message (Jazzy), so the counts are of samples, not of senders.
"""
from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass

from wip_ros.wire import ERROR, OK, WARN  # noqa: F401 (the levels it reports)

# What the graph calls an endpoint whose node it has not discovered yet (for a moment after a
# participant appears): not yet known to be the controller or another node.
UNKNOWN_NODE = "_NODE_NAME_UNKNOWN_"
LOOK_PERIOD_S = 0.01    # accept's graph reads, at most this often [s]


def qualify(name: str, namespace: str) -> str:
    """Return a node name as the graph reports it: /namespace/name ('' stays '')."""
    if not name or name.startswith("/"):
        return name
    return namespace.rstrip("/") + "/" + name


@dataclass(frozen=True)
class Endpoint:
    node: str           # fully qualified node name
    gid: str            # the endpoint's GID, hex
    contract: bool      # offers the command contract: DDS delivers its samples to the plant


class CommandGuard:
    def __init__(self, controller: str):
        self.controller = controller          # fully qualified; '' = every publisher is taken
        self.others: dict[str, Endpoint] = {}  # gid -> a publisher that is not the controller
        self.controller_present = False
        self.unidentified = False             # a contract publisher whose node is not known yet
        self.refused: Counter = Counter()     # samples of other publishers, by their names
        # samples taken while only others offered the contract
        self.not_controller = 0
        self._seen = self._taken = self._counted = 0   # since the monitor matched everyone
        self._look_t = -math.inf              # when accept may next read the graph

    @property
    def open(self) -> bool:
        return not self.controller

    def _absent(self) -> bool:
        return not (self.open or self.controller_present or self.unidentified)

    def endpoints(self, found: list[Endpoint]) -> tuple[list[Endpoint], list[Endpoint]]:
        """Return the command topic's publishers now: (those that appeared, those that went)."""
        self.controller_present = any(e.node == self.controller for e in found)
        self.unidentified = any(UNKNOWN_NODE in e.node and e.contract for e in found)
        now = {e.gid: e for e in found if e.node != self.controller and UNKNOWN_NODE not in e.node}
        if self.open:
            now = {}
        came = [e for g, e in now.items() if g not in self.others]
        went = [e for g, e in self.others.items() if g not in now]
        self.others = now
        return came, went

    @property
    def watching(self) -> bool:
        """Whether the open monitor subscription is needed (another publisher is present)."""
        return bool(self.others)

    def accept(self, look: Callable[[], object] | None = None, now: float = 0.0) -> bool:
        """Take or refuse a sample on the bound subscription.

        It is taken unless the controller is absent (then whoever offered the contract is not
        the controller). The graph is read periodically, so the controller's first command can
        come before the guard has seen it: a sample from an absent controller makes the guard
        read the graph first (``look``, which calls :meth:`endpoints`), at most every
        LOOK_PERIOD_S of ``now`` [s], so that a stranger's flood does not cost a graph query
        per message.
        """
        if self._absent() and look is not None and now >= self._look_t:
            self._look_t = now + LOOK_PERIOD_S
            look()
        if self._absent():
            self.not_controller += 1
            return False
        self._taken += 1
        return True

    def seen(self) -> None:
        """Count a sample on the monitor subscription."""
        self._seen += 1

    def settle(self, monitor_matched: bool) -> None:
        """Count the samples refused since the last call.

        Until the monitor is matched with every publisher the two counts do not cover the same
        samples: they restart.
        """
        if not (self.watching and monitor_matched):
            self._seen = self._taken = self._counted = 0
            return
        new = self._seen - self._taken - self._counted
        if new > 0:
            self.refused[self._names()] += new
            self._counted += new

    def _names(self) -> str:
        return ",".join(sorted({e.node for e in self.others.values()}))

    def status(self) -> tuple[int, str, dict]:
        values = {"command.controller": self.controller or "(any)",
                  "command.controller_present": self.controller_present,
                  "command.other_publishers": self._names(),
                  "command.taken_without_controller": self.not_controller}
        values.update({f"command.refused.{k}": v for k, v in self.refused.items()})
        if self.open:
            return OK, "commands from any publisher", values
        if not self.others:
            return OK, f"commands from {self.controller}", values
        parts = []
        for e in sorted(self.others.values(), key=lambda e: e.node):
            if e.contract:
                parts.append(f"{e.node} offers the command contract (is it another controller? "
                             f"its commands cannot be told apart from {self.controller}'s)")
            else:
                refused = sum(v for k, v in self.refused.items() if e.node in k.split(","))
                parts.append(f"{e.node} publishes commands (refused: {refused})")
        return ERROR, "other command publisher: " + "; ".join(parts), values
