"""The observer node's CPU at the realtime sensor rate, this tree beside a git revision's.

Each round runs the realtime loop (wip-bringup: plant, observer, PID over DDS) once per code
path, back to back, so a ratio is measured under the same load: 'tree' is the working tree,
'base' the suite at --base (default HEAD), exported with git archive and put first on
PYTHONPATH for all three nodes. CPU is of one core over the steady run (wip_ros.runtime.Usage,
the nodes' summaries); each run prints the host steal and the load average beside it, since
other work on the machine shares these cores.

--profile DIR dumps one cProfile per node and path (WIP_PROFILE; the profiler's own overhead
inflates the CPU figures of that run, so profile and time in separate invocations).

Runs inside a private network namespace (re-executes itself under scripts/in-netns.sh).
    .venv/bin/python benchmarks/bench_observer_node.py [--seconds 20] [--rounds 2]
        [--method inversion] [--paths base,tree] [--set sensors.accel_definition=body]
"""
from __future__ import annotations

import argparse
import math
import os
import statistics
import subprocess
import sys
import tempfile

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from bench_ros import CONFIG, ROOT, bringup, cpu_ticks, netns_dds_env, steal  # noqa: E402


def export_tree(rev: str, into: str) -> tuple[str, str]:
    """Return (PYTHONPATH entries, parameter file) of the suite at git revision rev."""
    tar = subprocess.run(["git", "archive", rev, "src", "config"], cwd=ROOT, check=True,
                         capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", into], input=tar, check=True)
    src = os.path.join(into, "src")
    return (os.pathsep.join(os.path.join(src, d) for d in sorted(os.listdir(src))
                            if os.path.isdir(os.path.join(src, d))),
            os.path.join(into, "config", "wip.yaml"))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=20.0, help="wall seconds per run")
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--method", default="inversion")
    ap.add_argument("--paths", default="base,tree", help="code paths per round, in order")
    ap.add_argument("--base", default="HEAD", help="git revision of the 'base' path")
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                    help="further parameter overrides for every run")
    ap.add_argument("--profile", metavar="DIR", help="dump cProfile files (per node, path)")
    args = ap.parse_args()
    base_env = netns_dds_env()
    base_env.pop("WIP_PROFILE", None)
    from wip_ros import ros_params
    p = ros_params.load(CONFIG, [f"observer.method={args.method}", *args.set])
    T = math.sqrt(p["wheel_radius"] / p["rho"] / (p["gamma"] * p["g"]))
    paths = args.paths.split(",")
    for name in paths:
        if name not in ("base", "tree"):
            raise SystemExit(f"bench_observer_node: unknown path {name!r} (base or tree)")
    load = os.getloadavg()
    print(f"bench_observer_node: {os.cpu_count()} CPUs, load average {load[0]:.2f} "
          f"{load[1]:.2f} {load[2]:.2f} at start; observer.method={args.method}, sensor rate "
          f"{p['ros.sensor_rate_hz']:g} Hz, timing {p['sensors.timing']}, accel_definition "
          f"{p['sensors.accel_definition']}, control period {p['dt'] * T * 1e3:.3f} ms")
    sets = [a for kv in [f"observer.method={args.method}", *args.set] for a in ("--set", kv)]
    results = {name: [] for name in paths}
    with tempfile.TemporaryDirectory() as tmp:
        envs, configs = {}, {"tree": CONFIG}
        for name in paths:
            env = dict(base_env)
            if name == "base":
                pp, configs["base"] = export_tree(args.base, tmp)
                env["PYTHONPATH"] = os.pathsep.join(
                    [pp] + ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else []))
            envs[name] = env
        for rnd in range(args.rounds):
            for name in paths:
                env = dict(envs[name])
                if args.profile:
                    d = os.path.join(os.path.abspath(args.profile), f"{name}{rnd}")
                    os.makedirs(d, exist_ok=True)
                    env["WIP_PROFILE"] = d
                la = os.getloadavg()[0]
                c0 = cpu_ticks()
                s = bringup(["--mode", "realtime", "--duration", repr(args.seconds / T), *sets],
                            env, args.seconds + 120, configs[name])
                c1 = cpu_ticks()
                pl, ob = s["plant"], s["observer"]
                cpus = {k: s[k].get("cpu_percent", math.nan) for k in ("plant", "observer", "pid")}
                fusion = ob.get("fusion", {})
                msgs = sum(v for k, v in fusion.items() if k.endswith(".received"))
                per_msg = 1e6 * ob.get("cpu_run_s", math.nan) / max(msgs, 1)
                results[name].append((cpus["observer"], per_msg))
                print(f"[{name} {rnd}] observer {cpus['observer']:5.1f}% ({per_msg:5.1f} us per "
                      f"message, {msgs} messages)  plant "
                      f"{cpus['plant']:5.1f}%  pid {cpus['pid']:5.1f}% of a core; "
                      f"{pl['sensor_rate_hz']:.1f} Hz sensors, {ob['updates']} estimates, "
                      f"{ob['invalid_estimates']} invalid, {ob['rejected']} rejected; "
                      f"load {la:.2f}; {steal(c0, c1, sorted(os.sched_getaffinity(0)))}",
                      flush=True)
    med = {name: [statistics.median(x[i] for x in v) for i in (0, 1)]
           for name, v in results.items()}
    print("observer, median over rounds: " + ", ".join(
        f"{name} {m[0]:.1f} % of a core ({m[1]:.1f} us per message)" for name, m in med.items()))
    if len(paths) == 2:
        (a, am), (b, bm) = (med[n] for n in paths)
        print(f"  ratio {paths[1]}/{paths[0]}: CPU {b / a:.2f}, per message {bm / am:.2f}")
    load = os.getloadavg()
    print(f"  load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} at the end")
    return 0


if __name__ == "__main__":
    sys.exit(main())
