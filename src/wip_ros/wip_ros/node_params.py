"""ROS parameters from the one table (wip_ros.ros_params.SPECS): descriptors, validated updates."""
from __future__ import annotations

from typing import Callable, Iterable

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                ParameterType, SetParametersResult)
from rclpy.exceptions import (InvalidParameterTypeException, InvalidParameterValueException,
                              ParameterNotDeclaredException)
from rclpy.parameter import Parameter

from wip_core import params

from . import ros_params

_TYPES = {float: ParameterType.PARAMETER_DOUBLE, int: ParameterType.PARAMETER_INTEGER,
          str: ParameterType.PARAMETER_STRING, bool: ParameterType.PARAMETER_BOOL,
          list: ParameterType.PARAMETER_DOUBLE_ARRAY}
_UNSET = {list: Parameter.Type.DOUBLE_ARRAY}


def descriptor(spec: params.Spec, read_only: bool) -> ParameterDescriptor:
    d = ParameterDescriptor(name=spec.name, type=_TYPES[spec.type], read_only=read_only,
                            description=spec.description + f" (allowed: {spec.allowed()})")
    if spec.type is float and spec.low is not None and spec.high is not None:
        # The range is closed; an open lower bound is enforced by Spec.check.
        d.floating_point_range = [FloatingPointRange(from_value=float(spec.low),
                                                     to_value=float(spec.high), step=0.0)]
    elif spec.type is int and spec.low is not None and spec.high is not None:
        d.integer_range = [IntegerRange(from_value=int(spec.low), to_value=int(spec.high), step=0)]
    if spec.choices:
        d.additional_constraints = "one of: " + ", ".join(spec.choices)
    return d


def declare(node, role: str, mutable: Iterable[str] = ()) -> dict:
    """Declare the parameters of role's groups (ros_params.NODE_GROUPS) on node.

    Return them validated (only those: a core function given the dict reads no default it
    did not declare), or raise ParameterError. Parameters not in ``mutable`` are read-only:
    the model cannot change under a running plant.
    """
    mutable = set(mutable)
    names = ros_params.node_names(role)
    values = {}
    for name in names:
        spec = ros_params.SPECS[name]
        default = _UNSET.get(spec.type, spec.default)
        desc = descriptor(spec, name not in mutable)
        try:
            par = node.declare_parameter(name, default, desc)
        except InvalidParameterTypeException as e:
            par = _declare_integer_as_float(node, name, spec, desc, e)
        except InvalidParameterValueException as e:
            raise params.ParameterError(name, getattr(e, "value", "?"), spec.allowed()) from e
        v = par.value
        values[name] = [] if (v is None and spec.type is list) else v
    node.add_pre_set_parameters_callback(lambda parameters: _integers_as_floats(
        _refuse_undeclared(node, parameters)))
    checked = ros_params.validate(values)
    return {n: checked[n] for n in names}


def _declare_integer_as_float(node, name: str, spec: params.Spec, desc, error):
    """Declare a float parameter written as an integer literal as that float.

    A parameter file or -p override may write a float parameter as an integer literal (k1: 2,
    duration:=20). Any other type stays refused, naming it.
    """
    probe = node.declare_parameter(name, None, ParameterDescriptor(dynamic_typing=True))
    value = probe.value
    node.undeclare_parameter(name)
    if spec.type is not float or isinstance(value, bool) or not isinstance(value, int):
        raise params.ParameterError(name, value, spec.allowed()) from error
    try:
        return node.declare_parameter(name, float(value), desc, ignore_override=True)
    except InvalidParameterValueException as e:
        raise params.ParameterError(name, value, spec.allowed()) from e


class NotDeclared(ParameterNotDeclaredException):
    """rclpy's refusal of an undeclared name, with the reason a person needs.

    The parameter service answers a ParameterNotDeclaredException raised on the way with its
    message as the reason (ros2 param set prints it).
    """

    def __init__(self, message: str):
        Exception.__init__(self, message)


def not_declared_reason(node_name: str, name: str) -> str:
    """Why a set of name is refused: a typo (the nearest name), or another node's parameter."""
    if name in ros_params.SPECS:
        return (f"parameter '{name}' is not one of {node_name}'s (another node of the suite "
                f"declares it; ros2 param list {node_name})")
    return params.unknown_message(name, list(ros_params.SPECS))


def _refuse_undeclared(node, parameters: list) -> list:
    """ros2 param set / set_parameters of a name the node does not declare: refused, saying why."""
    for par in parameters:
        if not node.has_parameter(par.name):
            reason = not_declared_reason(node.get_fully_qualified_name(), par.name)
            node.get_logger().warning(f"refused: {reason}")
            raise NotDeclared(reason)
    return parameters


def _integers_as_floats(parameters: list) -> list:
    """ros2 param set / set_parameters: an integer for a float parameter is that float."""
    out = []
    for par in parameters:
        spec = ros_params.SPECS.get(par.name)
        if (spec is not None and spec.type is float and par.type_ == Parameter.Type.INTEGER):
            par = Parameter(par.name, Parameter.Type.DOUBLE, float(par.value))
        out.append(par)
    return out


def check_command_line(argv) -> None:
    """Check each ``-p name:=value`` of the ROS arguments against its Spec.

    rcl silently keeps a parameter file's value when a -p override of the same name has
    another type (-p k1:=fast after --params-file), so a typo would go unnoticed.
    """
    argv = list(argv or [])
    for i, a in enumerate(argv[:-1]):
        if a not in ("-p", "--param") or ":=" not in argv[i + 1]:
            continue
        name, raw = argv[i + 1].split(":=", 1)
        name = name.split(":")[-1]            # node-prefixed form: wip_pid:k1:=2.0
        spec = ros_params.SPECS.get(name)
        if spec is None:
            continue
        import yaml
        try:
            value = yaml.safe_load(raw)
        except yaml.YAMLError:
            value = raw
        spec.check(value)


def check_params_files(argv) -> None:
    """Check that each ``--params-file FILE`` is readable YAML.

    rcl's own parser would stop rclpy.init with a traceback that does not say which file or
    where.
    """
    argv = list(argv or [])
    for i, a in enumerate(argv[:-1]):
        if a == "--params-file":
            params.read_yaml(argv[i + 1], "--params-file")


def on_update(node, current: dict, apply: Callable[[dict], None],
              check: Callable[[dict], None] | None = None):
    """Register a set-parameters callback.

    Each new value is checked with Spec.check, then the whole set with validate (relations such
    as h <= dt) and ``check(merged)`` (the node's own, raising ParameterError); a bad one is
    refused with the reason and the old value kept. ``apply(changed)`` receives the accepted
    changes.
    """

    def cb(parameters: list) -> SetParametersResult:
        changed = {}
        for par in parameters:
            spec = ros_params.SPECS.get(par.name)
            if spec is None:
                continue
            try:
                changed[par.name] = spec.check(par.value)
            except params.ParameterError as e:
                node.get_logger().warning(f"refused: {e}")
                return SetParametersResult(successful=False, reason=str(e))
        try:
            merged = ros_params.validate({**current, **changed})
            if check is not None and changed:
                check(merged)
        except params.ParameterError as e:
            node.get_logger().warning(f"refused: {e}")
            return SetParametersResult(successful=False, reason=str(e))
        for k in changed:
            current[k] = merged[k]
        if changed:
            apply(changed)
        return SetParametersResult(successful=True)

    node.add_on_set_parameters_callback(cb)
