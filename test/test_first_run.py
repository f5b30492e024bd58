"""The first run on a fresh machine: nodes that find numba's cache cold start anyway.

Whatever ran before, this test starts from an empty NUMBA_CACHE_DIR, so no earlier test can
have warmed what it checks. The cache lock and the heartbeat are tested without DDS too.
"""
import os
import subprocess
import sys
import threading
import time

import pytest

from ros_util import ROOT, bringup, needs_netns, procs, ros_env  # noqa: F401 (fixture)
from wip_core.compiled import precompile


@pytest.mark.long
@needs_netns
def test_lockstep_bringup_with_an_empty_cache_compiles_and_runs(procs, tmp_path):  # noqa: F811
    env = ros_env()
    env["NUMBA_CACHE_DIR"] = str(tmp_path / "numba")
    # The plant and the observer compile into the one empty cache at once (in turns: the
    # second says it waits); the bring-up waits for them: its 20 s of allowed silence is
    # shorter than the compile.
    code, s, out = bringup(procs, env, ["--mode", "lockstep", "--duration", "20",
                                        "--set", "observer.method=inversion",
                                        "--set", "ros.startup_timeout=20"], 900, tmp_path)
    assert code == 0, out[-3000:]
    assert s["plant"]["periods"] == 200 and not s["plant"]["fallen"]
    assert s["observer"]["updates"] == 201
    # Whichever takes the lock first compiles; the other says it waits, then compiles what
    # the first left (or nothing: the observer's loop holds the plant's parts).
    compiled = [n for n in ("wip_plant", "wip_observer")
                if f"[{n}]: compiling the core's numba code for the " in out]
    waited = [n for n in ("wip_plant", "wip_observer")
              if f"[{n}]: waiting for another process that holds the core's numba" in out]
    assert len(waited) == 1 and set(compiled) - set(waited), out[-3000:]
    assert "still compiling" in out and "still waiting" in out and "compiled in" in out
    assert "No transition matching" not in out          # one request per transition
    # What they wrote is whole: a third process loads both loops without compiling.
    probe = ("from wip_core import params as P\nfrom wip_core.compiled import jit\n"
             "from wip_core.harness import loop\n"
             "for m in ('exact', 'inversion'):\n"
             "    loop.warm_up(dict(P.defaults(), **{'observer.method': m}))\n"
             "print(jit.cache_misses())\n")
    r = subprocess.run([sys.executable, "-c", probe], env=env, cwd=ROOT, capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0 and r.stdout.strip() == "0", r.stdout + r.stderr


HOLD = ("import sys, time\nfrom wip_core.compiled.precompile import cache_lock\n"
        "with cache_lock():\n    print('in', flush=True)\n    time.sleep(float(sys.argv[1]))\n")


def holding_the_lock(env: dict, seconds: float) -> subprocess.Popen:
    """Start a process that holds the cache's lock for seconds; return once it holds it."""
    first = subprocess.Popen([sys.executable, "-c", HOLD, str(seconds)], env=env,
                             stdout=subprocess.PIPE, text=True)
    assert first.stdout.readline().strip() == "in"
    return first


def test_cache_lock_makes_processes_take_turns(tmp_path):
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path))
    first = holding_the_lock(env, 1.5)
    t0 = time.monotonic()
    second = subprocess.run([sys.executable, "-c", HOLD, "1.5"], env=env, capture_output=True,
                            text=True, timeout=60)
    waited = time.monotonic() - t0
    first.wait(30)
    assert second.returncode == 0 and second.stdout.strip() == "in"
    assert waited >= 1.5 + 0.5, waited     # it waited for the first, then held the lock itself


def test_a_process_waiting_for_another_s_compile_says_so(tmp_path):
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path))
    # The first holds the lock until told, however long the second takes to start (on a
    # loaded machine more than a second): it lets go once the second has said it still waits.
    hold = ("import sys\nfrom wip_core.compiled.precompile import cache_lock\n"
            "with cache_lock():\n    print('in', flush=True)\n    sys.stdin.readline()\n")
    first = subprocess.Popen([sys.executable, "-c", hold], env=env, stdin=subprocess.PIPE,
                             stdout=subprocess.PIPE, text=True)
    assert first.stdout.readline().strip() == "in"
    watchdog = threading.Timer(60, first.kill)      # a second that never speaks ends the test
    watchdog.start()
    # The second one runs what a node runs (precompile.warm) in a lock the first one holds.
    probe = ("import threading\nfrom wip_core.compiled import precompile\n"
             "waiting, started = threading.Event(), threading.Event()\n"
             "with precompile.Heartbeat(print, 'compiling', after=0.1, every=0.3, "
             "started=started, waiting=waiting, waited='waiting for the other'):\n"
             "    with precompile.cache_lock(waiting):\n"
             "        pass\n")
    second = subprocess.Popen([sys.executable, "-u", "-c", probe], env=env,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    said = []
    while not any(s.startswith("still waiting") for s in said):
        line = second.stdout.readline()
        if not line:
            break
        said.append(line.strip())
    first.communicate("go\n", timeout=30)
    watchdog.cancel()
    out, err = second.communicate(timeout=60)
    said += out.splitlines()
    assert second.returncode == 0, err
    assert said[0] == "waiting for the other", said
    assert any(s.startswith("still waiting") for s in said), said
    assert said[-1].startswith("ready (after the other process's turn) in"), said


def test_cache_lock_does_not_call_an_uncontended_lock_a_wait(tmp_path, monkeypatch):
    from wip_core.compiled import jit
    monkeypatch.setattr(jit, "CACHE_DIR", str(tmp_path / "numba-x"))
    waiting = threading.Event()
    with precompile.cache_lock(waiting):
        pass
    assert not waiting.is_set()


def test_heartbeat_speaks_only_when_slow():
    said = []
    with precompile.Heartbeat(said.append, "compiling", after=0.2, every=0.2):
        pass
    assert said == []
    with precompile.Heartbeat(said.append, "compiling", after=0.1, every=0.2):
        time.sleep(0.75)
    assert said[0] == "compiling" and said[-1].startswith("compiled in")
    assert 2 <= sum(s.startswith("still compiling") for s in said) <= 4


def test_heartbeat_says_nothing_more_after_a_failure():
    said = []
    hb = precompile.Heartbeat(said.append, "compiling", after=0.05, every=10)
    try:
        with hb:
            time.sleep(0.2)
            raise RuntimeError("broken")
    except RuntimeError:
        pass
    assert said == ["compiling"] and not hb._thread.is_alive()


HELP_IMPORTS = """
import sys
import importlib
module, func, *argv = sys.argv[1:]
try:
    getattr(importlib.import_module(module), func)(argv)
except SystemExit as e:
    assert e.code in (0, None), e.code
heavy = sorted(m for m in ("rclpy", "numba", "scipy.stats", "matplotlib", "filterpy")
               if m in sys.modules)
print(",".join(heavy))
"""


def test_the_gains_check_imports_no_numba():
    """The PID node and the bring-up check the gains on a plain copy of the kernel."""
    probe = ("import sys\nfrom wip_core import params as P\n"
             "from wip_core.control import stability as S\n"
             "print(S.check_gains(P.defaults()).stable, 'numba' in sys.modules)\n")
    r = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                       timeout=60)
    assert r.stdout.split() == ["True", "False"], r.stdout + r.stderr[-2000:]


def test_help_imports_neither_rclpy_nor_numba():
    """--help of the nodes and of the tools that simulate or analyse answers from the
    argument parser and the parameter tables: no ROS, no compiled core, no statistics."""
    for argv in (["wip_sim_node.cli", "main", "wip-plant", "--help"],
                 ["wip_observer_node.cli", "main", "wip-observer", "-h"],
                 ["wip_pid_node.cli", "main", "wip-pid", "--help"],
                 ["wip_core.harness.simulate", "main", "--help"],
                 ["wip_bringup.bringup", "main", "--help"],
                 ["wip_tools.analyze", "main", "--help"],
                 ["wip_tools.montecarlo_cli", "main", "--help"],
                 ["wip_foxglove.cli", "main", "wip-foxglove", "--help"]):
        r = subprocess.run([sys.executable, "-c", HELP_IMPORTS, *argv], capture_output=True,
                           text=True, timeout=60)
        assert r.returncode == 0, (argv, r.stderr[-2000:])
        heavy = r.stdout.splitlines()[-1]
        assert "usage:" in r.stdout and heavy == "", (argv, heavy, r.stderr[-500:])


SIMULATE = """
import sys
from wip_core.harness import simulate
duration, out, own = sys.argv[1:]
code = simulate.main(["--duration", duration, "--out", out], own_process=own == "own")
print(code, "numba" in sys.modules)
"""


def test_a_short_wip_simulate_is_interpreted_with_the_compiled_rows(tmp_path):
    """A run shorter than loading the compiled loop takes is interpreted, without numba, and
    writes the compiled loop's file byte for byte; a longer one loads the compiled loop."""
    from wip_core.harness import fastloop_scope
    from wip_core import params
    p = params.defaults()
    limit = fastloop_scope.INTERPRET_UP_TO_SUBSTEPS / params.substeps(p["dt"], p["h"]) * p["dt"]
    assert fastloop_scope.interpret_quicker(p, limit)
    assert not fastloop_scope.interpret_quicker(p, limit + p["dt"])
    assert not fastloop_scope.interpret_quicker(dict(p, **{"observer.method": "ukf"}), 1.0)
    got = {}
    for duration, own in (("1", "own"), ("1", "library"), (str(limit + 1), "own")):
        out = tmp_path / f"{duration}-{own}.csv"
        r = subprocess.run([sys.executable, "-c", SIMULATE, duration, str(out), own], cwd=ROOT,
                           capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, r.stderr[-2000:]
        got[duration, own] = r.stdout.split()[-2:]
    assert got == {("1", "own"): ["0", "False"], ("1", "library"): ["0", "True"],
                   (str(limit + 1), "own"): ["0", "True"]}
    assert (tmp_path / "1-own.csv").read_bytes() == (tmp_path / "1-library.csv").read_bytes()


def test_heartbeat_does_not_call_a_slow_cache_load_compiling():
    said, started = [], threading.Event()
    with precompile.Heartbeat(said.append, "compiling", after=0.05, every=0.2,
                              started=started):
        time.sleep(0.3)                 # slow, but numba has not started compiling
    assert said == []
    with precompile.Heartbeat(said.append, "compiling", after=0.05, every=10,
                              started=started):
        time.sleep(0.2)
        started.set()
        time.sleep(0.3)
    assert said[0] == "compiling" and said[-1].startswith("compiled in")


def test_numba_s_compile_event_is_what_sets_started():
    from wip_core.compiled import jit
    with precompile.compiling() as started:
        jit.njit(lambda x: x + 1)(1)          # a new function: compiled, never cached
    assert started.is_set()
    with precompile.compiling() as started:
        pass
    assert not started.is_set()


def test_the_bringup_s_summary_of_a_plant_that_never_configured():
    from wip_bringup.bringup import format_summary
    from wip_core import params
    from wip_sim_node.status import run_stats
    never = run_stats(None, None, "lockstep", None)
    text = format_summary(params.defaults(), {"plant": never}, 1.0)
    assert text.splitlines()[0] == "wip-bringup: mode=lockstep: the plant was never configured"
