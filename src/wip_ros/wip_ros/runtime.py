"""What every node's main() shares: start-up errors, clean shutdown, a summary line, counters."""
from __future__ import annotations

import json
import os
import signal
import sys
import time
from collections import Counter

import rclpy
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.task import Future

from wip_core import params

from . import discovery, entry, node_args, scheduling
from .contract import SUMMARY_PREFIX
from .node_params import check_command_line, check_params_files


def print_summary(node_name: str, summary: dict, tty: bool | None = None) -> None:
    """Print the summary: for a person at a terminal as lines, else one JSON line.

    The JSON line (SUMMARY_PREFIX) is what wip-bringup and the benchmarks parse from a pipe.
    """
    tty = sys.stdout.isatty() if tty is None else tty
    if tty:
        print(summary_text(node_name, summary), flush=True)
        return
    print(SUMMARY_PREFIX + json.dumps({"node": node_name, **summary}, default=float), flush=True)


def _value_text(v) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, dict):
        return ", ".join(f"{k}={_value_text(x)}" for k, x in v.items()) or "-"
    if isinstance(v, (list, tuple)):
        return ", ".join(_value_text(x) for x in v) or "-"
    return str(v)


def summary_text(node_name: str, summary: dict) -> str:
    """Return the summary as 'name: value' lines (nested groups indented under their name)."""
    lines = [f"{node_name}: summary"]

    def add(d: dict, indent: str) -> None:
        for k, v in d.items():
            if isinstance(v, dict) and v and any(isinstance(x, (dict, list)) for x in v.values()):
                lines.append(f"{indent}{k}:")
                add(v, indent + "  ")
            elif isinstance(v, dict) and len(v) > 4:
                lines.append(f"{indent}{k}:")
                add(v, indent + "  ")
            else:
                lines.append(f"{indent}{k}: {_value_text(v)}")

    add(summary, "  ")
    return "\n".join(lines)


class Usage:
    """CPU seconds of this process from its first data message to the end of the run.

    So the figure is the steady loop's, without start-up (imports, JIT).
    """

    def __init__(self):
        self._c0 = self._w0 = None
        self._c1 = self._w1 = None

    def active(self) -> None:
        if self._c0 is None:
            self._c0, self._w0 = time.process_time(), time.monotonic()

    def stop(self) -> None:
        if self._c0 is not None and self._c1 is None:
            self._c1, self._w1 = time.process_time(), time.monotonic()

    def as_dict(self) -> dict:
        if self._c0 is None:
            return {}
        c1 = self._c1 if self._c1 is not None else time.process_time()
        w1 = self._w1 if self._w1 is not None else time.monotonic()
        wall = max(w1 - self._w0, 1e-9)
        return {"cpu_run_s": c1 - self._c0, "wall_run_s": wall,
                "cpu_percent": 100.0 * (c1 - self._c0) / wall}


class Throttled:
    """Counted rejections, logged at most once per period per kind (the count says the rest)."""

    def __init__(self, logger, period_s: float = 1.0):
        self.logger = logger
        self.period = period_s
        self.counts: Counter = Counter()
        self._last: dict = {}

    def reject(self, kind: str, detail: str) -> None:
        self.counts[kind] += 1
        now = time.monotonic()
        if now - self._last.get(kind, -1e9) >= self.period:
            self._last[kind] = now
            self.logger.warning(f"rejected ({kind}, {self.counts[kind]} so far): {detail}")

    @property
    def total(self) -> int:
        return sum(self.counts.values())


def wall_or_node_clock_ns(node):
    """Return a now() in ns for the node's clock.

    time.time_ns while the node is not on sim time (rclpy's Clock.now() builds two Python
    objects per call, ~35 us here, paid on every message), else the node clock's.
    """
    if not node.get_parameter("use_sim_time").value:
        return time.time_ns
    clock = node.get_clock()
    return lambda: clock.now().nanoseconds


def make_executor(kind: str | None = None):
    """Make the executor: by default rclpy's C++ EventsExecutor (Jazzy, experimental).

    It cuts the per-callback cost several-fold; WIP_EXECUTOR=single selects the classic
    SingleThreadedExecutor.
    """
    if (kind or os.environ.get("WIP_EXECUTOR", "events")) == "events":
        try:
            from rclpy.experimental import EventsExecutor
            return EventsExecutor()
        except ImportError:
            pass
    return SingleThreadedExecutor()


SPIN_SLICE_S = 0.1   # the longest the spin loop goes without looking at rclpy.ok() / node.done


def spin(ex, node) -> None:
    """Run node's callbacks until Ctrl-C / SIGTERM / shutdown, or node.done.

    The EventsExecutor's spin_once returns after one callback, and the Python loop around it
    with its GIL round trip costs about what a 1 kHz topic's callback itself does. A node that
    never sets done itself (``ends_itself`` False) spins in slices of SPIN_SLICE_S, the
    callbacks run back to back in C++; a signal still ends the slice at once (the executor's
    own handler). Any other node, or the classic executor, is checked after each callback.
    A signal that shuts the context down between the check and the next spin call makes that
    call fail (ExternalShutdownException, or RCLError from the classic executor's wait set):
    that is the same stop, not an error.
    """
    try:
        if getattr(node, "ends_itself", True) or isinstance(ex, Executor):
            while rclpy.ok() and not node.done:
                ex.spin_once(timeout_sec=SPIN_SLICE_S)
            return
        while rclpy.ok() and not node.done:
            spin_slice(ex, SPIN_SLICE_S)
    except Exception:
        if rclpy.ok():
            raise


def spin_slice(ex, seconds: float) -> None:
    """Run the events executor's callbacks back to back for seconds (the classic one: one)."""
    if isinstance(ex, Executor):
        ex.spin_once(timeout_sec=seconds)
    else:
        # A fresh future per slice: each call adds a done callback to the one it is given.
        ex.spin_until_future_complete(Future(), timeout_sec=seconds)


def quiet_stop_signals() -> None:
    """SIGINT and SIGTERM stop the node without a KeyboardInterrupt inside a callback.

    rclpy's handler (installed at init, it calls the one before it) shuts the context down and
    wakes the executor, so the spin loop ends; Python's own SIGINT handler would then raise
    KeyboardInterrupt in whatever callback runs, which the events executor logs as FATAL with
    a traceback on every normal stop.
    """
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda signum, frame: None)


def run(make_node, name: str, argv=None) -> int:
    """Run a node: rclpy.init, build it, spin, print its summary, shut down.

    Building the node can fail with ParameterError -> exit 2 naming the parameter; it spins
    until Ctrl-C / SIGTERM / node.done.
    """
    argv = argv if argv is not None else sys.argv
    # All of this before rclpy.init: --help or a mistake must not start a DDS participant.
    if node_args.wants_help(argv):
        entry.print_help(make_node.__module__, name, getattr(make_node, "role", None))
        return 0
    try:
        node_args.check_user_args(name, argv)
        check_params_files(argv)
        node_args.check_names(argv)
    except (params.ParameterError, node_args.ArgumentError) as e:
        msg = str(e) if str(e).startswith(name) else f"{name}: {e}"
        print(msg, file=sys.stderr, flush=True)
        return 2
    discovery.use_profile()
    quiet_stop_signals()
    rclpy.init(args=argv)
    node = None
    sched = {}
    code = 0
    try:
        try:
            check_command_line(argv)
            node = make_node()
            sched = scheduling.apply(node.cfg, getattr(node, "role", None))
        except params.ParameterError as e:
            print(f"{name}: {e}", file=sys.stderr, flush=True)
            return 2
        if not node.autostart():
            print(f"{name}: a start-up transition (ros.autostart) failed; see the log above",
                  file=sys.stderr, flush=True)
            code = 1
            node.done = True
        if sched["refused"]:
            node.get_logger().warning(f"scheduling not applied: {sched['refused']}")
        elif sched["cpu"] >= 0 or sched["realtime_priority"]:
            node.get_logger().info(f"scheduling: cpu={sched['cpu']} "
                                   f"SCHED_FIFO priority={sched['realtime_priority']}")
        ex = make_executor(getattr(node, "executor_kind", None))
        ex.add_node(node)
        prof = None
        if os.environ.get("WIP_PROFILE"):   # a directory: one cProfile dump per node
            import cProfile
            prof = cProfile.Profile()
            prof.enable()
        try:
            spin(ex, node)
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
        if prof is not None:
            prof.disable()
            prof.dump_stats(os.path.join(os.environ["WIP_PROFILE"], f"{name}.prof"))
        code = code or node.exit_code()
    finally:
        if node is not None:
            try:
                node.finish()
            except Exception as e:  # a summary must still be printed on a broken shutdown
                print(f"{name}: error while finishing: {e!r}", file=sys.stderr, flush=True)
            usage = getattr(node, "usage", None)
            if usage is not None:
                usage.stop()
            print_summary(name, {**node.summary(), **(usage.as_dict() if usage else {}),
                                 "lifecycle_state": node.state,
                                 "activations": node.activations, "scheduling": sched})
            node.destroy_node()
        rclpy.try_shutdown()   # a signal may have shut the context down already
    return code
