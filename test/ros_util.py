"""Helpers for the multi-process ROS tests: a private DDS domain per test, bounded subprocesses.

The tests run inside scripts/in-netns.sh (./run-tests.sh), so DDS never leaves loopback; each
test still gets its own ROS_DOMAIN_ID and ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST.
"""
from __future__ import annotations

import itertools
import json
import os
import signal
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CONFIG = os.path.join(ROOT, "config", "wip.yaml")
_ids = itertools.count(1)


def in_netns() -> bool:
    return os.environ.get("WIP_IN_NETNS") == "1"


needs_netns = pytest.mark.skipif(not in_netns(), reason="ROS tests run in a private network "
                                 "namespace: ./run-tests.sh (scripts/in-netns.sh)")


@pytest.fixture
def procs():
    """Yield the test's subprocesses, all killed at teardown."""
    pr = Procs()
    yield pr
    pr.kill_all()


def ros_env(domain: int | None = None) -> dict:
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(domain if domain is not None else
                               (os.getpid() * 7 + next(_ids)) % 200 + 10)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    env["PYTHONUNBUFFERED"] = "1"
    return env


class Procs:
    """Subprocesses started by one test; all are killed at teardown."""

    def __init__(self):
        self.procs: list[subprocess.Popen] = []

    def start(self, argv, env, **kw) -> subprocess.Popen:
        pr = subprocess.Popen(argv, env=env, cwd=ROOT, start_new_session=True, text=True, **kw)
        self.procs.append(pr)
        return pr

    def kill_all(self) -> None:
        for pr in self.procs:
            if pr.poll() is None:
                try:
                    os.killpg(pr.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                pr.wait(10)


def bringup(procs: Procs, env: dict, args: list, timeout: float,
            tmp_path) -> tuple[int, dict, str]:
    """Run wip-bringup to completion (bounded); return (exit code, summaries, stdout)."""
    js = os.path.join(str(tmp_path), f"summary-{next(_ids)}.json")
    if not any(str(a).startswith("ros.command_timeout=") for a in args):
        # A lockstep period held for the default 1 s timeout changes the trajectory; on a
        # loaded CI machine a node can stall that long, so tests wait longer before holding.
        args = [*args, "--set", "ros.command_timeout=10.0"]
    argv = [sys.executable, "-m", "wip_bringup.bringup", "--config", CONFIG, "--quiet",
            "--json", js, *args]
    pr = procs.start(argv, env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    try:
        out, _ = pr.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(pr.pid, signal.SIGINT)
        out, _ = pr.communicate(timeout=20)
        raise AssertionError(f"wip-bringup {args} did not finish within {timeout} s:\n{out}")
    summaries = {}
    if os.path.exists(js):
        with open(js, encoding="utf-8") as fh:
            summaries = json.load(fh)
    return pr.returncode, summaries, out


def read_trace(path) -> list[list[str]]:
    with open(path, encoding="utf-8") as fh:
        rows = [line.rstrip("\n").split(",") for line in fh]
    return rows[1:]


@pytest.fixture
def probe():
    """Yield make(env, name) -> (node, executor): an rclpy node in this process.

    The node is on its own context, in the test's domain; destroyed at teardown.
    """
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    made = []

    def make(env, name="test_probe"):
        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
        ctx = rclpy.Context()
        rclpy.init(context=ctx, domain_id=int(env["ROS_DOMAIN_ID"]))
        node = rclpy.create_node(name, context=ctx)
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        made.append((ctx, node))
        return node, ex

    yield make
    for ctx, node in made:
        node.destroy_node()
        ctx.try_shutdown()


def spin_until(ex, cond, timeout: float, what: str) -> None:
    import time
    end = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > end:
            raise AssertionError(f"timed out waiting for {what}")
        ex.spin_once(timeout_sec=0.02)
