"""What wip-record says when writing its bag failed: /diagnostics, and how far the bag goes.

The failure is published as ERROR on /diagnostics (status "wip_recorder: bag"), and the
recorder's last line names the bag, the cause and the last instant the bag holds: the
header stamp of its last /wip/true_state (or /clock, or any stamped topic) message, which
in lockstep is the plant's simulated time, and the receive time of its last message.
A JSON summary line (wip_ros.contract.SUMMARY_PREFIX) gives wip-bringup the same.
"""
from __future__ import annotations

import json
import time
from pathlib import Path

from wip_ros.contract import SUMMARY_PREFIX

DIAG_NAME = "wip_recorder: bag"
# Topics whose header stamp tells how far the bag holds the run, best first.
STAMP_TOPICS = ("/wip/true_state", "/clock")
# Seconds to wait for a /diagnostics subscriber to match the publisher made at the fault: a
# disk that fills in the first second can fail before discovery has matched the readers.
MATCH_WAIT = 3.0


def publish_failure(node, bag: str, cause: str) -> None:
    """Publish ERROR on /diagnostics (a publisher made now: none exists while all is well)."""
    from wip_ros import contract
    from wip_ros.convert import ERROR, diagnostics_msg

    from diagnostic_msgs.msg import DiagnosticArray
    pub = node.create_publisher(DiagnosticArray, contract.DIAGNOSTICS, 10)
    end = time.monotonic() + MATCH_WAIT
    while pub.get_subscription_count() == 0 and time.monotonic() < end:
        time.sleep(0.02)
    msg = diagnostics_msg(time.time(), DIAG_NAME, ERROR, f"recording failed: {cause}",
                          {"bag": bag, "cause": cause})
    pub.publish(msg)
    # The process goes on to close the bag and exit: the ERROR must have reached the readers.
    from rclpy.duration import Duration
    pub.wait_for_all_acked(Duration(seconds=MATCH_WAIT))


def held_until(bag: str | Path) -> dict:
    """How far the (closed) bag holds the run: messages, last stamp, last receive time."""
    from rosbags.rosbag2 import Reader

    from .bagio import stamp_reader
    out = {"messages": 0, "until_stamp_s": None, "until_topic": None, "until_receive_s": None}
    with Reader(bag) as r:
        out["messages"] = r.message_count
        if not r.message_count:
            return out
        out["until_receive_s"] = r.end_time / 1e9
        conns = sorted((c for c in r.connections if c.msgcount and stamp_reader(c.msgtype)),
                       key=lambda c: (STAMP_TOPICS.index(c.topic) if c.topic in STAMP_TOPICS
                                      else len(STAMP_TOPICS), c.topic))
        if not conns:
            return out
        c = conns[0]
        read = stamp_reader(c.msgtype)
        last = None
        for _c, _t, data in r.messages(connections=[c], start=r.end_time - 5 * 10**9):
            last = read(data)
        out["until_stamp_s"] = None if last is None else last / 1e9
        out["until_topic"] = c.topic
    return out


def failure_lines(bag: str, cause: str, held: dict | None) -> list[str]:
    """Return the recorder's last lines after a failure: one to read, one for wip-bringup."""
    if held is None:
        where = "the bag could not be read back"
    else:
        stamp = (f"{held['until_topic']} stamp {held['until_stamp_s']:.6f} s"
                 if held["until_stamp_s"] is not None else "no stamped message")
        recv = (time.strftime("%Y-%m-%d %H:%M:%S", time.gmtime(held["until_receive_s"]))
                + " UTC" if held["until_receive_s"] else "-")
        where = (f"the bag holds {held['messages']} messages, up to {stamp} "
                 f"(received {recv})")
    text = f"wip-record: FAILED: {bag}: {cause}; {where}"
    summary = {"node": "wip_recorder", "failed": cause, "bag": bag, **(held or {})}
    return [text, SUMMARY_PREFIX + json.dumps(summary)]
