"""No import cycle anywhere in src/: every module's imports (at the top, inside functions,
relative or absolute), read with ast, none executed.

A module is a .py file inside one of the project's packages (src/<distribution>/<package>/,
a folder with an __init__.py). An edge goes from a module to each project module it names:
``import a.b`` and ``from a import b`` name a.b when that is a module, else the package a
(where the name is an attribute of its __init__). The parent packages that Python imports on
the way are not edges: a package's __init__ importing its own submodules is not a cycle."""
from __future__ import annotations

import ast
import os
from pathlib import Path

SRC = Path(__file__).resolve().parent.parent / "src"


def project_modules(src: Path) -> dict[str, Path]:
    """Dotted module name -> file, for every module of the packages under src."""
    out = {}
    for dist in sorted(p for p in src.iterdir() if p.is_dir()):
        for top in sorted(p for p in dist.iterdir() if (p / "__init__.py").is_file()):
            for root, dirs, files in os.walk(top):
                dirs[:] = sorted(d for d in dirs if (Path(root) / d / "__init__.py").is_file())
                for f in sorted(files):
                    if not f.endswith(".py"):
                        continue
                    parts = list(Path(root, f).relative_to(dist).with_suffix("").parts)
                    if parts[-1] == "__init__":
                        parts.pop()
                    out[".".join(parts)] = Path(root, f)
    return out


def imported(name: str, path: Path, modules: dict) -> set[str]:
    """The project modules the module `name` at path imports."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    out = set()

    def add(target: str) -> None:
        if target in modules:
            out.add(target)

    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                add(alias.name)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - (node.level - 1)] if node.level > 1 else base
                stem = ".".join(base + ([node.module] if node.module else []))
            else:
                stem = node.module
            for alias in node.names:
                sub = f"{stem}.{alias.name}"
                add(sub if sub in modules else stem)
    out.discard(name)
    return out


def import_graph(src: Path) -> dict[str, set[str]]:
    modules = project_modules(src)
    return {name: imported(name, path, modules) for name, path in modules.items()}


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan), sorted."""
    index, low, stack, on, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return sorted(out)


def a_cycle(graph: dict[str, set[str]], comp: list[str]) -> list[str]:
    """One closed path through a component, for the message."""
    members = set(comp)
    path, seen = [comp[0]], {comp[0]: 0}
    while True:
        nxt = next(w for w in sorted(graph[path[-1]]) if w in members)
        if nxt in seen:
            return path[seen[nxt]:] + [nxt]
        seen[nxt] = len(path)
        path.append(nxt)


def write(root: Path, files: dict) -> None:
    for rel, text in files.items():
        f = root / rel
        f.parent.mkdir(parents=True, exist_ok=True)
        f.write_text(text, encoding="utf-8")


def test_the_graph_sees_every_kind_of_import(tmp_path):
    files = {
        "pa/pa/__init__.py": "from .sub import thing\n",
        "pa/pa/low.py": "import os\n",
        "pa/pa/mid.py": "from . import low\nfrom .low import x as y\n",
        "pa/pa/sub/__init__.py": "",
        "pa/pa/sub/thing.py": "from .. import mid\nfrom ..low import z\n",
        "pa/pa/late.py": "def f():\n    import pb.core as c\n    from pa import name\n",
        "pa/setup.py": "import pa.late\n",
        "pb/pb/__init__.py": "",
        "pb/pb/core.py": "from pa.sub import thing\nimport pa\n",
    }
    write(tmp_path, files)
    g = import_graph(tmp_path)
    assert g == {"pa": {"pa.sub.thing"},                  # a submodule named by from-import
                 "pa.low": set(),
                 "pa.mid": {"pa.low"},                    # from . import m, from .m import x
                 "pa.sub": set(),
                 "pa.sub.thing": {"pa.mid", "pa.low"},    # from .. import m, from ..m import x
                 "pa.late": {"pb.core", "pa"},            # inside a function; a package's name
                 "pb": set(),
                 "pb.core": {"pa.sub.thing", "pa"}}       # setup.py is no module
    assert cycles(g) == []
    # a function-level import that closes a loop through the package __init__
    write(tmp_path, {"pa/pa/low.py": "def g():\n    from pa.late import f\n"})
    g = import_graph(tmp_path)
    comp = ["pa", "pa.late", "pa.low", "pa.mid", "pa.sub.thing", "pb.core"]
    assert cycles(g) == [comp]
    path = a_cycle(g, comp)
    assert path[0] == path[-1] and all(b in g[a] for a, b in zip(path, path[1:]))


def test_no_import_cycle_in_src():
    g = import_graph(SRC)
    found = [" -> ".join(a_cycle(g, c)) for c in cycles(g)]
    assert not found, "import cycles:\n  " + "\n  ".join(found)


# The core's roles (docs/architecture.md): the science, with the parameters and the compile
# cache it rests on, imports neither the closed-loop harness nor the analysis; nothing in the
# core imports ROS or the tools.
SCIENCE = ("wip_core.dynamics", "wip_core.sensing", "wip_core.estimation", "wip_core.control",
           "wip_core.params", "wip_core.levels", "wip_core.compiled")
ABOVE_SCIENCE = ("wip_core.harness", "wip_core.analysis")


def in_part(module: str, parts: tuple) -> bool:
    return any(module == p or module.startswith(p + ".") for p in parts)


def test_the_science_imports_neither_the_harness_nor_the_analysis():
    g = import_graph(SRC)
    core = {m for m in g if m.startswith("wip_core")}
    assert {m.split(".")[1] for m in core if m.count(".") >= 1} == {
        "dynamics", "sensing", "estimation", "control", "harness", "analysis", "compiled",
        "params", "levels"}, sorted(core)
    wrong = sorted(f"{a} -> {b}" for a in core if in_part(a, SCIENCE)
                   for b in g[a] if in_part(b, ABOVE_SCIENCE))
    assert not wrong, wrong
    outside = sorted(f"{a} -> {b}" for a in core for b in g[a] if not b.startswith("wip_core"))
    assert not outside, outside


def test_only_wip_ros_rcl_raw_reaches_into_rclpy_s_implementation():
    # rclpy's own implementation module and a C handle's methods are not its public API: one
    # wrapper uses them (wip_ros.rcl_raw, with its fallback), nothing else does.
    users = sorted(str(path.relative_to(SRC)) for path in project_modules(SRC).values()
                   if any(s in path.read_text(encoding="utf-8")
                          for s in ("rclpy.impl", "take_message(")))
    assert users == ["wip_ros/wip_ros/rcl_raw.py"]
