"""The plant's command input: the torque of the one commander (wip_ros.commander), checked.

A command is taken only from ros.controller while it is on the graph (wip_ros.command_graph),
and only within torque_limit (wip_sim_node.status.command_torque); each refusal is counted.
"""
from __future__ import annotations

import time

from rclpy.event_handler import SubscriptionEventCallbacks
from std_msgs.msg import Float64MultiArray

from wip_ros import contract
from wip_ros import convert
from wip_ros.command_graph import CommandWatch

from .status import command_torque


class CommandInput:
    """take(tau, u) gets each command accepted: N m and model units."""

    def __init__(self, node, guard, mode: str, units, torque_limit: float, rejects, clock,
                 on_error, take):
        self.node, self.guard, self.units, self.limit = node, guard, units, torque_limit
        self.rejects, self.take = rejects, take
        self.sub = node.create_subscription(
            Float64MultiArray, contract.COMMAND, self.on_command,
            contract.command_sub_qos(mode, not guard.open),
            event_callbacks=SubscriptionEventCallbacks(incompatible_qos=self.on_incompatible))
        self.watch = CommandWatch(node, guard, self.sub.topic_name, clock, on_error)

    def on_command(self, msg: Float64MultiArray) -> None:
        if not self.guard.accept(self.watch.check, time.monotonic()):
            self.rejects.reject("not_controller", f"a command offering the contract while "
                                f"{self.guard.controller} is not on the graph")
            return
        try:
            tau = convert.parse_command(msg)
            u = command_torque(tau, self.units, self.limit)
        except convert.Rejected as e:
            self.rejects.reject(e.kind, e.detail)
            return
        self.take(tau, u)

    def on_incompatible(self, event) -> None:
        self.rejects.reject("incompatible_qos", f"a command publisher does not offer the "
                            f"command contract ({event.last_policy_kind.name}): none of its "
                            "commands reach the plant")

    def destroy(self) -> None:
        self.node.destroy_subscription(self.sub)
        self.watch.destroy()
