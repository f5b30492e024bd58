"""What wip-foxglove decides without DDS: channels from the graph, who holds them, counters.

``ChannelBook.diff`` turns each look at the ROS graph into the channels to open and to close;
``subscribe`` / ``unsubscribe`` / ``client_gone`` count the clients holding a channel, so the
node makes a DDS subscription on the first holder and destroys it with the last;
``admit`` / ``leave`` enforce the client limit (wip_foxglove.gate asks); ``sdk_event``
classifies the Foxglove SDK's log records (bad client input, abrupt disconnects).
test/test_foxglove_book.py checks it alone.
"""
from __future__ import annotations

import re
from collections import Counter
from dataclasses import dataclass, field
from typing import Iterable, Sequence

# The suite's topics (the recorder's default, wip_tools.record.DEFAULT_INCLUDE).
DEFAULT_INCLUDE = r"^/wip(/|$)|^/clock$|^/diagnostics$"
ALWAYS_EXCLUDED = ("/rosout", "/parameter_events")

# The SDK's log records that say what a client did wrong (foxglove.websocket.* loggers),
# first match first: one record can hold an error's name inside another's.
_SDK_EVENTS = (("Invalid message from", "invalid_message"),
               ("Connection reset without closing handshake", "reset_mid_connection"),
               ("Error receiving from client", "receive_error"),
               ("Error sending message to client", "send_error"),
               ("Connection closed with error", "closed_with_error"),
               ("Registered client", "sdk_client_registered"),
               ("Unregistered client", "sdk_client_unregistered"))
# A client gone without the closing handshake. Which record says so is a race: the SDK's
# read finds the stream ended (a reset) or failing, or its write to the client fails first
# (the relay's close of a connection with unread data is a TCP reset).
ABRUPT = ("reset_mid_connection", "receive_error", "send_error", "closed_with_error")


@dataclass
class Channel:
    topic: str
    msgtype: str
    holders: set = field(default_factory=set)       # client ids subscribed to it


class ChannelBook:
    """The channels served, their holders and the server's counters.

    include / exclude: regexes on topic names; max_clients: connections admitted at once.
    """

    def __init__(self, include: str = DEFAULT_INCLUDE, exclude: str | None = None,
                 max_clients: int = 4):
        if max_clients < 1:
            raise ValueError(f"max_clients must be >= 1, not {max_clients}")
        self.include = re.compile(include)
        self.exclude = re.compile(exclude) if exclude else None
        self.max_clients = max_clients
        self.channels: dict[str, Channel] = {}
        self.refused: dict[str, str] = {}            # topic -> why it is not served
        self.clients = 0
        self.counts: Counter = Counter()

    def wanted(self, topic: str) -> bool:
        if topic in ALWAYS_EXCLUDED or (self.exclude and self.exclude.search(topic)):
            return False
        return self.include.search(topic) is not None

    # -- the graph -------------------------------------------------------------------------
    def diff(self, graph: Iterable[tuple[str, Sequence[str]]]
             ) -> tuple[list[tuple[str, str]], list[str], list[tuple[str, str]]]:
        """Return (opened, closed, newly refused) for one look at the graph.

        graph: (topic, types) as get_topic_names_and_types gives them, topics with publishers
        only (a topic with subscribers alone carries no data). A topic of several types is
        refused (a channel has one schema) until it has one again; a topic whose type
        changed is closed and opened again.
        """
        seen = {}
        for topic, types in graph:
            if self.wanted(topic):
                seen[topic] = tuple(types)
        opened, closed, refused = [], [], []
        for topic, ch in list(self.channels.items()):
            types = seen.get(topic)
            if types is None or types != (ch.msgtype,):
                closed.append(topic)
                del self.channels[topic]
        for topic in list(self.refused):
            if topic not in seen or len(seen[topic]) == 1:
                del self.refused[topic]
        for topic, types in sorted(seen.items()):
            if topic in self.channels or topic in self.refused:
                continue
            if len(types) != 1:
                self.refuse(topic, f"published with several types {list(types)}")
                refused.append((topic, self.refused[topic]))
                continue
            self.channels[topic] = Channel(topic, types[0])
            opened.append((topic, types[0]))
        self.counts["channels_opened"] += len(opened)
        self.counts["channels_closed"] += len(closed)
        return opened, closed, refused

    def refuse(self, topic: str, why: str) -> None:
        """Serve no channel for topic (until the graph changes it); drop one already open."""
        self.channels.pop(topic, None)
        self.refused[topic] = why
        self.counts["topics_refused"] += 1

    # -- subscriptions ---------------------------------------------------------------------
    def subscribe(self, client: int, topic: str) -> bool:
        """Record client's subscription; True when it is the first (make the DDS one)."""
        ch = self.channels.get(topic)
        if ch is None:
            self.counts["subscribe_unknown_channel"] += 1
            return False
        first = not ch.holders
        ch.holders.add(client)
        self.counts["client_subscriptions"] += 1
        return first

    def unsubscribe(self, client: int, topic: str) -> bool:
        """Drop client's subscription; True when it was the last (destroy the DDS one)."""
        ch = self.channels.get(topic)
        if ch is None or client not in ch.holders:
            return False
        ch.holders.discard(client)
        return not ch.holders

    def held(self) -> list[str]:
        """Return the topics some client holds: those that need a DDS subscription."""
        return sorted(t for t, ch in self.channels.items() if ch.holders)

    # -- clients ---------------------------------------------------------------------------
    def admit(self) -> bool:
        """Admit one more connection, or refuse it (counted) at the limit."""
        if self.clients >= self.max_clients:
            self.counts["clients_refused"] += 1
            return False
        self.clients += 1
        self.counts["clients_admitted"] += 1
        return True

    def leave(self, why: str = "closed") -> None:
        self.clients = max(0, self.clients - 1)
        self.counts[f"clients_{why}"] += 1

    # -- the SDK's log ---------------------------------------------------------------------
    def sdk_event(self, message: str) -> str | None:
        """Count and return the kind of one of the SDK's log messages, None if not one."""
        for needle, kind in _SDK_EVENTS:
            if needle in message:
                self.counts[kind] += 1
                return kind
        return None

    def summary(self) -> dict:
        return {"channels": len(self.channels), "held": self.held(), "clients": self.clients,
                "refused_topics": dict(self.refused), **dict(sorted(self.counts.items()))}
