"""A node's command line before rclpy.init (ROS-free): --help, stray arguments, parameter names.

rclpy ignores a parameter override that its node does not declare, so a misspelt name in a
parameter file or a -p would run the node on the default. Every name of the suite is in one
table (wip_ros.ros_params.SPECS): a name no node declares is a typo and is refused; a name of
another node's group is what a shared '/**' file holds and passes. Arguments outside
--ros-args that a node does not take are refused with a hint, as is --params-file there.
"""
from __future__ import annotations

import textwrap

from wip_core import params
from wip_core.harness.cli import EXIT_CODES

from . import ros_params

# Parameters every rclpy node has (rclpy.node.Node, the time source, QoS overrides).
ROS_BUILTIN = ("use_sim_time", "start_type_description_service")
ROS_BUILTIN_PREFIX = ("qos_overrides.",)
HELP = ("-h", "--help")


class ArgumentError(ValueError):
    """An argument a node does not take; the message says what it may have meant."""


def split(argv) -> tuple[list, list]:
    """Return (the user's arguments, the ROS arguments) of argv (without argv[0]).

    ROS arguments are those between each ``--ros-args`` and the next ``--`` or the end, as rcl
    reads them.
    """
    user, ros, inside = [], [], False
    for a in list(argv or [])[1:]:
        if a == "--ros-args":
            inside = True
        elif inside and a == "--":
            inside = False
        elif inside:
            ros.append(a)
        else:
            user.append(a)
    return user, ros


def wants_help(argv) -> bool:
    return any(a in HELP for a in split(argv)[0])


def check_user_args(prog: str, argv) -> None:
    """Raise ArgumentError for any argument outside --ros-args (a node takes none but -h)."""
    user = split(argv)[0]
    if not user:
        return
    a = user[0]
    if a in ("--params-file", "-p", "--param", "-r", "--remap") or ":=" in a:
        hint = f"did you mean --ros-args {' '.join(user)}?"
    else:
        hint = f"{prog} takes only ROS arguments: {prog} --ros-args --params-file FILE " \
               "-p NAME:=VALUE (see --help)"
    raise ArgumentError(f"{prog}: unknown argument {a!r} outside --ros-args: {hint}")


def known(name: str) -> bool:
    return name in ros_params.SPECS or name in ROS_BUILTIN or name.startswith(ROS_BUILTIN_PREFIX)


def given_names(ros_args) -> list[tuple[str, str]]:
    """Return (name, where) of every parameter the ROS arguments set: files and -p."""
    out = []
    args = list(ros_args)
    for i, a in enumerate(args[:-1]):
        nxt = args[i + 1]
        if a in ("-p", "--param") and ":=" in nxt:
            name = nxt.split(":=", 1)[0].split(":")[-1]      # node-prefixed: wip_pid:k1:=2.0
            out.append((name, " (-p)"))
        elif a == "--params-file":
            doc = params.read_yaml(nxt, "--params-file") or {}
            if not isinstance(doc, dict):
                continue                     # rcl refuses it itself, naming the file
            for section, body in doc.items():
                if isinstance(body, dict) and isinstance(body.get("ros__parameters"), dict):
                    out += [(n, f" (in {nxt})")
                            for n in params.flatten(body["ros__parameters"])]
    return out


def check_names(argv) -> None:
    """Raise UnknownParameter for the first parameter name no node of the suite declares."""
    names = [n for n in ros_params.SPECS] + list(ROS_BUILTIN)
    for name, where in given_names(split(argv)[1]):
        if not known(name):
            raise params.UnknownParameter(name, None, names, where)


def usage(prog: str, role: str | None, doc: str | None) -> str:
    """Return the node's --help: how to call it, what it does, its parameters, the exit codes."""
    lines = [f"usage: {prog} [-h] [--ros-args [--params-file FILE] [-p NAME:=VALUE] "
             "[-r FROM:=TO] ...]", ""]
    if doc:
        lines += [doc.strip(), ""]
    if role in ros_params.NODE_GROUPS:
        groups = ", ".join(ros_params.NODE_GROUPS[role])
        lines += [textwrap.fill(
            f"parameters: {groups} (`ros2 param describe` gives each one's type, bounds and "
            "meaning; config/wip.yaml holds all of them). A name no node of the suite declares "
            "is refused, naming the nearest one; another node's names (a shared '/**' file) "
            "pass.", 95), ""]
    lines.append(textwrap.fill(EXIT_CODES, 95))
    return "\n".join(lines)
