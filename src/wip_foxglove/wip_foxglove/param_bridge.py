"""The nodes' parameters through their own rcl_interfaces services, for the Foxglove server.

ListParameters, GetParameters and SetParameters of each target node (the nodes whose fully
qualified name matches ``--param-nodes``), exactly what ``ros2 param`` calls: a set goes through
the node's own set-parameters callback (wip_ros.node_params.on_update, the PID's gain check),
so what the node refuses is refused, with its reason. The calls come from the SDK's threads
and wait on their futures while the node's executor spins in the main thread.
"""
from __future__ import annotations

import re
import threading
import time

from rcl_interfaces.msg import Parameter as RosParameter, ParameterType, ParameterValue
from rcl_interfaces.srv import GetParameters, ListParameters, SetParameters

from . import param_names

_FIELDS = {ParameterType.PARAMETER_BOOL: "bool_value",
           ParameterType.PARAMETER_INTEGER: "integer_value",
           ParameterType.PARAMETER_DOUBLE: "double_value",
           ParameterType.PARAMETER_STRING: "string_value",
           ParameterType.PARAMETER_BYTE_ARRAY: "byte_array_value",
           ParameterType.PARAMETER_BOOL_ARRAY: "bool_array_value",
           ParameterType.PARAMETER_INTEGER_ARRAY: "integer_array_value",
           ParameterType.PARAMETER_DOUBLE_ARRAY: "double_array_value",
           ParameterType.PARAMETER_STRING_ARRAY: "string_array_value"}
_CODES = {v: k for k, v in param_names.TYPE_NAMES.items()}


def from_value(v: ParameterValue) -> tuple[str, object]:
    """(type name, Python value) of an rcl_interfaces ParameterValue."""
    field = _FIELDS.get(v.type)
    if field is None:
        return param_names.TYPE_NAMES.get(v.type, "not_set"), None
    x = getattr(v, field)
    if v.type == ParameterType.PARAMETER_BYTE_ARRAY:
        x = bytes(b if isinstance(b, int) else ord(b) for b in x)
    elif field.endswith("_array_value"):
        x = list(x)
    return param_names.TYPE_NAMES[v.type], x


def to_value(type_name: str, x) -> ParameterValue:
    code = _CODES[type_name]
    v = ParameterValue(type=code)
    setattr(v, _FIELDS[code], x)
    return v


class ParamBridge:
    """Get and set the target nodes' parameters by their Foxglove names (param_names)."""

    def __init__(self, node, node_pattern: str, timeout: float):
        self.node = node
        self.pattern = re.compile(node_pattern)
        self.timeout = timeout
        self._clients: dict[tuple[str, str], object] = {}
        self._lock = threading.Lock()

    def targets(self) -> list[str]:
        names = []
        for name, ns in self.node.get_node_names_and_namespaces():
            fq = (ns.rstrip("/") + "/" + name) if ns != "/" else "/" + name
            if self.pattern.search(fq) and fq != self.node.get_fully_qualified_name():
                names.append(fq)
        return sorted(set(names))

    def _client(self, target: str, srv, suffix: str):
        with self._lock:
            key = (target, suffix)
            if key not in self._clients:
                self._clients[key] = self.node.create_client(srv, f"{target}/{suffix}")
            return self._clients[key]

    def _calls(self, calls: list) -> list:
        """Send each (target, srv, suffix, request) at once; the responses, or BadParameter.

        The requests go out together and are waited for together, so a node that does not
        answer (busy, or gone) costs one timeout, not one per node.
        """
        pending = []
        for target, srv, suffix, req in calls:
            cli = self._client(target, srv, suffix)
            if not cli.service_is_ready() and not cli.wait_for_service(timeout_sec=0.2):
                pending.append((target, suffix, None, None))
                continue
            done = threading.Event()
            fut = cli.call_async(req)
            fut.add_done_callback(lambda f, d=done: d.set())
            pending.append((target, suffix, (cli, fut), done))
        end = time.monotonic() + self.timeout
        out = []
        for target, suffix, call, done in pending:
            if call is None:
                out.append(param_names.BadParameter(
                    f"{target}: no {suffix} service (is it running?)"))
            elif not done.wait(max(0.0, end - time.monotonic())):
                call[0].remove_pending_request(call[1])
                out.append(param_names.BadParameter(f"{target}: {suffix} did not answer within "
                                                    f"{self.timeout:g} s"))
            else:
                out.append(call[1].result())
        return out

    def _call(self, target: str, srv, suffix: str, req):
        res = self._calls([(target, srv, suffix, req)])[0]
        if isinstance(res, param_names.BadParameter):
            raise res
        return res

    def _values(self, target: str, names: list, res) -> list[tuple[str, str, object]]:
        out = []
        for name, v in zip(names, res.values):
            type_name, x = from_value(v)
            if type_name != "not_set":
                out.append((param_names.join_name(target, name), type_name, x))
        return out

    def values(self, target: str, names: list[str]) -> list[tuple[str, str, object]]:
        """[(Foxglove name, type name, value)] of target's names (unset ones left out)."""
        if not names:
            return []
        return self._values(target, names, self._call(target, GetParameters, "get_parameters",
                                                      GetParameters.Request(names=list(names))))

    def get(self, names: list[str]) -> tuple[list[tuple[str, str, object]], list[str]]:
        """Return ([(name, type, value)], [errors]); no names: every target's parameters."""
        errors = []
        by_node: dict[str, list[str]] = {}
        if not names:
            targets = self.targets()
            listed = self._calls([(t, ListParameters, "list_parameters",
                                   ListParameters.Request()) for t in targets])
            for t, res in zip(targets, listed):
                if isinstance(res, param_names.BadParameter):
                    errors.append(str(res))
                else:
                    by_node[t] = sorted(res.result.names)
        else:
            for name in names:
                try:
                    t, p = param_names.split_name(name)
                except param_names.BadParameter as e:
                    errors.append(str(e))
                    continue
                by_node.setdefault(t, []).append(p)
        nodes = [t for t, ps in by_node.items() if ps]
        got = self._calls([(t, GetParameters, "get_parameters",
                            GetParameters.Request(names=by_node[t])) for t in nodes])
        out = []
        for t, res in zip(nodes, got):
            if isinstance(res, param_names.BadParameter):
                errors.append(str(res))
            else:
                out += self._values(t, by_node[t], res)
        return out, errors

    def set(self, params: list[tuple[str, object]]
            ) -> tuple[list[tuple[str, str, object]], list[str]]:
        """Set [(name, value)]; return (the values now, [refusals, each one line]).

        Each value is coerced to the type the node has for it; the node's refusal reason
        (SetParametersResult.reason) is returned as it gave it.
        """
        refusals = []
        by_node: dict[str, list[tuple[str, object]]] = {}
        for name, value in params:
            try:
                t, p = param_names.split_name(name)
            except param_names.BadParameter as e:
                refusals.append(str(e))
                continue
            by_node.setdefault(t, []).append((p, value))
        now = []
        for t, items in by_node.items():
            try:
                now += self._set_on(t, items, refusals)
            except param_names.BadParameter as e:
                refusals.append(str(e))
        return now, refusals

    def _set_on(self, target: str, items, refusals: list) -> list:
        declared = self.values(target, [p for p, _ in items])
        current = {param_names.split_name(n)[1]: ty for n, ty, _ in declared}
        msgs = []
        for p, value in items:
            full = param_names.join_name(target, p)
            if p not in current:
                refusals.append(f"{full}: no such parameter")
                continue
            try:
                x = param_names.coerce(full, value, current[p])
            except param_names.BadParameter as e:
                refusals.append(str(e))
                continue
            msgs.append(RosParameter(name=p, value=to_value(current[p], x)))
        if msgs:
            res = self._call(target, SetParameters, "set_parameters",
                             SetParameters.Request(parameters=msgs))
            for m, r in zip(msgs, res.results):
                if not r.successful:
                    name = param_names.join_name(target, m.name)
                    refusals.append(f"{name} refused by {target}: "
                                    f"{r.reason or 'no reason given'}")
        return self.values(target, [p for p, _ in items])
