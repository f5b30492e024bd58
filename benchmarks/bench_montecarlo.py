"""Trajectory-periods per second: the Monte Carlo engine vs the single-trajectory simulator.

Measured side by side in one run, on the paper's parameters with the paper's uniform
relative errors (sensors.model = paper_relative, sensors.error_bound = --level) and the
corrected inversion observer (observer.method = inversion):
  1. wip_core.harness.loop.closed_loop (core sensors + InversionObserver + DiscretePID, one
     trajectory at a time) in a Python loop over trajectories: the same computation as
     the engine, bit for bit (test_montecarlo.py);
  2. the same loop with the noise-free ExactObserver (the cheapest the simulator gets:
     a lower bound for the ratio);
  3. the compiled engine (wip_tools.mc_engine.run_batch), numba threads = 1, 2 and all;
  4. wip-montecarlo's Dask backend: the same trajectories as tasks (montecarlo.run_chunk on
     montecarlo.make_chunks' chunks) on a scheduler and 1, then 2 worker processes that this
     script starts on 127.0.0.1 (one thread and NUMBA_NUM_THREADS=1 each, every port and
     HTTP server on loopback) and stops at the end.
Scaling is given as speed-up (rate / 1-core rate), parallel efficiency (rate / (cores x
1-core rate)) and the cost per trajectory-period as RK4 substeps per second per core. Each
rate is the best of --repeat timings (the engine's thread counts take turns). These are
measured figures, not assertions: other jobs on the machine lower them, the multi-core ones
most.
Usage: python benchmarks/bench_montecarlo.py [--trajectories N] [--duration T] [--no-dask]
"""
import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time

import numba
import numpy as np

from wip_core import params

LOOPBACK = "127.0.0.1"
START_TIMEOUT = 60.0


class LoopbackCluster:
    """A dask scheduler and worker processes, every endpoint bound to 127.0.0.1."""

    def __init__(self):
        self.dir = tempfile.mkdtemp(prefix="bench_montecarlo_dask_")
        # One numba thread per worker process: n workers are then n cores.
        self.env = {**os.environ, "NUMBA_NUM_THREADS": "1"}
        self.http = ["--no-dashboard", "--dashboard-address", f"{LOOPBACK}:0"]
        self.procs = []
        self.address = None
        self.failed = False

    def _start(self, name, argv):
        with open(os.path.join(self.dir, f"{name}.log"), "w") as fh:
            # A session of its own, so close() ends a nanny's worker child with its parent.
            self.procs.append(subprocess.Popen([sys.executable, "-m", "dask", *argv],
                                               stdout=fh, stderr=subprocess.STDOUT,
                                               env=self.env, start_new_session=True))

    def _fail(self, what):
        self.failed = True
        raise RuntimeError(f"{what}; logs in {self.dir}")

    def _check_alive(self):
        if any(p.poll() is not None for p in self.procs):
            self._fail("a dask process exited")

    def start_scheduler(self):
        path = os.path.join(self.dir, "scheduler.json")
        self._start("scheduler", ["scheduler", "--host", LOOPBACK, "--port", "0", *self.http,
                                  "--scheduler-file", path, "--idle-timeout", "3600"])
        deadline = time.monotonic() + START_TIMEOUT
        while self.address is None:
            self._check_alive()
            if time.monotonic() > deadline:
                self._fail(f"no dask scheduler within {START_TIMEOUT:g} s")
            try:
                with open(path) as fh:
                    self.address = json.load(fh)["address"]
            except (OSError, ValueError, KeyError):
                # Not written yet, or caught half-written.
                time.sleep(0.1)
        if not self.address.startswith(f"tcp://{LOOPBACK}:"):
            self._fail(f"the scheduler is not on loopback: {self.address}")
        return self.address

    def add_worker(self, client, n_expected):
        k = len(self.procs)
        self._start(f"worker{k}", ["worker", self.address, "--host", LOOPBACK,
                                   "--nthreads", "1", *self.http, "--name", f"bench-{k}",
                                   "--local-directory", os.path.join(self.dir, f"w{k}"),
                                   "--death-timeout", "60"])
        deadline = time.monotonic() + START_TIMEOUT
        while len(client.scheduler_info()["workers"]) < n_expected:
            self._check_alive()
            if time.monotonic() > deadline:
                self._fail(f"{n_expected} dask workers did not register")
            time.sleep(0.1)

    def close(self):
        for p in reversed(self.procs):
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGTERM)
        for p in reversed(self.procs):
            try:
                p.wait(timeout=15)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait(timeout=15)
        if not self.failed:
            shutil.rmtree(self.dir, ignore_errors=True)


def best_rate(fn, repeat):
    """Return the best trajectory-periods/s of `repeat` calls of fn() -> periods."""
    best = 0.0
    for _ in range(repeat):
        t0 = time.perf_counter()
        periods = fn()
        best = max(best, periods / (time.perf_counter() - t0))
    return best


def dask_rates(p, args, n, widths, print_row):
    """Time the Dask backend on 1 and 2 loopback workers; return {workers: rate}."""
    try:
        from dask.distributed import Client
    except ImportError:
        print("  Dask backend: dask.distributed is not installed, skipped")
        return {}
    from wip_tools import montecarlo

    chunk = args.dask_chunk or max(1, args.trajectories // 8)
    cells = [montecarlo.Cell(0, p["sensors.model"], p["sensors.error_bound"], p["dt"])]
    chunks = montecarlo.make_chunks(p, cells, n * p["dt"], args.trajectories, widths, chunk, 0,
                                    200)

    def run(client):
        parts = client.gather(client.map(montecarlo.run_chunk, chunks, pure=False))
        return sum(int(r.info[:, 0].sum()) for _c, _k, r in parts)

    cluster = LoopbackCluster()
    rates, end_to_end = {}, None
    try:
        address = cluster.start_scheduler()
        with Client(address, timeout=START_TIMEOUT) as client:
            for workers in (1, 2):
                cluster.add_worker(client, workers)
                # One real task per worker outside the timings: it loads the engine there,
                # and the scheduler imports wip_tools the first time it unpickles a task.
                for w in client.scheduler_info()["workers"]:
                    client.submit(montecarlo.run_chunk, chunks[0], workers=[w],
                                  pure=False).result()
                threads = client.run(numba.get_num_threads)
                if set(threads.values()) != {1}:
                    raise RuntimeError(f"workers' numba threads {threads}, expected 1 each")
                rates[workers] = best_rate(lambda: run(client), args.repeat)
            # What one wip-montecarlo run gets: its own client connected, the grid, closed.
            with open(os.devnull, "w") as null:
                end_to_end = best_rate(lambda: montecarlo.run_grid(
                    p, [p["sensors.model"]], [p["sensors.error_bound"]], [p["dt"]], widths,
                    args.trajectories, n * p["dt"], 0, chunk, backend="dask",
                    scheduler=address, stream=null)[3], args.repeat)
    finally:
        cluster.close()
    print(f"  Dask backend, scheduler + worker processes on {LOOPBACK} (1 thread, "
          f"NUMBA_NUM_THREADS=1 each), {len(chunks)} tasks of {chunk} trajectories, "
          "one client:")
    for workers, rt in rates.items():
        print_row(f"{workers} worker(s)", workers, rt, rates[1])
    print(f"    wip-montecarlo run_grid on 2 workers, connect to close (one run): "
          f"{end_to_end:.4g} periods/s")
    return rates


def c_per_core(engine_substeps: float, p: dict, repeat: int, duration: float = 5000.0) -> None:
    """Print the engine's RK4 substeps/s on one core against the C loop's (bench_kernel)."""
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    import bench_kernel
    with tempfile.TemporaryDirectory() as tmp:
        c = bench_kernel.c_loops(duration, repeat, tmp)
    if c is None:
        print("  C loop: no C compiler, not measured")
        return
    steps = round(duration / p["dt"]) * params.substeps(p["dt"], p["h"])
    for name in ("observed", "noise-free"):
        rate = steps / c[name]["loop"]
        print(f"  C loop ({name}, benchmarks/c/wip_loop.c -O2, T = {duration:g}): "
              f"{rate:10.4g} RK4 substeps/s; engine per core / C: {engine_substeps / rate:5.2f}"
              f"x (C is {rate / engine_substeps:4.2f}x faster; target: at most 3x)")


def main():
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--trajectories", type=int, default=256,
                    help="engine trajectories (32 run for ~0.1 s: the threads' start and "
                    "the last trajectories' imbalance then cost ~25 %% of the 2-core speed-up)")
    ap.add_argument("--loop-trajectories", type=int, default=2,
                    help="trajectories for the (slow) closed_loop baseline")
    ap.add_argument("--duration", type=float, default=200.0)
    ap.add_argument("--level", type=float, default=0.02)
    ap.add_argument("--repeat", type=int, default=5,
                    help="timings per engine / Dask figure; the best is reported")
    ap.add_argument("--dask-chunk", type=int, default=0,
                    help="trajectories per Dask task (default: --trajectories / 8)")
    ap.add_argument("--no-dask", action="store_true", help="leave out the Dask backend")
    args = ap.parse_args()

    from wip_core.estimation import ExactObserver
    from wip_core.harness.loop import closed_loop
    from wip_tools.mc_engine import simulate_batch

    p = params.validate({"sensors.model": "paper_relative", "sensors.error_bound": args.level,
                         "observer.method": "inversion"})
    n = int(round(args.duration / p["dt"]))
    nsub = params.substeps(p["dt"], p["h"])
    widths = [0.005, 0.01, 0.02, 0.05, 0.1]
    # Compile (or load numba's cache) outside the timings.
    simulate_batch(p, 5, [0, 1], widths)
    closed_loop(p, 5 * p["dt"])

    def loop(observer=None):
        t0 = time.perf_counter()
        periods = 0
        for j in range(args.loop_trajectories):
            res = closed_loop({**p, "seed": j}, args.duration,
                              observer=observer() if observer else None)
            periods += len(res.rows) - 1
        return periods / (time.perf_counter() - t0)

    noisy = loop()
    exact = loop(ExactObserver)

    def engine():
        r = simulate_batch(p, n, np.arange(args.trajectories), widths)
        return int(r.info[:, 0].sum())

    threads_all = numba.config.NUMBA_NUM_THREADS
    counts = sorted({1, min(2, threads_all), threads_all})
    rates = dict.fromkeys(counts, 0.0)
    # The thread counts take turns, so that a burst of other load on the host (they come and
    # go within seconds here) lowers each of them rather than one.
    for _ in range(args.repeat):
        for th in counts:
            numba.set_num_threads(th)
            rates[th] = max(rates[th], best_rate(engine, 1))
    numba.set_num_threads(threads_all)

    print(f"bench_montecarlo: load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores "
          "(other jobs slow both sides, the 2-thread engine most)")
    print(f"bench_montecarlo: paper parameters, paper_relative errors {args.level}, "
          f"inversion observer, T = {args.duration:g} ({n} periods, "
          f"{nsub} RK4 substeps each), {len(widths)} layer widths, "
          f"{args.trajectories} trajectories, best of {args.repeat}")
    print(f"  {'closed_loop, one trajectory at a time (same computation)':60s} "
          f"{noisy:12.4g} periods/s")
    print(f"  {'closed_loop, one trajectory at a time, exact observer':60s} "
          f"{exact:12.4g} periods/s")
    for th, rt in rates.items():
        print(f"  {f'Monte Carlo engine, {th} thread(s)':60s} {rt:12.4g} periods/s")
    best = rates[threads_all]
    print(f"  ratio engine({threads_all} threads) / closed_loop, same computation : "
          f"{best / noisy:7.1f}x")
    print(f"  ratio engine({threads_all} threads) / closed_loop, exact observer   : "
          f"{best / exact:7.1f}x")
    print(f"  ratio engine(1 thread)  / closed_loop, same computation : {rates[1] / noisy:7.1f}x")

    def print_row(label, cores, rate, rate_1):
        print(f"    {label:14s} {rate:12.4g} periods/s  speed-up {rate / rate_1:5.2f}x  "
              f"efficiency {rate / (cores * rate_1):5.2f}  "
              f"{rate * nsub / cores:10.4g} RK4 substeps/s/core")

    print(f"  scaling, trajectory-periods/s ({nsub} RK4 substeps each); efficiency = "
          "rate / (cores x 1-core rate):")
    print("  Monte Carlo engine, local backend (numba threads):")
    for th, rt in rates.items():
        print_row(f"{th} thread(s)", th, rt, rates[1])
    if threads_all < 2:
        print("    2 threads: not measured (NUMBA_NUM_THREADS = 1)")
    c_per_core(rates[1] * nsub, p, args.repeat)
    if not args.no_dask:
        drates = dask_rates(p, args, n, widths, print_row)
        for cores, rt in drates.items():
            if cores in rates:
                print(f"  ratio Dask({cores} worker(s)) / local({cores} thread(s)) : "
                      f"{rt / rates[cores]:7.2f}x")


if __name__ == "__main__":
    main()
