"""RK4 substeps per second: the compiled kernel vs the same model as a plain Python loop.

Runs, side by side in one invocation, on one core:
  1. kernel.run_exact_pid compiled by numba (the whole closed loop in machine code);
  2. wip-simulate's loop (loop.closed_loop: Python per period, compiled advance);
  3. the same kernel source run by the interpreter (NUMBA_DISABLE_JIT=1, in a child process,
     since numba's switch is process-wide): the straightforward pure-Python loop.
Prints substeps/s of each and the ratios. Usage: python benchmarks/bench_kernel.py [--periods N]
"""
import argparse
import json
import os
import subprocess
import sys
import time

import numpy as np


def kernel_rate(periods: int, repeat: int) -> float:
    from wip_core import kernel, params as P
    from wip_core.model import Plant
    p = P.validate({})
    pl = Plant(p)
    best = float("inf")
    for _ in range(repeat):
        states = np.zeros((periods + 1, 5))
        us = np.zeros(periods)
        modes = np.zeros(periods + 1, dtype=np.int64)
        counts = np.zeros(4, dtype=np.int64)
        elog = np.zeros((64, 2))
        t0 = time.perf_counter()
        kernel.run_exact_pid(pl.y.copy(), periods, p["dt"], pl.nsub, p["k1"], p["k2"], p["k3"],
                             p["torque_limit"], pl.model, pl.zeta, pl.rho, pl.nu, pl.gamma,
                             pl.zkind, pl.zpar, states, us, modes, counts, elog)
        best = min(best, time.perf_counter() - t0)
    return periods * pl.nsub / best


def simulate_rate(periods: int, repeat: int) -> float:
    from wip_core import params as P
    from wip_core.loop import closed_loop
    p = P.validate({})
    nsub = round(p["dt"] / p["h"])
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        closed_loop(p, periods * p["dt"])
        best = min(best, time.perf_counter() - t0)
    return periods * nsub / best


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--periods", type=int, default=20000)
    ap.add_argument("--python-periods", type=int, default=500)
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        print(json.dumps({"rate": kernel_rate(args.python_periods, 1)}))
        return
    kernel_rate(10, 1)  # compile (or load the cache) outside the timing
    simulate_rate(10, 1)
    compiled = kernel_rate(args.periods, 3)
    sim = simulate_rate(args.periods // 4, 2)
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    out = subprocess.run([sys.executable, __file__, "--child", "--python-periods",
                          str(args.python_periods)], env=env, capture_output=True, text=True,
                         check=True)
    pure = json.loads(out.stdout.strip().splitlines()[-1])["rate"]
    print(f"compiled kernel (run_exact_pid, numba):  {compiled:12.0f} substeps/s")
    print(f"wip-simulate loop (closed_loop):          {sim:12.0f} substeps/s")
    print(f"pure-Python loop (same source, no JIT):   {pure:12.0f} substeps/s")
    print(f"ratio compiled / pure Python:             {compiled / pure:12.1f} x")
    print(f"ratio wip-simulate / pure Python:         {sim / pure:12.1f} x")


if __name__ == "__main__":
    main()
