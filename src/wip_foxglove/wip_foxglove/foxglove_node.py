"""wip-foxglove: the running suite live in Foxglove over its WebSocket protocol (docs/foxglove.md).

Each ROS topic of the suite (--include) is a channel with its ``ros2msg`` schema and ``cdr``
encoding, the bytes as DDS delivered them; a topic has a (best-effort) DDS subscription only
while some client subscribes to its channel. The nodes' parameters (--param-nodes) are
Foxglove parameters (``/wip_pid.k1``), set through the node's own validation. It binds
127.0.0.1:8765; what --host risks, the client limit and the counted client faults are in
docs/foxglove.md. The bookkeeping is wip_foxglove.book's (ROS-free), the SDK's callbacks
wip_foxglove.sdk_listener's.
"""
from __future__ import annotations

import signal
import sys
import threading
import time

import foxglove
import rclpy
from foxglove import Channel
from foxglove.websocket import Capability
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from wip_ros import scheduling
from wip_ros.rcl_raw import RawSubscription
from wip_ros.runtime import print_summary

from .book import ChannelBook
from .gate import Gate, listen_to_sdk
from .param_bridge import ParamBridge
from .sdk_listener import Listener, ros2msg_schema


class FoxgloveNode(Node):
    def __init__(self, opts):
        super().__init__("wip_foxglove")
        self.opts = opts
        self.book = ChannelBook(opts.include, opts.exclude, opts.max_clients)
        self.lock = threading.Lock()
        self.channels: dict[str, Channel] = {}
        self.subs: dict[str, object] = {}
        self.received: dict[str, int] = {}
        self.params = ParamBridge(self, opts.param_nodes, opts.param_timeout)
        self.qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=opts.depth,
                              reliability=ReliabilityPolicy.BEST_EFFORT,
                              durability=DurabilityPolicy.VOLATILE)
        # Subscriptions change in the executor's thread: the SDK's callbacks only wake it.
        self._wake = self.create_guard_condition(self.reconcile)
        listen_to_sdk(self.book, self.lock, self.get_logger().warning)
        self.fox_context = foxglove.Context()
        self.server = foxglove.start_server(
            name="wip-foxglove", host="127.0.0.1", port=0, context=self.fox_context,
            capabilities=[Capability.Parameters], server_listener=Listener(self),
            supported_encodings=["cdr"])
        self.gate = Gate(self.book, opts.host, opts.port, self.server.port,
                         self.get_logger().warning, opts.flood_bytes, lock=self.lock)
        self.port = self.gate.start()
        self.discover()
        self.create_timer(opts.discovery_period, self.discover)
        self.create_timer(opts.forward_period, self.forward)
        self.get_logger().info(f"serving on ws://{opts.host}:{self.port} "
                               f"(at most {opts.max_clients} clients)")
        print(f"wip-foxglove: serving on ws://{opts.host}:{self.port}", flush=True)

    # -- channels -------------------------------------------------------------------------
    def discover(self) -> None:
        graph = [(t, types) for t, types in self.get_topic_names_and_types()
                 if self.count_publishers(t) > 0]
        with self.lock:
            opened, closed, refused = self.book.diff(graph)
        for topic, why in refused:
            self.get_logger().warning(f"{topic} not served: {why}")
        for topic in closed:
            self._close(topic)
        for topic, msgtype in opened:
            self._open(topic, msgtype)
        if closed or opened:
            self.reconcile()

    def _open(self, topic: str, msgtype: str) -> None:
        try:
            schema = ros2msg_schema(msgtype)
        except LookupError as e:
            with self.lock:
                self.book.refuse(topic, str(e))
            self.get_logger().warning(f"{topic} not served: {e}")
            return
        self.channels[topic] = Channel(topic, message_encoding="cdr", context=self.fox_context,
                                       schema=schema)

    def _close(self, topic: str) -> None:
        sub = self.subs.pop(topic, None)
        if sub is not None:
            sub[0].destroy()
            self._count("dds_unsubscribed_topic_gone")
        ch = self.channels.pop(topic, None)
        if ch is not None:
            ch.close()

    def _count(self, kind: str) -> None:
        with self.lock:
            self.book.counts[kind] += 1

    def client_subscription(self, client: int, topic: str, on: bool) -> None:
        with self.lock:
            changed = (self.book.subscribe if on else self.book.unsubscribe)(client, topic)
        if changed:
            self._wake.trigger()

    def reconcile(self) -> None:
        """Make a DDS subscription for each held channel, and keep none for the others."""
        from wip_tools.bagio import UnknownType, import_msg_class
        with self.lock:
            held = set(self.book.held())
            types = {t: ch.msgtype for t, ch in self.book.channels.items()}
        for topic in [t for t in self.subs if t not in held]:
            self.subs.pop(topic)[0].destroy()
            self._count("dds_unsubscribed_no_client")
            self.get_logger().info(f"{topic}: no client left, DDS subscription destroyed")
        for topic in sorted(held - set(self.subs)):
            ch = self.channels.get(topic)
            if ch is None:
                continue
            try:
                cls = import_msg_class(types[topic])
            except UnknownType as e:
                self.get_logger().warning(f"{topic}: not served: {e}")
                continue
            self.subs[topic] = (RawSubscription(self, cls, topic, self.qos), cls, ch)
            self.received.setdefault(topic, 0)
            self._count("dds_subscribed")
            self.get_logger().info(f"{topic}: subscribed for a client")

    def forward(self) -> None:
        """Hand every message queued since the last call to the clients, as DDS gave it.

        The subscriptions are kept out of the executor (as wip_ros.sensor_queues' are): a
        message does not wake the node, which would cost an executor pass each (a third of a
        core at the suite's ~550 messages/s); each is taken as its CDR bytes and logged with
        its DDS reception stamp.
        """
        for topic, (sub, _cls, ch) in self.subs.items():
            n = 0
            while (taken := sub.take()) is not None:
                raw, received = taken
                ch.log(raw, log_time=received or time.time_ns())
                n += 1
            if n:
                self.received[topic] += n

    def summary(self) -> dict:
        with self.lock:
            s = self.book.summary()
        return {**s, "port": self.port, "dds_subscriptions": sorted(self.subs),
                "received": dict(self.received), "cpu_s": time.process_time()}

    def close(self) -> None:
        self.gate.stop()
        self.server.stop()
        for sub, _cls, _ch in self.subs.values():
            sub.destroy()
        self.subs.clear()


def run(opts, argv: list) -> int:
    """Serve until SIGINT or SIGTERM; opts: wip_foxglove.cli's, argv: with the ROS arguments."""
    refused = scheduling.yield_to_loop(opts.sched_idle, opts.nice)
    if refused:
        print(f"wip-foxglove: not applied: {refused}", file=sys.stderr)
    rclpy.init(args=argv)
    node = None
    try:
        try:
            node = FoxgloveNode(opts)
        except OSError as e:
            print(f"wip-foxglove: cannot listen on {opts.host}:{opts.port}: {e}",
                  file=sys.stderr, flush=True)
            return 2
        ex = SingleThreadedExecutor()
        ex.add_node(node)
        stop = threading.Event()
        signal.signal(signal.SIGTERM, lambda *a: stop.set())
        try:
            while not stop.is_set() and rclpy.ok():
                ex.spin_once(timeout_sec=0.1)
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
        print_summary("wip_foxglove", node.summary())
        return 0
    finally:
        if node is not None:
            node.close()
            node.destroy_node()
        rclpy.try_shutdown()
