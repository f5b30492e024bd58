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

import hashlib
import os
import shutil
import time

try:
    import numba
    from numba import prange
except ImportError:  # pragma: no cover
    # numba is a hard dependency; this keeps the code importable
    numba = None
    prange = range

PACKAGE = os.path.dirname(os.path.abspath(__file__))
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


def use_source_keyed_cache() -> str:
    """Point numba's cache at cache_dir() (before any core function is decorated); return it."""
    d, own = cache_dir()
    numba.config.CACHE_DIR = d
    if own:
        prune(os.path.dirname(d), d)    # the tree's own earlier sources' caches only take room
    return d


DISPATCHERS: list = []     # every function compiled through njit, for cache_misses()


def njit(*args, **kwargs):
    """numba.njit, remembering the dispatcher (as a decorator with or without arguments)."""
    if numba is None:  # pragma: no cover
        return args[0] if args and callable(args[0]) else (lambda f: f)
    if args and callable(args[0]):
        return njit(**kwargs)(args[0])

    def decorate(f):
        d = numba.njit(*args, **kwargs)(f)
        DISPATCHERS.append(d)
        return d
    return decorate


def cache_misses() -> int:
    """How many signatures this process compiled instead of loading them from the cache."""
    return sum(sum(d.stats.cache_misses.values()) for d in DISPATCHERS)


if numba is not None:
    CACHE_DIR = use_source_keyed_cache()
