"""The nodes' console entry points: --help answered before rclpy or the core is imported.

A node module imports rclpy, its messages and the core (about a second); its --help needs only
the module's docstring, read from the source, and the parameter tables.
"""
from __future__ import annotations

import ast
import importlib
import importlib.util
import sys

from . import node_args


def module_doc(module: str) -> str | None:
    """Return a module's docstring without importing it."""
    spec = importlib.util.find_spec(module)
    if spec is None or not spec.origin:
        return None
    with open(spec.origin, encoding="utf-8") as f:
        return ast.get_docstring(ast.parse(f.read()))


def print_help(module: str, prog: str, role: str | None) -> None:
    print(node_args.usage(prog, role, module_doc(module)), flush=True)


def node_main(module: str, prog: str, role: str, argv=None) -> int:
    """Run the node of module (its main(argv)), or print its --help without importing it."""
    argv = argv if argv is not None else sys.argv
    if node_args.wants_help(argv):
        print_help(module, prog, role)
        return 0
    return importlib.import_module(module).main(argv)
