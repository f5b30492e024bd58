"""wip_ros.runtime.spin: how a node's executor is spun, each case in a process of its own.

The C++ events executor installs its own SIGINT / SIGTERM handlers, so each case runs in a
subprocess, as a node does.
"""
import json
import subprocess
import sys

import pytest

from ros_util import needs_netns, ros_env

PROBE = r'''
import json, os, signal, sys, time
import rclpy
from rclpy.executors import SingleThreadedExecutor
from wip_ros import runtime

kind, ends_itself = sys.argv[1], sys.argv[2] == "1"
# Slices far longer than a loaded machine's scheduling delays, so that a signal ending the
# slice at once is told apart from one waiting for the rest of it.
runtime.SPIN_SLICE_S = 2.0
rclpy.init()
node = rclpy.create_node("spin_probe")
node.done = False
node.ends_itself = ends_itself
calls = {"spin_once": 0, "spin_until_future_complete": 0}


class Recording:
    # The events executor (a C++ class), counting the spin calls made on it.
    def __init__(self, ex):
        self.ex = ex

    def spin_once(self, timeout_sec=None):
        calls["spin_once"] += 1
        self.ex.spin_once(timeout_sec=timeout_sec)

    def spin_until_future_complete(self, future, timeout_sec=None):
        calls["spin_until_future_complete"] += 1
        self.ex.spin_until_future_complete(future, timeout_sec=timeout_sec)


class Counted(SingleThreadedExecutor):
    def spin_once(self, timeout_sec=None):
        calls["spin_once"] += 1
        super().spin_once(timeout_sec=timeout_sec)

    def spin_until_future_complete(self, future, timeout_sec=None):
        calls["spin_until_future_complete"] += 1
        super().spin_until_future_complete(future, timeout_sec=timeout_sec)


if kind == "events":
    ex = runtime.make_executor("events")
    spun = Recording(ex)
else:
    ex = spun = Counted()
ex.add_node(node)
ticks, ended = [], {}


def tick():
    ticks.append(time.monotonic())
    if len(ticks) == 20:
        ended["at"] = time.monotonic()
        if ends_itself:
            node.done = True
        else:
            os.kill(os.getpid(), signal.SIGINT)     # what wip-bringup sends at the end


node.create_timer(0.005, tick)
try:
    runtime.spin(spun, node)
except KeyboardInterrupt:       # the classic executor: rclpy's handler raises it
    pass
print(json.dumps({"ticks": len(ticks), "calls": calls,
                  "return_s": time.monotonic() - ended["at"]}), flush=True)
'''


def probe(kind: str, ends_itself: bool) -> dict:
    r = subprocess.run([sys.executable, "-c", PROBE, kind, "1" if ends_itself else "0"],
                       env=ros_env(), capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout.strip().splitlines()[-1])


@needs_netns
def test_a_node_that_never_ends_itself_spins_in_slices_and_a_signal_ends_them_at_once():
    out = probe("events", False)
    assert out["ticks"] >= 20
    assert out["calls"]["spin_once"] == 0 and out["calls"]["spin_until_future_complete"] >= 1
    assert out["return_s"] < 1.0           # not the rest of the 2 s slice (1.9 s)


@needs_netns
def test_the_classic_executor_spins_once_per_callback_as_before():
    out = probe("single", False)
    assert out["ticks"] >= 20
    assert out["calls"]["spin_until_future_complete"] == 0 and out["calls"]["spin_once"] >= 20


@pytest.mark.parametrize("kind", ["events", "single"])
@needs_netns
def test_a_node_that_ends_itself_is_checked_after_each_callback(kind):
    out = probe(kind, True)
    assert out["ticks"] == 20               # not one callback after done
    assert out["calls"]["spin_until_future_complete"] == 0


RACE = r'''
import rclpy
from rclpy.executors import SingleThreadedExecutor
from wip_ros import runtime

kind = __import__("sys").argv[1]
rclpy.init()
node = rclpy.create_node("spin_race")
node.done, node.ends_itself = False, False
ex = runtime.make_executor(kind)
ex.add_node(node)
inner = ex.spin_once if kind == "single" else ex.spin_until_future_complete


def late_signal(*args, **kwargs):
    # A stop signal's handler runs after spin's rclpy.ok() check, before the executor waits.
    rclpy.shutdown()
    inner(*args, **kwargs)


if kind == "single":
    ex.spin_once = late_signal
    spun = ex
else:
    class Spun:
        spin_until_future_complete = staticmethod(late_signal)
    spun = Spun()
runtime.spin(spun, node)
print("returned", flush=True)
'''


@pytest.mark.parametrize("kind", ["events", "single"])
@needs_netns
def test_a_signal_between_the_ok_check_and_the_next_spin_ends_it_quietly(kind):
    r = subprocess.run([sys.executable, "-c", RACE, kind], env=ros_env(), capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 0 and r.stdout.split() == ["returned"], r.stderr[-2000:]
