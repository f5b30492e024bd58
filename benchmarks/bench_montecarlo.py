"""Trajectory-periods per second: the Monte Carlo engine vs the single-trajectory simulator.

Measured side by side in one run, on the paper's parameters with the paper's uniform
relative errors (sensors.model = paper_relative, sensors.error_bound = --level) and the
corrected inversion observer (observer.method = inversion):
  1. wip_core.loop.closed_loop (core sensors + InversionObserver + DiscretePID, one
     trajectory at a time) in a Python loop over trajectories: the same computation as
     the engine, bit for bit (test_montecarlo.py);
  2. the same loop with the noise-free ExactObserver (the cheapest the simulator gets:
     a lower bound for the ratio);
  3. the compiled engine (wip_tools.mc_engine.run_batch), numba threads = 1 and = all.
Usage: python benchmarks/bench_montecarlo.py [--trajectories N] [--duration T]
"""
import argparse
import time

import numba
import numpy as np


def main():
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--trajectories", type=int, default=32, help="engine trajectories")
    ap.add_argument("--loop-trajectories", type=int, default=2,
                    help="trajectories for the (slow) closed_loop baseline")
    ap.add_argument("--duration", type=float, default=200.0)
    ap.add_argument("--level", type=float, default=0.02)
    args = ap.parse_args()

    from wip_core import params as P
    from wip_core.estimation import ExactObserver
    from wip_core.loop import closed_loop
    from wip_tools.mc_engine import simulate_batch

    p = P.validate({"sensors.model": "paper_relative", "sensors.error_bound": args.level,
                    "observer.method": "inversion"})
    n = int(round(args.duration / p["dt"]))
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

    threads_all = numba.config.NUMBA_NUM_THREADS
    rates = {}
    for th in sorted({1, threads_all}):
        numba.set_num_threads(th)
        t0 = time.perf_counter()
        r = simulate_batch(p, n, np.arange(args.trajectories), widths)
        rates[th] = int(r.info[:, 0].sum()) / (time.perf_counter() - t0)
    numba.set_num_threads(threads_all)

    import os
    print(f"bench_montecarlo: load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores "
          "(other jobs slow both sides, the 2-thread engine most)")
    print(f"bench_montecarlo: paper parameters, paper_relative errors {args.level}, "
          f"inversion observer, T = {args.duration:g} ({n} periods, "
          f"{p['dt'] / p['h']:.0f} RK4 substeps each), {len(widths)} layer widths")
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


if __name__ == "__main__":
    main()
