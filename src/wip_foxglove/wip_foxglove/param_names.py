"""Foxglove parameter names and values <-> a node's ROS parameters; no ROS import.

A Foxglove parameter is named as foxglove_bridge names it: the node's fully qualified name, a
dot, the ROS parameter name ("/wip_pid.k1", "/wip_pid.ros.watchdog_timeout"). Node names have
no dots, so the first dot after the last slash splits them.

The Foxglove app sends JSON: a whole-valued float such as -1.0 arrives as the integer -1, so a
value is coerced to the type the node declared (an integer for a double parameter becomes that
float); anything else of the wrong type is refused with a one-line reason before the node is
asked.
"""
from __future__ import annotations

import math

# rcl_interfaces/msg/ParameterType codes -> names (the message's constants).
TYPE_NAMES = {0: "not_set", 1: "bool", 2: "integer", 3: "double", 4: "string",
              5: "byte_array", 6: "bool_array", 7: "integer_array", 8: "double_array",
              9: "string_array"}


class BadParameter(ValueError):
    pass


def split_name(name: str) -> tuple[str, str]:
    """Return (node, parameter) of "/ns/node.param"; BadParameter if it has no such form."""
    slash = name.rfind("/")
    dot = name.find(".", slash + 1)
    if not name.startswith("/") or dot <= slash + 1 or dot == len(name) - 1:
        raise BadParameter(f"{name!r} is not a parameter name of the form /node.parameter")
    return name[:dot], name[dot + 1:]


def join_name(node: str, param: str) -> str:
    return f"{node}.{param}"


def _is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _number(name: str, v) -> float:
    if _is_int(v):
        return float(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            raise BadParameter(f"{name}: {v!r} is not a finite number")
        return v
    raise BadParameter(f"{name}: {v!r} is not a number")


def coerce(name: str, value, type_name: str):
    """Return value as the declared type type_name (TYPE_NAMES), or raise BadParameter."""
    if value is None:
        raise BadParameter(f"{name}: no value (a parameter cannot be unset from here)")
    if type_name == "double":
        return _number(name, value)
    if type_name == "integer":
        if _is_int(value):
            return value
        if isinstance(value, float) and value.is_integer():
            return int(value)
        raise BadParameter(f"{name}: {value!r} is not an integer")
    if type_name == "bool":
        if isinstance(value, bool):
            return value
        raise BadParameter(f"{name}: {value!r} is not true or false")
    if type_name == "string":
        if isinstance(value, str):
            return value
        raise BadParameter(f"{name}: {value!r} is not a string")
    if type_name.endswith("_array") and type_name != "byte_array":
        if not isinstance(value, (list, tuple)):
            raise BadParameter(f"{name}: {value!r} is not a list")
        item = type_name[:-len("_array")]
        return [coerce(f"{name}[{i}]", v, item) for i, v in enumerate(value)]
    raise BadParameter(f"{name}: parameters of type {type_name} cannot be set from Foxglove")
