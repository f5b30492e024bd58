"""wip-compile: fill numba's cache with every compiled configuration the suite ships.

Run once at set-up (scripts/ensure-venv.sh does) and after `colcon build` or an edit of
wip_core (the cache is keyed by the core's sources: wip_core.compiled.jit). Afterwards the nodes,
wip-simulate, wip-montecarlo and wip-analyze load the compiled core in a second or two
instead of compiling it for about a minute. With a complete cache it returns at once.

Exit codes: 0 done (or nothing to do), 3 a configuration failed to compile.
"""
from __future__ import annotations

import argparse
import os
import sys
import time

from wip_core import params

DONE = ".complete"          # in the source-keyed cache directory, once every part compiled


def parts(config_files: list):
    """(name, function of no arguments) for every compiled configuration."""
    from wip_core.harness import loop, fastloop
    from wip_core.analysis import dwell_law
    from wip_core.estimation import make_observer
    from wip_tools import mc_engine

    files = [f for f in config_files if f and os.path.exists(f)] or [None]
    base = {f: params.config(params.load(f) if f else params.defaults()) for f in files}
    out = []
    for f, cfg in base.items():
        tag = os.path.basename(f) if f else "defaults"
        for method in params.OBSERVER_METHODS:
            q = cfg.updated({"observer.method": method})
            try:
                make_observer(q)
            except params.ParameterError:    # not a configuration the nodes can run
                continue
            out.append((f"{tag}: the loop of the nodes, observer {method}",
                        lambda q=q: loop.warm_up(q)))
    cfg = params.config(params.defaults())
    for sensors in ("ideal", "paper_relative", "paper_additive"):
        for method in ("exact", "inversion", "small_angle"):
            q = cfg.updated({"sensors.model": sensors, "observer.method": method})
            if fastloop.uncovered(q) is None:
                out.append((f"wip-simulate's compiled loop: {sensors}, {method}",
                            lambda q=q: fastloop.simulate(q, 2 * q.dt)))
    out.append(("wip-simulate's CSV writer (arrays and rows)", lambda: _write_csvs(cfg)))
    mc = cfg.updated({"sensors.model": "paper_relative", "observer.method": "inversion"})
    out.append(("the Monte Carlo engine",
                lambda: mc_engine.simulate_batch(mc, 4, [1, 2], [0.02])))
    out.append(("the dwell-time law",
                lambda: dwell_law.predict(mc, [0.02], 2.0, trajectories=2)))
    return out


def _write_csvs(cfg: params.Config) -> None:
    """Write a compiled loop's table and a general loop's rows as wip-simulate does."""
    import tempfile
    from wip_core.harness import fastloop, loop
    with tempfile.TemporaryDirectory() as d:
        res = fastloop.simulate(cfg, 2 * cfg.dt)
        loop.write_table(os.path.join(d, "table.csv"), res.table, fastloop.INT_COLUMNS)
        rows = loop.closed_loop(cfg, 2 * cfg.dt).rows
        loop.write_csv(os.path.join(d, "rows.csv"), rows)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="wip-compile", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--config", action="append", default=None, metavar="YAML",
                    help="a parameter file whose loop to compile (repeatable; default "
                         "config/wip.yaml and config/robot.yaml where found)")
    ap.add_argument("--force", action="store_true",
                    help="run every part even if the cache says it is complete")
    ap.add_argument("--quiet", action="store_true", help="print only failures and the total")
    args = ap.parse_args(argv)
    from wip_core.compiled import jit
    from wip_core.harness.cli import default_config
    from wip_core.compiled.precompile import cache_lock
    done = os.path.join(jit.CACHE_DIR, DONE)
    if os.path.exists(done) and not args.force:
        if not args.quiet:
            print(f"wip-compile: the cache is complete ({jit.CACHE_DIR})")
        return 0
    configs = args.config
    if configs is None:
        d = default_config()
        configs = [d, os.path.join(os.path.dirname(d), "robot.yaml")] if d else []
    t0 = time.monotonic()
    print(f"wip-compile: compiling the core into {jit.CACHE_DIR} (about a minute on two "
          "cores)", flush=True)
    failed = 0
    with cache_lock():
        for name, fn in parts(configs):
            t = time.monotonic()
            before = jit.cache_misses()
            try:
                fn()
            except Exception as e:  # one broken part must not hide the others
                failed += 1
                print(f"wip-compile: {name}: FAILED: {e!r}", file=sys.stderr, flush=True)
                continue
            if not args.quiet:
                print(f"  {name}: {time.monotonic() - t:.1f} s, "
                      f"{jit.cache_misses() - before} compiled", flush=True)
        if not failed:
            open(done, "w").close()
    print(f"wip-compile: {'FAILED' if failed else 'done'} in {time.monotonic() - t0:.0f} s",
          flush=True)
    return 3 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
