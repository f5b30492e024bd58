"""wip-play: replay a rosbag2 bag's topics (MCAP or sqlite3).

For example, recorded sensors into the observer.

Publishes the stored CDR bytes unchanged (raw), in the bag's time order, spaced as
recorded divided by --rate, each topic with the QoS its recorded publishers offered
(reliable / transient-local only if all of them were; --reliable forces reliable).
--topics selects topics, --remap OLD:=NEW renames them, --clock HZ also publishes
/clock with the bag time (for nodes with use_sim_time), --wait-subscribers N waits until
every replayed topic has N subscribers before the first message (so a node started
alongside misses nothing).

Lockstep replay (--step-reply TOPIC --step-topics T1 T2 ...): once one message of each
step topic has been published, wait until the node under test answers on TOPIC (at most
--reply-timeout s) before going on. A node whose subscriptions keep only the last few
messages (KEEP_LAST) then cannot be outrun by the replay, whatever the machine's load:
the recorded lockstep run is reproduced message for message. Time spacing (--rate) is
not applied in this mode.
"""
from __future__ import annotations

import argparse
import signal
import sys
import math
import time

from wip_core.harness.cli import EXIT_CODES


def parse_remaps(items) -> dict[str, str]:
    out = {}
    for it in items or ():
        if ":=" not in it:
            raise ValueError(f"--remap {it!r}: expected OLD:=NEW")
        old, new = it.split(":=", 1)
        if not old.startswith("/") or not new.startswith("/"):
            raise ValueError(f"--remap {it!r}: topic names must be absolute (start with /)")
        out[old] = new
    return out


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="wip-play", description=__doc__, epilog=EXIT_CODES,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("bag", help="bag folder (with metadata.yaml; see wip-bag-recover)")
    ap.add_argument("--topics", nargs="+", default=None, metavar="TOPIC",
                    help="replay only these topics (bag names, before remapping)")
    ap.add_argument("--remap", nargs="+", default=[], metavar="OLD:=NEW")
    ap.add_argument("--rate", type=float, default=1.0,
                    help="playback speed factor (0: as fast as possible)")
    ap.add_argument("--clock", type=float, default=0.0, metavar="HZ",
                    help="publish /clock with the bag time at this rate (0: no clock)")
    ap.add_argument("--reliable", action="store_true",
                    help="offer reliable QoS on every topic (lossless replay into reliable "
                         "subscribers)")
    ap.add_argument("--keep-all", action="store_true", help="KEEP_ALL publisher history")
    ap.add_argument("--wait-subscribers", type=int, default=0, metavar="N",
                    help="wait until every replayed topic has N subscribers")
    ap.add_argument("--wait-timeout", type=float, default=30.0)
    ap.add_argument("--delay", type=float, default=0.0, help="seconds to wait before playing")
    ap.add_argument("--linger", type=float, default=0.5,
                    help="seconds to keep the publishers up after the last message")
    ap.add_argument("--step-reply", default=None, metavar="TOPIC",
                    help="lockstep replay: wait for one message on TOPIC per step")
    ap.add_argument("--step-topics", nargs="+", default=None, metavar="TOPIC",
                    help="lockstep replay: a step is one message of each of these bag topics")
    ap.add_argument("--reply-timeout", type=float, default=2.0)
    ap.add_argument("--order", choices=("received", "stamp"), default=None,
                    help="message order: as received by the recorder (bag time; default) or by "
                         "header stamp (default with --step-reply: a recorder's receive order "
                         "across topics need not be the order of the events)")
    ap.add_argument("--node-name", default="wip_player")
    return ap


def check_args(args) -> dict[str, str]:
    """Return the remaps; ValueError naming the option that is wrong."""
    remaps = parse_remaps(args.remap)
    for option in ("rate", "clock", "wait_timeout", "delay", "linger", "reply_timeout"):
        v = getattr(args, option)
        if not (v >= 0 and math.isfinite(v)):
            raise ValueError(f"--{option.replace('_', '-')} {v!r}: a finite number >= 0")
    if args.wait_subscribers < 0:
        raise ValueError(f"--wait-subscribers {args.wait_subscribers}: an integer >= 0")
    if bool(args.step_reply) != bool(args.step_topics):
        raise ValueError("--step-reply and --step-topics go together")
    return remaps


def open_bag(args):
    """Return (reader, the connections to replay); SystemExit(2) saying why not."""
    from rosbags.rosbag2 import Reader
    from rosbags.rosbag2.errors import ReaderError

    try:
        reader = Reader(args.bag)
        reader.open()
    except (ReaderError, OSError) as e:
        raise SystemExit(f"wip-play: cannot open {args.bag}: {e} (a bag left by a killed "
                         "recorder needs wip-bag-recover first)") from e
    conns = [c for c in reader.connections if args.topics is None or c.topic in args.topics]
    missing = ((set(args.topics or ()) | set(args.step_topics or ()))
               - {c.topic for c in reader.connections})
    step = set(args.step_topics or ())
    error = (f"not in the bag: {sorted(missing)}" if missing else
             f"--step-topics {sorted(step)} must be replayed topics"
             if not step <= {c.topic for c in conns} else None)
    if error:
        reader.close()
        raise SystemExit(f"wip-play: {error}")
    return reader, conns


def ordered(reader, conns, order: str):
    """Return the bag's messages (connection, bag time, bytes) as received or by stamp."""
    messages = reader.messages(connections=conns)
    if order != "stamp":
        return messages
    from .bagio import stamp_reader
    stampers = {c.id: stamp_reader(c.msgtype) for c in conns}
    keyed = []
    for k, (conn, ts, data) in enumerate(messages):
        f = stampers[conn.id]
        keyed.append(((f(data) if f else ts), k, conn, ts, bytes(data)))
    keyed.sort(key=lambda x: (x[0], x[1]))
    return [(c, t, d) for _s, _k, c, t, d in keyed]


class Player:
    """The replaying node: a raw publisher per connection, /clock, the lockstep replies."""

    def __init__(self, args, conns, remaps, stop: dict):
        import rclpy
        from rclpy.qos import ReliabilityPolicy
        from rosgraph_msgs.msg import Clock

        from .bagio import import_msg_class, qos_from_rosbags

        self.args, self.remaps, self.stop, self.Clock = args, remaps, stop, Clock
        self.node = node = rclpy.create_node(args.node_name)
        self.pubs, self.counts = {}, {}
        for c in conns:
            name = remaps.get(c.topic, c.topic)
            qos = qos_from_rosbags(c.ext.offered_qos_profiles, keep_all=args.keep_all)
            if args.reliable:
                qos.reliability = ReliabilityPolicy.RELIABLE
            self.pubs[c.id] = node.create_publisher(import_msg_class(c.msgtype), name, qos)
            self.counts[name] = 0
            node.get_logger().info(f"{c.topic} -> {name} [{c.msgtype}] "
                                   f"reliability={qos.reliability.name} "
                                   f"durability={qos.durability.name}")
        self.clock_pub = node.create_publisher(Clock, "/clock", 10) if args.clock > 0 else None
        self.replies = self.timeouts = 0
        self.executor = None
        self.step = set(args.step_topics or ())
        self.pending = set(self.step)

    def on_reply(self, _data) -> None:
        self.replies += 1

    def listen_for_replies(self) -> bool:
        """Lockstep replay: subscribe to --step-reply once it appears; False if it does not."""
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

        from .bagio import import_msg_class
        args, node = self.args, self.node
        t_end = time.monotonic() + args.wait_timeout
        while (rtype := dict(node.get_topic_names_and_types()).get(args.step_reply)) is None:
            if time.monotonic() > t_end:
                print(f"wip-play: {args.step_reply} did not appear", file=sys.stderr)
                return False
            time.sleep(0.05)
        node.create_subscription(
            import_msg_class(rtype[0]), args.step_reply, self.on_reply,
            QoSProfile(depth=1000, history=HistoryPolicy.KEEP_ALL,
                       reliability=ReliabilityPolicy.RELIABLE), raw=True)
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(node)
        return True

    def wait_for_subscribers(self) -> bool:
        args, n = self.args, self.args.wait_subscribers
        t_end = time.monotonic() + args.wait_timeout
        while (any(p.get_subscription_count() < n for p in self.pubs.values())
               or (self.executor is not None
                   and self.node.count_publishers(args.step_reply) < 1)):
            if time.monotonic() > t_end or self.stop["reason"]:
                print("wip-play: subscribers did not appear in time", file=sys.stderr)
                return False
            time.sleep(0.02)
        return True

    def publish_clock(self, t_bag_ns) -> None:
        msg = self.Clock()
        msg.clock.sec, msg.clock.nanosec = divmod(int(t_bag_ns), 10**9)
        self.clock_pub.publish(msg)

    def play(self, messages, t_bag0: int) -> None:
        args, clock_pub = self.args, self.clock_pub
        t_wall0, next_clock = time.monotonic(), 0.0
        for conn, ts, data in messages:
            if self.stop["reason"]:
                break
            if self.executor is None and args.rate > 0:
                due = t_wall0 + (ts - t_bag0) / 1e9 / args.rate
                while True:
                    now = time.monotonic()
                    if clock_pub is not None and now >= next_clock:
                        bag_now = t_bag0 + (now - t_wall0) * args.rate * 1e9
                        self.publish_clock(min(bag_now, ts))
                        next_clock = now + 1.0 / args.clock
                    if now >= due or self.stop["reason"]:
                        break
                    wait = due - now
                    if clock_pub is not None:
                        wait = min(wait, max(next_clock - now, 0.0))
                    time.sleep(min(wait, 0.05))
            elif self.executor is None and clock_pub is not None:
                self.publish_clock(ts)
            self.pubs[conn.id].publish(data)
            self.counts[self.remaps.get(conn.topic, conn.topic)] += 1
            if self.executor is not None and conn.topic in self.pending:
                self.pending.discard(conn.topic)
                if not self.pending:
                    self.pending = set(self.step)
                    self.await_reply()

    def await_reply(self) -> None:
        """Lockstep replay: spin until the node under test answers the step, or times out."""
        want = self.replies + 1
        t_end = time.monotonic() + self.args.reply_timeout
        while self.replies < want and time.monotonic() < t_end and not self.stop["reason"]:
            self.executor.spin_once(timeout_sec=0.01)
        if self.replies < want:
            self.timeouts += 1

    def linger(self) -> None:
        from rclpy.duration import Duration
        for p in self.pubs.values():
            # Reliable: wait until every subscriber has acknowledged what was sent.
            p.wait_for_all_acked(Duration(seconds=max(self.args.linger, 0.0) + 5.0))
        if self.args.linger > 0:
            time.sleep(self.args.linger)

    def report(self) -> None:
        args, stop = self.args, self.stop
        print(f"wip-play: {sum(self.counts.values())} messages from {args.bag}"
              + (f" (stopped: {stop['reason']})" if stop["reason"] else "")
              + (f"; lockstep steps answered {self.replies}, unanswered {self.timeouts}"
                 if args.step_reply else ""))
        for name, n in sorted(self.counts.items()):
            print(f"  {name}: {n}")


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        remaps = check_args(args)
    except ValueError as e:
        print(f"wip-play: {e}", file=sys.stderr)
        return 2
    try:
        reader, conns = open_bag(args)
    except SystemExit as e:
        print(e, file=sys.stderr)
        return 2

    import rclpy
    from rclpy.signals import SignalHandlerOptions

    stop = {"reason": None}

    def on_signal(signum, _frame):
        stop["reason"] = signal.Signals(signum).name

    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    player = None
    try:
        player = Player(args, conns, remaps, stop)
        if args.step_reply and not player.listen_for_replies():
            return 1
        if args.wait_subscribers > 0 and not player.wait_for_subscribers():
            return 1
        if args.delay > 0:
            time.sleep(args.delay)
        order = args.order or ("stamp" if args.step_reply else "received")
        player.play(ordered(reader, conns, order), reader.start_time)
        if not stop["reason"]:
            player.linger()
    finally:
        reader.close()
        if player is not None:
            player.node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    player.report()
    return 0


if __name__ == "__main__":
    sys.exit(main())
