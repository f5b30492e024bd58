"""Filling numba's cache: once at set-up (wip-compile), and what a node does when it is cold.

Compiling the core takes about a minute on two cores; loading it from the cache takes a
second or two. `wip-compile` (wip_tools.compile, run by scripts/ensure-venv.sh and after
`colcon build`) compiles every configuration the suite ships. A node loads its part of the
core when it is configured (warm), so that its first control periods run compiled code; if
the cache is cold it compiles then, saying so every few seconds, which is what tells a
lifecycle manager (wip-bringup) that it is busy rather than hung.

Processes that fill one cache at once take turns (an flock on the cache's base directory):
the second finds the first one's work and loads it. numba writes each cache file by atomic
rename, but a function's index is read, extended and written whole, so two processes compiling
the same function at once could each drop the other's entry.
"""
from __future__ import annotations

import contextlib
import fcntl
import os
import threading
import time

from wip_core.compiled import jit

SAY_AFTER_S = 2.0       # an idle machine's cache load takes well under this
EVERY_S = 5.0           # how often a compiling process says it still is
COLD_START = ("compiling the core's numba code{what} (a first start after install or after "
              "wip_core changed: about a minute on two cores; `wip-compile` does it ahead)")
WAITING = ("waiting for another process that holds the core's numba cache{what} (it loads "
           "the core from there, or compiles it: a first start after install or after "
           "wip_core changed)")


@contextlib.contextmanager
def cache_lock(waiting: threading.Event | None = None):
    """Hold the cache's lock (the base directory's .lock file) for the block.

    waiting, if given, is set while another process holds it and this one waits.
    """
    base = os.path.dirname(jit.CACHE_DIR)
    os.makedirs(base, exist_ok=True)
    with open(os.path.join(base, ".lock"), "a+b") as fh:
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            if waiting is not None:
                waiting.set()
            fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


class Heartbeat:
    """Say what a slow block does: once after SAY_AFTER_S, then every EVERY_S, then its end.

    With started (a threading.Event) it speaks only once that is set as well: a cache load
    that takes long on a loaded machine is not a compile. With waiting (an Event set while
    the block waits for the cache's lock that another process holds, cache_lock) it speaks of
    that wait too (waited: its first line): a lifecycle manager that times silence must hear
    the waiter.
    """

    def __init__(self, say, first: str, after: float = SAY_AFTER_S, every: float = EVERY_S,
                 started: threading.Event | None = None, waiting: threading.Event | None = None,
                 waited: str = ""):
        self.say, self.first, self.after, self.every = say, first, after, every
        self.started, self.waiting, self.waited = started, waiting, waited
        self.spoke = False
        self._done = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self.t0 = time.monotonic()

    def _compiling(self) -> bool:
        return self.started is None or self.started.is_set()

    def _waiting(self) -> bool:
        return self.waiting is not None and self.waiting.is_set() and not self._compiling()

    def _run(self) -> None:
        if self._done.wait(self.after):
            return
        while not (self._compiling() or self._waiting()):
            if self._done.wait(0.1):
                return
        self.spoke = True
        self.say(self.waited if self._waiting() else self.first)
        told_compiling = not self._waiting()
        next_t = time.monotonic() + self.every
        while not self._done.wait(min(0.1, self.every)):
            if self._compiling() and not told_compiling:    # the wait is over, a compile began
                told_compiling = True
                self.say(self.first)
            if time.monotonic() >= next_t:
                next_t += self.every
                what = "waiting" if self._waiting() else "compiling"
                self.say(f"still {what} ({time.monotonic() - self.t0:.0f} s)")

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._done.set()
        self._thread.join()
        if self.spoke and exc[0] is None:
            done = "compiled" if self._compiling() else "ready (after the other process's turn)"
            self.say(f"{done} in {time.monotonic() - self.t0:.0f} s (cached from now on)")
        return False


def warm(fill, what: str = "", say=None) -> float:
    """Run fill() in the cache's lock; return its seconds.

    fill compiles or loads compiled code (a node's: harness.loop.warm_up).

    say(text) hears of a cold cache (after SAY_AFTER_S, then every EVERY_S); what names the
    part in that message (e.g. " for the plant").
    """
    t0 = time.monotonic()
    waiting = threading.Event()
    with compiling() as started:
        with Heartbeat(say or (lambda text: None), COLD_START.format(what=what),
                       started=started, waiting=waiting, waited=WAITING.format(what=what)):
            with cache_lock(waiting):
                fill()
    return time.monotonic() - t0


@contextlib.contextmanager
def compiling():
    """Yield an Event that numba sets when it starts compiling a function (not loading one)."""
    from numba.core import event
    started = threading.Event()

    class Started(event.Listener):
        def on_start(self, ev):
            started.set()

        def on_end(self, ev):
            pass

    with event.install_listener("numba:compile", Started()):
        yield started
