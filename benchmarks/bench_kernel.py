"""The headless loop's speed, side by side in one run, all at the same duration (default T = 5000).

Time units per second (dimensionless model time simulated per wall second) of:
  1. wip-simulate end to end, in process (wip_core.harness.simulate.main: parameters, gain check,
     the compiled loop wip_core.harness.fastloop, the CSV, the summary), and split into the loop
     and the CSV; also as a command (wall time, with the interpreter's start, the imports and
     numba's cache load);
  2. the general path wip-simulate ran before (loop.closed_loop + loop.write_csv);
  3. the plain-Python loop: fastloop's same source run by the interpreter
     (NUMBA_DISABLE_JIT=1, in a child process, since numba's switch is process-wide);
  4. a C loop of the same model (benchmarks/c/wip_loop.c, built here with the system C
     compiler, -O2), alone and with its CSV;
for two loops: noise-free (observer.method exact, sensors.model ideal) and the paper's
observed loop (observer.method inversion, sensors.model paper_relative, errors in
(-0.003, 0.003)). Also RK4 substeps/s of the compiled kernel (kernel.run_exact_pid).
Each timing is the best of --repeat runs; the ratio of the compiled loop to C is also taken from
--pairs runs of the two alternately, since the host's load comes in bursts.
Usage: python benchmarks/bench_kernel.py [--duration T]

Also the loops the compiled one does not cover, the Kalman filters (observer.method ukf and
ekf, sensors.model paper_relative and datasheet), which run in Python (loop.closed_loop) at
--kalman-duration (default 500; 0 skips them): time units/s and control periods/s, and where a
period's time goes (each filter step's own time, without what it calls that is listed too;
wrapping the steps costs a few per cent of its own).
"""
import argparse
import contextlib
import io
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
CONFIG = os.path.join(ROOT, "config", "wip.yaml")
LOOPS = {"noise-free": ["observer.method=exact", "sensors.model=ideal"],
         "observed": ["observer.method=inversion", "sensors.model=paper_relative",
                      "sensors.error_bound=0.003"]}
C_PARAMS = ("zeta", "rho", "nu", "gamma", "k1", "k2", "k3", "dt", "h", "fall_limit")


def best(fn, repeat: int) -> float:
    out = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        out = min(out, time.perf_counter() - t0)
    return out


def set_args(sets) -> list:
    return [a for s in sets for a in ("--set", s)]


def kernel_rate(periods: int, repeat: int) -> float:
    from wip_core.dynamics import kernel
    from wip_core import params
    from wip_core.dynamics.model import Plant
    p = params.validate({})
    pl = Plant(p)

    def once():
        kernel.run_exact_pid(pl.y.copy(), periods, p["dt"], pl.nsub, p["k1"], p["k2"], p["k3"],
                             p["torque_limit"], pl.model, pl.zeta, pl.rho, pl.nu, pl.gamma,
                             pl.zkind, pl.zpar, np.zeros((periods + 1, 5)), np.zeros(periods),
                             np.zeros(periods + 1, dtype=np.int64), np.zeros(4, dtype=np.int64),
                             np.zeros((64, 2)))
    once()
    return periods * pl.nsub / best(once, repeat)


def python_loops(duration: float, repeat: int, tmp: str) -> dict:
    """Seconds of each Python-side measurement, per loop."""
    from wip_core.harness import fastloop as fastloop, loop as loop, simulate
    from wip_core import params
    out = {}
    for name, sets in LOOPS.items():
        p = params.load(CONFIG, sets)
        fastloop.simulate(p, 1.0)                   # compile, or load numba's cache
        csv = os.path.join(tmp, f"{name}.csv")
        argv = ["--config", CONFIG, "--duration", str(duration), "--out", csv, *set_args(sets)]

        def main():
            with contextlib.redirect_stdout(io.StringIO()):
                simulate.main(argv)
        r = {"end_to_end": best(main, repeat)}
        res = fastloop.simulate(p, duration)
        r["loop"] = best(lambda: fastloop.simulate(p, duration), repeat)
        r["csv"] = best(lambda: loop.write_table(csv, res.table, fastloop.INT_COLUMNS), repeat)
        cmd = [os.path.join(os.path.dirname(sys.executable), "wip-simulate"), *argv]
        r["command"] = best(lambda: subprocess.run(cmd, capture_output=True, check=False),
                            repeat)
        ref = os.path.join(tmp, f"{name}-general.csv")

        def general():
            loop.write_csv(ref, loop.closed_loop(p, duration).rows)
        r["general"] = best(general, 1)
        with open(csv, "rb") as a, open(ref, "rb") as b:
            r["same_bytes"] = a.read() == b.read()
        out[name] = r
    return out


def plain_python(duration: float) -> float:
    """Seconds of fastloop's source, interpreted whole, for the noise-free loop."""
    code = ("import json, sys, time\nfrom wip_core import params as P\n"
            "from wip_core.harness import fastloop as F\n"
            f"p = P.load({CONFIG!r}, {LOOPS['noise-free']!r})\n"
            "t0 = time.perf_counter()\n"
            f"F.simulate(p, {duration!r})\n"
            "print(json.dumps(time.perf_counter() - t0))\n")
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def c_loops(duration: float, repeat: int, tmp: str) -> dict | None:
    from wip_core import params
    cc = shutil.which("gcc") or shutil.which("cc")
    if cc is None:
        return None
    exe = os.path.join(tmp, "wip_loop")
    subprocess.run([cc, "-O2", "-std=c11", "-o", exe, os.path.join(HERE, "c", "wip_loop.c"),
                    "-lm"], check=True)
    out = {}
    for name, sets in LOOPS.items():
        p = params.load(CONFIG, sets)
        args = [f"{k}={p[k]!r}" for k in C_PARAMS] + [
            f"z0={p['surface.z0']!r}", f"error_bound={p['sensors.error_bound']!r}",
            *(f"{k}={p['initial.' + k]!r}" for k in ("A", "alpha", "alpha_dot", "beta",
                                                     "beta_dot"))]
        mode = "noise_free" if name == "noise-free" else "observed"
        runs = []
        for _ in range(repeat):
            csv = os.path.join(tmp, f"c-{name}.csv")
            r = subprocess.run([exe, mode, str(duration), csv, *args], capture_output=True,
                               text=True, check=True)
            runs.append(json.loads(r.stdout))
        out[name] = {"loop": min(r["loop_s"] for r in runs),
                     "with_csv": min(r["loop_s"] + r["csv_s"] for r in runs),
                     "csv": os.path.join(tmp, f"c-{name}.csv"),
                     "cmd": [exe, mode, str(duration), csv, *args]}
    return out


def paired(duration: float, c: dict, rounds: int) -> dict:
    """Best seconds of the compiled loop and of the C loop run alternately, per loop.

    The host's load comes in bursts of seconds; alternating puts both sides under the same.
    """
    from wip_core.harness import fastloop
    from wip_core import params
    out = {}
    for name, sets in LOOPS.items():
        p = params.load(CONFIG, sets)
        py, cl = [], []
        for _ in range(rounds):
            py.append(best(lambda: fastloop.simulate(p, duration), 1))
            r = subprocess.run(c[name]["cmd"], capture_output=True, text=True, check=True)
            cl.append(json.loads(r.stdout)["loop_s"])
        out[name] = (min(py), min(cl))
    return out


KALMAN = {"ukf paper_relative": ["observer.method=ukf", "sensors.model=paper_relative"],
          "ukf datasheet": ["observer.method=ukf", "sensors.model=datasheet"],
          "ekf paper_relative": ["observer.method=ekf", "sensors.model=paper_relative"],
          "ekf datasheet": ["observer.method=ekf", "sensors.model=datasheet"]}


def kalman_steps():
    """(owner, attribute, label) of the filter steps timed in a period's split."""
    from wip_core.estimation import ekf, ukf
    U, E = ukf.UKFObserver, ekf.EKFObserver
    steps = [(ukf._Points, "sigma_points", "sigma points (Cholesky)"),
             (ukf, "unscented_transform", "unscented transform (filterpy)")]
    for cls in (U, E):
        steps += [(cls, "propagate", "propagation (compiled kernel)"),
                  (cls, "measure_raw", "measurement model (compiled)"),
                  (cls, "forecast", "forecast, the rest (EKF: Jacobian, F P F^T)"),
                  (cls, "predicted_measurement", "predicted measurement, the rest"),
                  (cls, "correct", "correction (gain, update), the rest"),
                  (cls, "slip_test", "slip test"),
                  (cls, "increment_prediction", "slip test"),
                  (cls, "raw_measurement", "readings and R"),
                  (cls, "inversion_measurement", "readings and R"),
                  (cls, "fuse", "filter bookkeeping (fuse, predict_to, estimate_at)"),
                  (cls, "estimate_at", "filter bookkeeping (fuse, predict_to, estimate_at)")]
    return steps


def kalman_split(p, duration: float) -> dict:
    """Seconds per step (its own time) of one closed_loop run, and 'total'."""
    from wip_core.harness import loop
    acc = {}
    stack = []

    def timed(fn, label):
        def wrapper(*a, **k):
            stack.append(0.0)
            t0 = time.perf_counter()
            try:
                return fn(*a, **k)
            finally:
                el = time.perf_counter() - t0
                acc[label] = acc.get(label, 0.0) + el - stack.pop()
                if stack:
                    stack[-1] += el
        return wrapper
    saved = []
    for owner, name, label in kalman_steps():
        # None: inherited, so deleting the wrapper restores it.
        saved.append((owner, name, vars(owner).get(name)))
        setattr(owner, name, timed(getattr(owner, name), label))
    try:
        t0 = time.perf_counter()
        loop.closed_loop(p, duration)
        acc["total"] = time.perf_counter() - t0
    finally:
        for owner, name, old in reversed(saved):
            if old is None:
                delattr(owner, name)
            else:
                setattr(owner, name, old)
    return acc


def kalman_loops(duration: float, repeat: int) -> dict:
    from wip_core.harness import loop
    from wip_core import params
    out = {}
    for name, sets in KALMAN.items():
        p = params.load(CONFIG, sets)
        loop.closed_loop(p, 2 * p["dt"])                # compile, or load numba's cache
        periods = int(round(duration / p["dt"])) + 1
        sec = best(lambda: loop.closed_loop(p, duration), repeat)
        out[name] = {"seconds": sec, "periods": periods, "split": kalman_split(p, duration)}
    return out


def print_kalman(k: dict, duration: float, repeat: int) -> None:
    names = list(k)
    print(f"\nKalman filters in Python (loop.closed_loop), T = {duration:g} "
          f"(best of {repeat}; the split from one more run)")
    print(f"{'':52s}" + "".join(f"{n:>20s}" for n in names))
    print(f"{'time units/s':52s}" + "".join(f"{duration / k[n]['seconds']:20.4g}" for n in names))
    print(f"{'control periods/s':52s}"
          + "".join(f"{k[n]['periods'] / k[n]['seconds']:20.4g}" for n in names))
    print(f"{'us per period':52s}"
          + "".join(f"{1e6 * k[n]['seconds'] / k[n]['periods']:20.1f}" for n in names))
    labels = []
    for _, _, label in kalman_steps():
        if label not in labels:
            labels.append(label)
    print("split of a period, % of the run (us per period):")
    for label in labels + ["outside the filter (fusion, sensors, plant, PID)"]:
        cells = []
        for n in names:
            sp = k[n]["split"]
            own = (sp["total"] - sum(v for key, v in sp.items() if key != "total")
                   if label.startswith("outside") else sp.get(label, 0.0))
            cells.append(f"{100 * own / sp['total']:5.1f} % ({1e6 * own / k[n]['periods']:5.0f})"
                         if own else "-")
        print(f"  {label:50s}" + "".join(f"{c:>20s}" for c in cells))


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--duration", type=float, default=5000.0)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--kalman-duration", type=float, default=500.0)
    ap.add_argument("--pairs", type=int, default=7,
                    help="alternating runs of the compiled loop and the C loop for their ratio")
    args = ap.parse_args()
    T = args.duration
    with tempfile.TemporaryDirectory() as tmp:
        py = python_loops(T, args.repeat, tmp)
        c = c_loops(T, args.repeat, tmp)
        if c is not None:
            with open(c["noise-free"]["csv"], "rb") as a, \
                    open(os.path.join(tmp, "noise-free.csv"), "rb") as b:
                c_same = a.read() == b.read()
        pair = paired(T, c, args.pairs) if c is not None else None
        pure = plain_python(T)
        substeps = kernel_rate(int(round(T / 0.1)), args.repeat)
    kal = (kalman_loops(args.kalman_duration, min(args.repeat, 2))
           if args.kalman_duration > 0 else None)

    def rate(seconds):
        return T / seconds

    print(f"T = {T:g} time units; time units per second (best of {args.repeat}); "
          f"compiled kernel {substeps:.3g} RK4 substeps/s")
    print(f"{'':44s}{'noise-free':>14s}{'observed':>14s}")

    def line(label, f):
        print(f"{label:44s}" + "".join(f"{f(n):14.4g}" for n in LOOPS))
    line("wip-simulate end to end (in process)", lambda n: rate(py[n]["end_to_end"]))
    line("  its compiled loop (fastloop.simulate)", lambda n: rate(py[n]["loop"]))
    line("  its CSV (write_table)", lambda n: rate(py[n]["csv"]))
    line("wip-simulate as a command (wall)", lambda n: rate(py[n]["command"]))
    line("general path (closed_loop + write_csv)", lambda n: rate(py[n]["general"]))
    print(f"{'plain-Python loop (fastloop, no JIT)':44s}{rate(pure):14.4g}{'-':>14s}")
    if c is not None:
        line("C loop (wip_loop.c, -O2)", lambda n: rate(c[n]["loop"]))
        line("C loop with its CSV", lambda n: rate(c[n]["with_csv"]))
    print("same bytes, compiled vs general path: "
          + ", ".join(f"{n} {'yes' if py[n]['same_bytes'] else 'NO'}" for n in LOOPS)
          + (f"; C noise-free CSV = wip-simulate's: {'yes' if c_same else 'no'}" if c else ""))
    e2e = py["noise-free"]["end_to_end"]
    print(f"ratio wip-simulate end to end / plain-Python loop (noise-free): {pure / e2e:8.1f} x"
          "   (target >= 20)")
    if c is not None:
        for n, target in (("noise-free", 1.5), ("observed", 3.0)):
            print(f"{n}: wip-simulate end to end / C loop alone: "
                  f"{py[n]['end_to_end'] / c[n]['loop']:6.2f} x slower; / C with CSV: "
                  f"{py[n]['end_to_end'] / c[n]['with_csv']:6.2f} x; compiled loop alone / C "
                  f"loop alone: {py[n]['loop'] / c[n]['loop']:6.2f} x, run alternately (best "
                  f"of {args.pairs} each): {pair[n][0] / pair[n][1]:6.2f} x   "
                  f"(target <= {target})")
    gen = py["noise-free"]["general"]
    print(f"ratio wip-simulate end to end / general path (noise-free): {gen / e2e:8.1f} x; "
          f"observed: {py['observed']['general'] / py['observed']['end_to_end']:8.1f} x")
    if kal is not None:
        print_kalman(kal, args.kalman_duration, min(args.repeat, 2))


if __name__ == "__main__":
    main()
