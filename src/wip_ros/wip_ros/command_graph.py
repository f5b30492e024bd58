"""The plant's side of the one-commander rule on the ROS graph (wip_ros.commander's policy).

CommandWatch lists the command topic's publishers every period, logs each one that appears or
goes, and, while a publisher other than ros.controller is present, keeps an open best-effort
monitor subscription so that the other's samples are counted (the guard decides; this only
reads the graph and subscribes).
"""
from __future__ import annotations

from rclpy.event_handler import SubscriptionEventCallbacks
from std_msgs.msg import Float64MultiArray
from wip_ros.wire import ERROR

from . import contract
from .commander import CommandGuard, Endpoint, qualify

GRAPH_PERIOD_S = 0.2           # how often the command topic's publishers are checked


class CommandWatch:
    def __init__(self, node, guard: CommandGuard, topic: str, clock, on_error):
        """Watch topic's publishers for node; on_error() when the guard turns ERROR."""
        self.node, self.guard, self.topic = node, guard, topic
        self.on_error = on_error
        self.monitor = None
        self.timer = node.create_timer(GRAPH_PERIOD_S, self.check, clock=clock)

    def check(self) -> None:
        node, guard = self.node, self.guard
        found = [Endpoint(qualify(e.node_name, e.node_namespace), bytes(e.endpoint_gid).hex(),
                          contract.offers_command_contract(e.qos_profile))
                 for e in node.get_publishers_info_by_topic(self.topic)]
        was_error = guard.status()[0] == ERROR
        came, went = guard.endpoints(found)
        for e in came:
            node.get_logger().error(
                f"{e.node} publishes on {self.topic}: only {guard.controller} drives the wheel "
                "(ros.controller); "
                + ("it offers the command contract, so its commands cannot be told apart"
                   if e.contract else "its commands are refused"))
        for e in went:
            node.get_logger().info(f"{e.node} no longer publishes commands")
        if guard.watching and self.monitor is None:
            self.monitor = node.create_subscription(
                Float64MultiArray, contract.COMMAND, lambda msg: guard.seen(),
                contract.BEST_EFFORT,
                event_callbacks=SubscriptionEventCallbacks(incompatible_qos=lambda e: None))
        elif not guard.watching and self.monitor is not None:
            node.destroy_subscription(self.monitor)
            self.monitor = None
        guard.settle(self.monitor is not None
                     and self.monitor.get_publisher_count() >= len(found))
        # A new other publisher goes out at once, not at the next diagnostics period.
        if guard.status()[0] == ERROR and not was_error:
            self.on_error()

    def destroy(self) -> None:
        if self.monitor is not None:
            self.node.destroy_subscription(self.monitor)
            self.monitor = None
        self.node.destroy_timer(self.timer)
