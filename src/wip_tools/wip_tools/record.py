"""wip-record: record the suite's topics into a rosbag2 bag (MCAP by default, or sqlite3).

Raw (serialized) subscriptions: the CDR bytes go into the bag as they arrived, with each
topic's message definition, RIHS01 type hash and the QoS profiles its publishers offered
(metadata.yaml, and the MCAP channel metadata), so `ros2 bag info/play`, Foxglove,
PlotJuggler and the rosbags library read the bag.

A topic's bag connection (its metadata.yaml entry, MCAP channel) is written once its
publishers are known, since their offered profiles are part of it: a topic declared
TOPIC:TYPE is subscribed before any publisher exists, and its connection is added at its
first message, with every publisher the graph knows then; messages that arrive before the
graph shows a publisher wait in memory (they keep their receive time), so none is lost.

Topics: those given with --topics, or else every topic discovered that matches --include
(default: the suite's /wip/..., /clock, /diagnostics); --all takes every topic but
/rosout and /parameter_events. Discovery runs the whole time, so topics that appear late
are recorded from their first message.

Subscriptions match the publishers (as ros2 bag record does): reliable if every publisher
is, transient-local if every publisher is. --lockstep makes them KEEP_ALL so that nothing
a reliable publisher sent is dropped; a best-effort publisher cannot be made lossless and
is reported.

Ctrl-C / SIGTERM: drains what has arrived, closes the bag, writes metadata.yaml. A hard
kill (SIGKILL, power loss) leaves the storage file without metadata.yaml; every
--flush-period seconds the storage is made durable, so at most that much is lost, and
`wip-bag-recover BAG` rebuilds a complete bag from what is there.

Long runs: --max-bag-size BYTES and --max-bag-duration S split the bag into files
<bag>_0.mcap, <bag>_1.mcap, ... (as ros2 bag record); metadata.yaml lists them all and
readers take the folder as one bag. MCAP chunks are zstd-compressed (--chunk-compression
none: not compressed).

A failed write (disk full, I/O error, the bag removed) is noticed at the write or flush that
fails: the recorder logs one line naming the bag and the cause, publishes ERROR on
/diagnostics, drops its subscriptions (a lockstep loop no longer waits for it), closes what
it has as a valid bag (metadata.yaml for what is on disk; the chunk in flight is lost) and
exits with status 3 (a recorder that failed, as in every command's exit-code table).

Timestamps: the receive time on the recorder's clock (system time, or /clock with
--use-sim-time), as ros2 bag record stores them.
"""
from __future__ import annotations

import argparse
import math
import os
import re
import signal
import sys
import time

# Messages of a topic kept in memory while the graph shows none of its publishers; beyond
# this the topic is recorded without their QoS rather than held on to.
MAX_WAITING = 2000
DEFAULT_INCLUDE = r"^/wip(/|$)|^/clock$|^/diagnostics$"
ALWAYS_EXCLUDED = ("/rosout", "/parameter_events")


def build_parser() -> argparse.ArgumentParser:
    from wip_core.harness.cli import EXIT_CODES

    ap = argparse.ArgumentParser(prog="wip-record", description=__doc__, epilog=EXIT_CODES,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("-o", "--output", default=None,
                    help="bag folder to create (default: wip_bag_YYYYmmdd-HHMMSS)")
    ap.add_argument("-s", "--storage", default="mcap", choices=("mcap", "sqlite3"))
    ap.add_argument("--topics", nargs="+", default=None, metavar="TOPIC[:TYPE]",
                    help="record exactly these topics; TOPIC:pkg/msg/Type subscribes at once, "
                         "before any publisher exists (nothing of a run started later is "
                         "missed), plain TOPIC once it is discovered")
    ap.add_argument("--all", action="store_true",
                    help="every discovered topic except /rosout and /parameter_events")
    ap.add_argument("--include", default=DEFAULT_INCLUDE,
                    help="regex of topic names to record when neither --topics nor --all")
    ap.add_argument("--exclude", default=None, help="regex of topic names never recorded")
    ap.add_argument("--lockstep", action="store_true",
                    help="KEEP_ALL subscriptions: nothing from a reliable publisher is lost")
    ap.add_argument("--depth", type=int, default=1000,
                    help="subscription queue depth when not --lockstep")
    ap.add_argument("--discovery-period", type=float, default=0.2,
                    help="seconds between topic discovery passes")
    ap.add_argument("--flush-period", type=float, default=0.5,
                    help="seconds between making the storage durable (crash safety)")
    ap.add_argument("--max-bag-size", type=int, default=0, metavar="BYTES",
                    help="start a new file of the bag when this size is reached (0: one file)")
    ap.add_argument("--max-bag-duration", type=float, default=0.0, metavar="S",
                    help="start a new file of the bag after this many seconds of messages "
                         "(0: one file)")
    ap.add_argument("--chunk-compression", default="zstd", choices=("zstd", "none"),
                    help="MCAP chunk compression (sqlite3 is not compressed)")
    ap.add_argument("--duration", type=float, default=0.0,
                    help="stop after this many wall seconds (0: until Ctrl-C/SIGTERM)")
    ap.add_argument("--max-messages", type=int, default=0,
                    help="stop after this many messages in all (0: no limit)")
    ap.add_argument("--use-sim-time", action="store_true",
                    help="stamp messages with the /clock time instead of system time")
    ap.add_argument("--node-name", default="wip_recorder")
    return ap


class Recorder:
    """The recording node's logic; rclpy objects are made in start()."""

    def __init__(self, args):
        self.args = args
        self.declared: dict[str, str] = {}        # topic -> type given on the command line
        names = []
        for item in args.topics or ():
            name, sep, typ = item.partition(":")
            if sep:
                self.declared[name] = typ
            names.append(name)
        if args.topics:
            args.topics = names
        self.stop_reason: str | None = None
        self.bag = None
        self.subs: dict[str, object] = {}
        self.types: dict[str, str] = {}
        self.refused: dict[str, str] = {}
        self.total = 0
        self.incomplete_warned: set[str] = set()
        # Subscribed topics without a bag connection yet: messages received (receive time,
        # CDR) and the publishers last seen, declared at close if no message came.
        self.pending: dict[str, list[tuple[int, bytes]]] = {}
        self.last_offers: dict[str, list] = {}
        self.failure = None                       # the bagwrite.WriteFailed that stopped us

    # -- topic selection ----------------------------------------------------------------
    def wanted(self, topic: str) -> bool:
        a = self.args
        if a.exclude and re.search(a.exclude, topic):
            return False
        if a.topics:
            return topic in a.topics
        if topic in ALWAYS_EXCLUDED:
            return False
        if a.all:
            return True
        return re.search(a.include, topic) is not None

    def start(self, node) -> None:
        from wip_ros.rcl_raw import take_queued
        from wip_ros.runtime import wall_or_node_clock_ns
        from .bagwrite import CrashSafeWriter
        a = self.args
        self.node = node
        self._take_queued = take_queued
        # The node's clock builds Python objects per call (rclpy's Clock.now): a quarter of
        # the recorder's own work per message; the wall clock unless on sim time.
        self._now_ns = wall_or_node_clock_ns(node)
        self.bag = CrashSafeWriter(a.output, a.storage, a.chunk_compression, a.max_bag_size,
                                   a.max_bag_duration)
        for topic, msgtype in self.declared.items():
            self.subscribe(topic, msgtype, [])
        self.discover()
        self.timers = [node.create_timer(a.discovery_period, self.discover),
                       node.create_timer(a.flush_period, self.flush)]

    def flush(self) -> None:
        from .bagwrite import WriteFailed
        try:
            self.bag.flush()
        except WriteFailed as e:
            self.fault(e)

    def fault(self, e) -> None:
        """Say once that a write failed; stop gating the loop and stop writing."""
        if self.failure is not None:
            return
        self.failure = e
        self.stop_reason = "write failed"
        # First the subscriptions: a reliable reader that no longer takes its messages
        # would hold up every KEEP_ALL publisher of a lockstep loop.
        for topic in list(self.subs):
            self.node.destroy_subscription(self.subs.pop(topic))
        for t in self.timers:
            t.cancel()
        self.node.get_logger().error(f"recording to {self.args.output} failed: {e.cause}; "
                                     "recording stopped")
        from .record_status import publish_failure
        publish_failure(self.node, self.args.output, e.cause)

    def discover(self) -> None:
        from .bagwrite import WriteFailed
        if self.failure is not None:
            return
        try:
            self._discover()
        except WriteFailed as e:
            self.fault(e)

    def _discover(self) -> None:
        for topic, types in self.node.get_topic_names_and_types():
            if topic in self.refused or not self.wanted(topic):
                continue
            if topic in self.subs:
                if topic not in self.bag.connections:
                    self.try_connect(topic, at_close=False)
                continue
            if len(types) != 1:
                self._refuse(topic, f"published with several types {types}")
                continue
            infos = self.node.get_publishers_info_by_topic(topic)
            if not infos:
                continue   # only subscribers so far: wait for a publisher's QoS
            self.subscribe(topic, types[0], infos)

    def try_connect(self, topic: str, at_close: bool) -> None:
        """Add the connection of a subscribed topic once its publishers are known.

        Before the first message only the publishers are remembered: more may appear before
        the run starts (several nodes publish /diagnostics), and the connection takes the
        profiles of all publishers known when it is written. At the first message, or at
        close, it is written and the waiting messages go into the bag.
        """
        infos = self.node.get_publishers_info_by_topic(topic)
        if infos:
            self.last_offers[topic] = infos
        waiting = self.pending.get(topic)
        if not waiting and not at_close:
            return
        if not infos:
            infos = self.last_offers.get(topic, [])
            if not infos and not at_close and len(waiting) < MAX_WAITING:
                return      # data before the graph shows its publisher: wait for it
            if not infos and not waiting:
                return      # never published: not in the bag (as ros2 bag record)
        if not infos:
            self.node.get_logger().warning(
                f"{topic}: no publisher in the ROS graph (a plain DDS writer?); recorded "
                "without offered QoS profiles")
        from .bagwrite import WriteFailed
        try:
            self.add_connection(topic, infos)
            waiting = self.pending.pop(topic, [])
            if topic in self.bag.connections:
                for ts, data in waiting:
                    self.bag.write(topic, ts, data)
            elif waiting:
                self.total -= len(waiting)     # refused (type mismatch): not recorded
        except WriteFailed as e:
            self.fault(e)

    def finish(self) -> None:
        """Before the bag closes: connections for the topics still without one."""
        if self.failure is not None:
            return
        for topic in list(self.subs):
            if topic not in self.bag.connections and topic not in self.refused:
                try:
                    self.try_connect(topic, at_close=True)
                except Exception as e:  # noqa: BLE001 - the graph may be gone at shutdown
                    self.node.get_logger().error(f"{topic}: {e}")

    def subscribe(self, topic: str, msgtype: str, infos) -> None:
        """Subscribe to topic; with its publishers' endpoint infos, add its connection too."""
        from .bagio import UnknownType, ensure_type, import_msg_class
        try:
            ensure_type(msgtype)
            cls = import_msg_class(msgtype)
        except UnknownType as e:
            self._refuse(topic, str(e))
            return
        self.types[topic] = msgtype
        qos = self.subscription_qos(topic, [i.qos_profile for i in infos])
        self.subs[topic] = self.node.create_subscription(
            cls, topic, self._callback(topic, cls), qos, raw=True)
        if infos:
            self.add_connection(topic, infos)
        self.node.get_logger().info(
            f"recording {topic} [{msgtype}] reliability={qos.reliability.name} "
            f"durability={qos.durability.name} history={qos.history.name}")

    def add_connection(self, topic: str, infos) -> None:
        """Add the bag's connection, with the QoS the publishers infos (endpoint infos) offer."""
        from .bagio import qos_to_rosbags
        for i in infos:
            if i.topic_type != self.types[topic]:
                self._refuse(topic, f"published as {i.topic_type}, declared {self.types[topic]}")
                self.node.destroy_subscription(self.subs.pop(topic))
                return
        from rclpy.qos import ReliabilityPolicy
        sub_reliable = self.subs[topic].qos_profile.reliability == ReliabilityPolicy.RELIABLE
        if sub_reliable and any(i.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT
                                for i in infos):
            self.node.get_logger().error(
                f"{topic}: a best-effort publisher cannot reach this reliable subscription "
                "(declared before discovery with --lockstep); its messages are not recorded")
        self.bag.add_topic(topic, self.types[topic],
                           [qos_to_rosbags(i.qos_profile) for i in infos])
        self.node.get_logger().info(
            f"{topic}: bag connection with the profiles of {len(infos)} publisher(s)")

    def subscription_qos(self, topic: str, offered):
        from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
        if offered:
            reliable = all(q.reliability == ReliabilityPolicy.RELIABLE for q in offered)
            latched = all(q.durability == DurabilityPolicy.TRANSIENT_LOCAL for q in offered)
        else:
            # Declared before any publisher: lockstep means reliable publishers (all ours);
            # otherwise best effort, which every publisher matches.
            reliable, latched = bool(self.args.lockstep), False
        if self.args.lockstep and not reliable and topic not in self.incomplete_warned:
            self.incomplete_warned.add(topic)
            self.node.get_logger().warning(
                f"--lockstep: {topic} has a best-effort publisher; its messages can be lost "
                "in transport and the bag cannot be guaranteed complete for it")
        return QoSProfile(
            history=HistoryPolicy.KEEP_ALL if self.args.lockstep else HistoryPolicy.KEEP_LAST,
            depth=max(self.args.depth, 1),
            reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
            durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)

    def _refuse(self, topic: str, why: str) -> None:
        self.refused[topic] = why
        self.node.get_logger().error(f"not recording {topic}: {why}")

    def _callback(self, topic: str, cls):
        from .bagwrite import WriteFailed
        now_ns = self._now_ns

        def cb(data: bytes) -> None:
            # The executor hands over one message per wake-up, at a cost several times the
            # write's: the rest of the topic's queue is taken here, so that a recorder that
            # fell behind (a lockstep loop waits for it) catches up in one wake-up.
            while data is not None:
                if self.bag.closed or self.failure is not None or (
                        self.args.max_messages and self.total >= self.args.max_messages):
                    return
                now = now_ns()
                if topic not in self.bag.connections:
                    if topic in self.refused:
                        return
                    self.pending.setdefault(topic, []).append((now, bytes(data)))
                    self.total += 1
                    self.try_connect(topic, at_close=False)
                else:
                    try:
                        self.bag.write(topic, now, data)
                    except WriteFailed as e:
                        self.fault(e)
                        return
                    self.total += 1
                if self.args.max_messages and self.total >= self.args.max_messages:
                    self.stop_reason = f"{self.total} messages"
                data = self._take(topic, cls)
        return cb

    def _take(self, topic: str, cls):
        """Return the next queued message of topic (CDR bytes), or None."""
        sub = self.subs.get(topic)
        return None if sub is None else self._take_queued(sub, cls)

    def summary(self) -> str:
        import resource
        ru = resource.getrusage(resource.RUSAGE_SELF)
        lines = [f"wip-record: {self.args.output} ({self.args.storage}), {self.total} messages, "
                 f"cpu {ru.ru_utime + ru.ru_stime:.2f} s"]
        for topic, n in sorted(self.bag.counts.items()):
            lines.append(f"  {topic}: {n}")
        for topic, why in sorted(self.refused.items()):
            lines.append(f"  {topic}: NOT RECORDED ({why})")
        return "\n".join(lines)


def check_args(args) -> str | None:
    """Return what is wrong with the arguments (one line), before anything starts."""
    for name in ("discovery_period", "flush_period"):
        v = getattr(args, name)
        if not (v > 0 and math.isfinite(v)):
            return f"--{name.replace('_', '-')} {v!r}: a finite number of seconds > 0"
    for name in ("max_bag_size", "max_bag_duration"):
        v = getattr(args, name)
        if not (v >= 0 and math.isfinite(v)):
            return f"--{name.replace('_', '-')} {v!r}: a finite number >= 0 (0: no split)"
    if not (args.duration >= 0 and math.isfinite(args.duration)):
        return f"--duration {args.duration!r}: a finite number of seconds >= 0 (0: until Ctrl-C)"
    if args.max_messages < 0:
        return f"--max-messages {args.max_messages}: an integer >= 0 (0: no limit)"
    if args.depth < 1:
        return f"--depth {args.depth}: an integer >= 1"
    for option in ("include", "exclude"):
        pattern = getattr(args, option)
        if pattern is not None:
            try:
                re.compile(pattern)
            except re.error as e:
                return f"--{option} {pattern!r} is not a regular expression: {e}"
    from .bagio import UnknownType, ensure_type, import_msg_class
    for item in args.topics or ():
        name, sep, typ = item.partition(":")
        if not name.startswith("/"):
            return f"--topics {item!r}: a topic name starts with '/'"
        if not sep:
            continue
        try:
            import_msg_class(typ)
        except UnknownType:
            return f"--topics {item!r}: no message type {typ!r} (as pkg/msg/Name, e.g. " \
                   "sensor_msgs/msg/Imu)"
        try:
            ensure_type(typ)
        except UnknownType as e:
            return f"--topics {item!r}: {e}"
    return None


def main(argv=None) -> int:
    from wip_core import params
    from wip_core.harness.cli import output_folder

    args = build_parser().parse_args(argv)
    why = check_args(args)
    if why:
        print(f"wip-record: {why}", file=sys.stderr)
        return 2
    if args.output is None:
        args.output = time.strftime("wip_bag_%Y%m%d-%H%M%S")
    if os.path.exists(args.output):
        print(f"wip-record: {args.output} exists already; not overwriting", file=sys.stderr)
        return 2
    try:
        output_folder(args.output, "wip-record", "--output")
    except params.ParameterError as e:
        print(f"wip-record: {e}", file=sys.stderr)
        return 2

    import rclpy
    from rclpy.parameter import Parameter
    from wip_ros.runtime import make_executor, spin_slice
    from rclpy.signals import SignalHandlerOptions

    rec = Recorder(args)

    def on_signal(signum, _frame):
        rec.stop_reason = signal.Signals(signum).name

    rclpy.init(args=None, signal_handler_options=SignalHandlerOptions.NO)
    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    # No parameter services: the executor builds its wait set for every message, and six
    # services in it cost the recorder more than the write (use_sim_time is --use-sim-time).
    node = rclpy.create_node(args.node_name, start_parameter_services=False,
                             parameter_overrides=[
                                 Parameter("use_sim_time", value=bool(args.use_sim_time))])
    executor = make_executor()
    executor.add_node(node)
    from .bagwrite import WriteFailed
    try:
        try:
            rec.start(node)
        except WriteFailed as e:
            print(f"wip-record: cannot record to {args.output}: {e.cause}", file=sys.stderr)
            return 3
        print(f"wip-record: recording to {args.output} ({args.storage})", flush=True)
        t_end = time.monotonic() + args.duration if args.duration > 0 else None
        while rec.stop_reason is None:
            spin_slice(executor, 0.05)
            if t_end is not None and time.monotonic() >= t_end:
                rec.stop_reason = f"{args.duration:g} s"
        # Drain what DDS has delivered already, then close.
        t_drain = time.monotonic() + 0.3
        while rec.failure is None and time.monotonic() < t_drain and (
                not args.max_messages or rec.total < args.max_messages):
            spin_slice(executor, 0.02)
        if rec.bag is not None:
            rec.finish()
            try:
                rec.bag.close()
            except WriteFailed as e:
                rec.fault(e)
    finally:
        if rec.bag is not None and not rec.bag.closed:
            try:
                rec.bag.close()
            except WriteFailed as e:
                rec.failure = rec.failure or e
        executor.shutdown()
        node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    print(rec.summary(), flush=True)
    if rec.failure is not None:
        from .record_status import failure_lines, held_until
        try:
            held = held_until(args.output)
        except Exception:  # noqa: BLE001 - a bag that cannot be read back is said so
            held = None
        print("\n".join(failure_lines(args.output, rec.failure.cause, held)), flush=True)
        return 3
    print(f"wip-record: stopped ({rec.stop_reason}); bag closed, metadata.yaml written",
          flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
