"""wip-montecarlo --backend dask on a real cluster: a scheduler and two worker processes.

The way a user who outgrows one machine runs it: `dask scheduler`, `dask worker` processes
(one thread each), then `wip-montecarlo --backend dask --scheduler tcp://HOST:PORT`. Here
every endpoint is on 127.0.0.1 (scheduler, nannies, workers and their HTTP servers), and
test_cluster_listens_on_loopback_only checks that. The results must not depend on the
backend, the thread count or the number of workers: each trajectory seeds its own generator.
"""
import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass

import numba
import numpy as np
import pytest

from wip_core import params
from wip_tools import mc_engine
from wip_tools import montecarlo

from conftest import CONFIG, ROOT

LOOPBACK = "127.0.0.1"
BIN = os.path.dirname(sys.executable)
NEAR = "initial.beta_dot=0.05"
# 7 trajectories in chunks of 2: a short last chunk, 4 tasks per setting, 8 in all.
NOISES, LEVEL, DT, WIDTHS, N_TRAJ, CHUNK, DURATION, SEED = (
    ["paper_relative", "paper_additive"], 0.01, 0.1, [0.01, 0.05], 7, 2, 60.0, 3)
GRID = ["--config", CONFIG, "--set", NEAR, "--noise", ",".join(NOISES), "--levels", str(LEVEL),
        "--dt", str(DT), "--widths", ",".join(map(str, WIDTHS)), "--trajectories", str(N_TRAJ),
        "--chunk", str(CHUNK), "--duration", str(DURATION), "--seed", str(SEED),
        "--no-law", "--no-plots"]
FIELDS = ("sums_true", "counts_true", "hist_true", "sums_obs", "counts_obs", "hist_obs", "info",
          "final")
START_TIMEOUT = 60.0


@dataclass
class Cluster:
    address: str
    procs: list
    logs: list


def _log_tails(logs) -> str:
    return "\n".join(f"--- {f}:\n{open(f, errors='replace').read()[-1500:]}" for f in logs)


def _start(argv, log, env):
    # A session of its own, so teardown can end the nanny's worker child with its parent.
    with open(log, "w") as fh:
        return subprocess.Popen(argv, stdout=fh, stderr=subprocess.STDOUT, env=env, cwd=ROOT,
                                start_new_session=True)


def _stop(procs) -> None:
    for p in reversed(procs):
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGTERM)
    for p in reversed(procs):
        try:
            p.wait(timeout=15)
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait(timeout=15)


def _wait_for_address(path, procs, logs) -> str:
    deadline = time.monotonic() + START_TIMEOUT
    while time.monotonic() < deadline:
        if any(p.poll() is not None for p in procs):
            pytest.fail("the dask scheduler exited\n" + _log_tails(logs))
        try:
            with open(path) as fh:
                return json.load(fh)["address"]
        except (OSError, ValueError, KeyError):
            # Not written yet, or caught half-written.
            time.sleep(0.1)
    pytest.fail("no scheduler file within the timeout\n" + _log_tails(logs))


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """Yield a scheduler and two one-thread workers, separate processes, on 127.0.0.1 only."""
    pytest.importorskip("distributed")
    from distributed import Client

    # Compile (or load numba's cache) here once: the workers and the CLI runs then only load.
    mc_engine.simulate_batch(params.load(CONFIG), 5, [0, 1], WIDTHS)
    d = tmp_path_factory.mktemp("dask")
    sched_file = str(d / "scheduler.json")
    # One numba thread per worker: two workers are then two cores, not four threads on two.
    env = {**os.environ, "NUMBA_NUM_THREADS": "1"}
    http = ["--no-dashboard", "--dashboard-address", f"{LOOPBACK}:0"]
    procs, logs = [], []
    try:
        logs.append(str(d / "scheduler.log"))
        # --idle-timeout and --death-timeout: should this process die without its teardown,
        # the cluster does not outlive it for long.
        procs.append(_start([sys.executable, "-m", "dask", "scheduler", "--host", LOOPBACK,
                             "--port", "0", *http, "--scheduler-file", sched_file,
                             "--idle-timeout", "600"], logs[-1], env))
        address = _wait_for_address(sched_file, procs, logs)
        assert address.startswith(f"tcp://{LOOPBACK}:"), address
        for i in (1, 2):
            logs.append(str(d / f"worker{i}.log"))
            procs.append(_start([sys.executable, "-m", "dask", "worker", address,
                                 "--host", LOOPBACK, "--nthreads", "1", *http,
                                 "--name", f"mc-{i}", "--local-directory", str(d / f"w{i}"),
                                 "--death-timeout", "60"], logs[-1], env))
        with Client(address, timeout=START_TIMEOUT) as client:
            deadline = time.monotonic() + START_TIMEOUT
            while len(client.scheduler_info()["workers"]) < 2:
                if time.monotonic() > deadline or any(p.poll() is not None for p in procs):
                    pytest.fail("two dask workers did not register\n" + _log_tails(logs))
                time.sleep(0.1)
        yield Cluster(address, procs, logs)
    finally:
        _stop(procs)


def _executed(client) -> dict:
    return client.run(lambda dask_worker: dask_worker.state.executed_count)


def test_cluster_listens_on_loopback_only(cluster):
    import psutil
    from distributed import Client

    with Client(cluster.address, timeout=START_TIMEOUT) as client:
        info = client.scheduler_info()
    assert len(info["workers"]) == 2
    for addr, w in info["workers"].items():
        assert addr.startswith(f"tcp://{LOOPBACK}:") and w["host"] == LOOPBACK, (addr, w)
        assert w["nanny"].startswith(f"tcp://{LOOPBACK}:"), w["nanny"]
        assert w["nthreads"] == 1
    listening = 0
    for p in cluster.procs:
        top = psutil.Process(p.pid)
        for q in [top] + top.children(recursive=True):
            for c in q.net_connections(kind="inet"):
                assert c.laddr.ip == LOOPBACK, (q.cmdline(), c)
                assert not c.raddr or c.raddr.ip == LOOPBACK, (q.cmdline(), c)
                listening += c.status == psutil.CONN_LISTEN
    # Scheduler: comm + HTTP; per worker: nanny + worker comm + worker HTTP.
    assert listening >= 2 + 2 * 3


def test_cli_results_do_not_depend_on_backend_threads_or_workers(cluster, tmp_path):
    from distributed import Client

    runs = {"local, 1 thread": (["--backend", "local"], "1"),
            "local, 2 threads": (["--backend", "local"], "2"),
            "dask, 2 workers": (["--backend", "dask", "--scheduler", cluster.address], "1")}
    tables = {}
    with Client(cluster.address, timeout=START_TIMEOUT) as client:
        before = _executed(client)
        for k, (name, (backend, threads)) in enumerate(runs.items()):
            out = tmp_path / f"run{k}"
            r = subprocess.run([os.path.join(BIN, "wip-montecarlo"), *GRID, *backend,
                                "--out-dir", str(out)], capture_output=True, text=True,
                               timeout=120, cwd=ROOT,
                               env={**os.environ, "NUMBA_NUM_THREADS": threads})
            assert r.returncode == 0, f"{name}:\n{r.stdout[-2000:]}\n{r.stderr[-3000:]}"
            tables[name] = (out / "montecarlo.csv").read_text()
        after = _executed(client)
    # Both worker processes did part of the grid (8 tasks), nothing was run on the client.
    assert len(after) == 2 and all(after[w] > before.get(w, 0) for w in after), (before, after)
    assert sum(after.values()) - sum(before.values()) == len(NOISES) * -(-N_TRAJ // CHUNK)
    lines = tables["local, 1 thread"].splitlines()
    assert len(lines) == 1 + len(NOISES) * len(WIDTHS) * 2
    for name, text in tables.items():
        assert text == tables["local, 1 thread"], name


def test_grid_arrays_are_bit_identical_on_threads_and_workers(cluster):
    from distributed import Client

    p = params.load(CONFIG, [NEAR, "observer.method=inversion"])
    args = (p, NOISES, [LEVEL], [DT], WIDTHS, N_TRAJ, DURATION, SEED, CHUNK)
    results = {}
    before = numba.get_num_threads()
    with open(os.devnull, "w") as null:
        try:
            # 2 threads needs NUMBA_NUM_THREADS >= 2 here; the CLI test sets it itself.
            for th in sorted({1, min(2, numba.config.NUMBA_NUM_THREADS)}):
                numba.set_num_threads(th)
                results[f"local, {th} thread(s)"] = montecarlo.run_grid(*args, stream=null)[1]
        finally:
            numba.set_num_threads(before)
        # With a client of the caller's current, as in a notebook: run_grid uses its own.
        with Client(cluster.address, timeout=START_TIMEOUT):
            results["dask, 2 workers"] = montecarlo.run_grid(
                *args, backend="dask", scheduler=cluster.address, stream=null)[1]
    ref = results["local, 1 thread(s)"]
    assert len(ref) == len(NOISES)
    # The noise is not trivial: trajectories of the additive setting differ from each other.
    assert not np.array_equal(ref[1].final[0], ref[1].final[1])
    for name, res in results.items():
        for cell, r in res.items():
            assert r.info.shape[0] == N_TRAJ
            for f in FIELDS:
                np.testing.assert_array_equal(getattr(r, f), getattr(ref[cell], f),
                                              err_msg=f"{name}, setting {cell}, {f}")
