"""The Foxglove SDK's side: a topic's schema, and the server's callbacks.

The SDK calls the callbacks on its own threads; they only count client subscriptions, ask
the node's ParamBridge, and wake the node's executor (FoxgloveNode.client_subscription),
so rclpy is used from its thread alone.
"""
from __future__ import annotations

import foxglove
from foxglove import Schema


def ros2msg_schema(msgtype: str) -> Schema:
    """Return msgtype's schema as MCAP stores it (dependencies concatenated).

    Raises LookupError for a type rosbags does not know.
    """
    from wip_tools.bagio import UnknownType, ensure_type
    try:
        msgdef, _ = ensure_type(msgtype).generate_msgdef(msgtype, ros_version=2)
    except (UnknownType, KeyError) as e:
        raise LookupError(str(e)) from e
    return Schema(name=msgtype, encoding="ros2msg", data=msgdef.encode())


def _fox_param(name: str, type_name: str, value) -> foxglove.Parameter:
    if type_name == "double":
        return foxglove.Parameter(name, value=float(value), type=foxglove.ParameterType.Float64)
    if type_name == "double_array":
        return foxglove.Parameter(name, value=[float(x) for x in value],
                                  type=foxglove.ParameterType.Float64Array)
    if type_name == "byte_array":
        return foxglove.Parameter(name, value=bytes(value),
                                  type=foxglove.ParameterType.ByteArray)
    return foxglove.Parameter(name, value=value)


class Listener:
    """The SDK's callbacks (its threads): subscriptions counted, parameters passed on."""

    def __init__(self, node):
        self.node = node

    def on_subscribe(self, client, channel) -> None:
        self.node.client_subscription(client.id, channel.topic, True)

    def on_unsubscribe(self, client, channel) -> None:
        self.node.client_subscription(client.id, channel.topic, False)

    def on_get_parameters(self, client, param_names, request_id=None):
        values, errors = self.node.params.get(list(param_names))
        for e in errors:     # a node starting up or gone: the app asks again
            self.node.get_logger().info(f"parameters: {e}")
        return [_fox_param(*v) for v in values]

    def on_set_parameters(self, client, parameters, request_id=None):
        wanted = [(p.name, p.get_value()) for p in parameters]
        values, refusals = self.node.params.set(wanted)
        with self.node.lock:
            self.node.book.counts["parameter_sets"] += len(wanted)
            self.node.book.counts["parameter_refusals"] += len(refusals)
        for r in refusals:
            self.node.get_logger().warning(f"parameter set refused: {r}")
            self.node.server.publish_status(r, foxglove.StatusLevel.Error)
        for name, type_name, value in values:
            self.node.get_logger().info(f"parameter {name} = {value!r} (from client "
                                        f"{client.id})")
        return [_fox_param(*v) for v in values]
