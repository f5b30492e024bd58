"""The core's numba decorators (njit, prange), caching in a directory keyed by all core sources.

numba checks a cached function against the stamp of its own file only. The compiled loops
call across files (fastloop.run is compiled with kernel.advance in it, the Monte Carlo engine
with fastloop.run), so after an edit of kernel.py alone numba would load fastloop.run compiled
with the old kernel, and wip-simulate would run the old model without a word. The cache therefore
lives in a directory named after the stamps (mtime, size) of all of wip_core's sources, as numba
stamps one: any edit gives a fresh directory and a full compile.

The base is $NUMBA_CACHE_DIR if set, else the package's __pycache__ if writable (older
directories there are removed after an hour), else $XDG_CACHE_HOME/wip_core (~/.cache/wip_core).
"""
from __future__ import annotations

import contextlib
import hashlib
import importlib.util
import os
import shutil
import sys
import time
import types

PACKAGE = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))     # wip_core
PREFIX = "numba-"
STALE_AFTER_S = 3600.0


def source_key(root: str = PACKAGE) -> str:
    """Return a short hash of the (path, mtime_ns, size) of every .py file under root."""
    h = hashlib.sha256()
    for d, dirs, files in os.walk(root):
        dirs[:] = sorted(x for x in dirs if x != "__pycache__")
        for f in sorted(files):
            if f.endswith(".py"):
                st = os.stat(os.path.join(d, f))
                h.update(f"{os.path.relpath(os.path.join(d, f), root)}\0{st.st_mtime_ns}\0"
                         f"{st.st_size}\n".encode())
    return h.hexdigest()[:16]


def _writable(d: str) -> bool:
    try:
        os.makedirs(d, exist_ok=True)
    except OSError:
        return False
    return os.access(d, os.W_OK)


def cache_dir(root: str = PACKAGE, environ=os.environ) -> tuple[str, bool]:
    """Return (the cache directory for root's sources, whether its base is the package's own)."""
    name = PREFIX + source_key(root)
    if environ.get("NUMBA_CACHE_DIR"):
        return os.path.join(environ["NUMBA_CACHE_DIR"], "wip_core", name), False
    own = os.path.join(root, "__pycache__")
    if _writable(own):
        return os.path.join(own, name), True
    xdg = environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(xdg, "wip_core", name), False


def prune(base: str, keep: str) -> None:
    """Remove the other numba-* directories in base created over STALE_AFTER_S ago.

    numba writes when it compiles, near a process's start, so an hour-old directory is no
    longer being written by a process that started before the sources changed.
    """
    for name in os.listdir(base):
        path = os.path.join(base, name)
        try:
            age = time.time() - os.stat(path).st_mtime
        except OSError:
            continue
        if name.startswith(PREFIX) and path != keep and age > STALE_AFTER_S:
            shutil.rmtree(path, ignore_errors=True)


def use_source_keyed_cache(numba) -> str:
    """Point numba's cache at cache_dir() (before any core function is decorated); return it."""
    d, own = cache_dir()
    numba.config.CACHE_DIR = d
    if own:
        prune(os.path.dirname(d), d)    # the tree's own earlier sources' caches only take room
    return d


DISPATCHERS: list = []     # every function compiled through njit, for cache_misses()
_interpreting = False      # inside interpreting()


def _numba():
    """Return numba, imported (half a second) and its cache pointed at CACHE_DIR at first use.

    None when it is not installed (a hard dependency; this keeps the code importable).
    """
    global CACHE_DIR
    try:
        numba = _import_numba()
    except ImportError:  # pragma: no cover
        return None
    if "CACHE_DIR" not in globals():
        CACHE_DIR = use_source_keyed_cache(numba)
    return numba


def _import_numba():
    """Import numba without its import of coverage when no coverage run has imported it.

    numba imports coverage (a tenth of a second here; colcon's pytest-cov installs it) only to
    report compiled lines to a coverage run in progress. One that started has imported it
    already, and numba then finds it.
    """
    if "coverage" in sys.modules:
        import numba
        return numba
    sys.modules["coverage"] = None          # import coverage raises ImportError meanwhile
    try:
        import numba
    finally:
        del sys.modules["coverage"]
    return numba


def __getattr__(name: str):
    # prange and CACHE_DIR import numba only when asked for (not inside interpreting()).
    if name == "prange":
        nb = None if _interpreting else _numba()
        return range if nb is None else nb.prange
    if name == "CACHE_DIR":
        _numba()
        return globals()["CACHE_DIR"]
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def njit(*args, **kwargs):
    """numba.njit, remembering the dispatcher (as a decorator with or without arguments).

    Inside interpreting(), or without numba, the function is returned as it is.
    """
    if args and callable(args[0]):
        return njit(**kwargs)(args[0])

    def decorate(f):
        nb = None if _interpreting else _numba()
        if nb is None:
            return f
        d = nb.njit(*args, **kwargs)(f)
        DISPATCHERS.append(d)
        return d
    return decorate


@contextlib.contextmanager
def interpreting(on: bool = True):
    """Inside (if on), njit returns the functions it decorates as they are, plain Python.

    numba decorates at import, so this holds for the modules first imported inside, and they
    stay plain for the rest of the process: for a command's own process that runs briefly
    (wip-simulate), before it has imported any compiled module. numba itself is not imported.
    """
    global _interpreting
    old, _interpreting = _interpreting, _interpreting or on
    try:
        yield
    finally:
        _interpreting = old


def plain_module(name: str) -> types.ModuleType:
    """Return a copy of the core's module name, its njit functions plain Python; numba unused.

    The copy is not in sys.modules and the module itself is not touched: for a handful of
    calls in a process that runs nothing compiled (the gains check in the PID node and the
    bring-up), where importing numba and loading compiled code would cost about a second
    against microseconds for the calls. The module's own imports are the usual ones, so its
    njit callees must be its own functions, as the kernel's are. The arithmetic is the same
    IEEE double arithmetic (nothing is compiled with fastmath); test_stability compares.
    """
    spec = importlib.util.find_spec(name)
    module = importlib.util.module_from_spec(spec)
    with interpreting():
        spec.loader.exec_module(module)
    return module


def cache_misses() -> int:
    """How many signatures this process compiled instead of loading them from the cache."""
    return sum(sum(d.stats.cache_misses.values()) for d in DISPATCHERS)
