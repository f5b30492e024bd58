"""How fast the light commands start, beside the floor `python -c "import numpy"`.

Each command is run in turns with the others, ROUNDS times (the host's load comes in bursts of
seconds, so figures taken minutes apart are not comparable), from a warm compile cache
(wip-compile first). Printed: the median and the worst wall time, and the median's ratio to
the floor's median. "a node reaches unconfigured" is wip-plant with ros.autostart false,
timed from its start to its log line "unconfigured: waiting for lifecycle transitions". A
one-period lockstep bring-up is timed with the suite's discovery profile and without one.

    .venv/bin/python benchmarks/bench_startup.py [--rounds 5]
"""
from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time

from bench_ros import ROOT, cpu_ticks, netns_dds_env, steal
from wip_ros import discovery

BIN = os.path.dirname(sys.executable)
TOOLS = ("wip-simulate", "wip-plot", "wip-plant", "wip-observer", "wip-pid", "wip-bringup",
         "wip-record", "wip-play", "wip-bag-recover", "wip-bag-info", "wip-analyze",
         "wip-animate", "wip-montecarlo", "wip-compile", "wip-foxglove")


def timed(argv: list, env: dict, until: str | None = None, timeout: float = 120.0) -> float:
    """Wall seconds until argv exits (or prints a line containing until, then it is killed)."""
    t0 = time.monotonic()
    if until is None:
        subprocess.run(argv, env=env, cwd=ROOT, stdout=subprocess.DEVNULL,
                       stderr=subprocess.DEVNULL, timeout=timeout, check=False)
        return time.monotonic() - t0
    pr = subprocess.Popen(argv, env=env, cwd=ROOT, stdout=subprocess.PIPE,
                          stderr=subprocess.STDOUT, text=True)
    try:
        for line in pr.stdout:
            if until in line:
                return time.monotonic() - t0
        raise SystemExit(f"bench_startup: {argv[0]} ended without {until!r}")
    finally:
        pr.kill()
        pr.wait(10)


def commands(out: str) -> list:
    """(label, argv, until, environment changes) of every command measured; the floor first.

    The one-period lockstep bring-up runs with the suite's discovery profile
    (wip_ros.discovery) and with an empty one (Fast DDS's own announcements).
    """
    py = sys.executable
    none = os.path.join(out, "no_profile.xml")
    with open(none, "w", encoding="utf-8") as f:
        f.write('<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"/>\n')
    bringup = [os.path.join(BIN, "wip-bringup"), "--mode", "lockstep", "--duration", "1",
               "--quiet"]
    rows = [("python -c 'import numpy' (floor)", [py, "-c", "import numpy"], None, {}),
            ("wip-simulate --duration 1", [os.path.join(BIN, "wip-simulate"), "--duration",
                                           "1", "--out", os.path.join(out, "s.csv")], None, {}),
            ("a node reaches unconfigured (wip-plant)",
             [os.path.join(BIN, "wip-plant"), "--ros-args", "-p", "ros.autostart:=false"],
             "unconfigured: waiting", {}),
            ("bring-up, 1 lockstep period (suite's profile)", bringup, None,
             {discovery.VARIABLE: discovery.PROFILE}),
            ("bring-up, 1 lockstep period (no profile)", bringup, None,
             {discovery.VARIABLE: none})]
    for tool in TOOLS:
        exe = os.path.join(BIN, tool)
        if os.path.exists(exe):
            rows.append((f"{tool} --help", [exe, "--help"], None, {}))
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rounds", type=int, default=5)
    args = ap.parse_args(argv)
    env = netns_dds_env()
    subprocess.run([os.path.join(BIN, "wip-compile"), "--quiet"], cwd=ROOT, check=True)
    out = tempfile.mkdtemp()
    rows = commands(out)
    times = {label: [] for label, _, _, _ in rows}
    before = cpu_ticks()
    for _ in range(args.rounds):
        for label, cmd, until, changes in rows:
            times[label].append(timed(cmd, {**env, **changes}, until))
    after = cpu_ticks()
    shutil.rmtree(out, ignore_errors=True)
    floor = statistics.median(times[rows[0][0]])
    print(f"bench_startup: {args.rounds} rounds in turns; "
          f"{steal(before, after, range(os.cpu_count() or 1))}")
    print(f"{'command':48s} {'median s':>9s} {'worst s':>8s} {'x floor':>8s}")
    for label, _, _, _ in rows:
        med = statistics.median(times[label])
        print(f"{label:48s} {med:9.3f} {max(times[label]):8.3f} {med / floor:8.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
