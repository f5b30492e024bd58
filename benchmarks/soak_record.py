"""A realtime soak, recorded and split (docs/recording.md).

Memory per process, messages published against messages in the files, and the bag's size
against its rate.

One `wip-bringup --netns` realtime run of the default loop (1 kHz sensors) for --minutes,
recorded with --max-bag-duration --split seconds. Every --every seconds the resident memory
(VmRSS) of each of its processes is read; printed: each process's RSS after the first minute
and at the end, and the largest step between two readings after the first minute. After the
run, each topic's message count in the bag against what its publisher says it published
(the nodes' summaries), and each file's size, duration and bytes per second.

    .venv/bin/python benchmarks/soak_record.py [--minutes 10] [--split 60]
"""
from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import threading
import time

from bench_record import CONFIG, steal

ROLES = (("wip_sim_node", "plant"), ("wip_observer_node", "observer"), ("wip_pid_node", "pid"),
         ("wip_tools.record", "recorder"), ("wip_bringup", "bringup"))


def processes(root_pid: int) -> dict[str, int]:
    """Return {role: pid} of root_pid's descendants (and itself) that are the suite's."""
    parent = {}
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                with open(f"/proc/{d}/stat", encoding="utf-8") as f:
                    parent[int(d)] = int(f.read().rsplit(")", 1)[1].split()[1])
            except OSError:
                pass
    out = {}
    for pid in parent:
        p = pid
        while p not in (0, 1, root_pid) and p in parent:
            p = parent[p]
        if p != root_pid and pid != root_pid:
            continue
        try:
            with open(f"/proc/{pid}/cmdline", "rb") as f:
                cmd = f.read().decode(errors="replace")
        except OSError:
            continue
        for key, role in ROLES:
            if key in cmd and role not in out:
                out[role] = pid
    return out


def rss_kb(pid: int) -> int | None:
    try:
        with open(f"/proc/{pid}/status", encoding="utf-8") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1])
    except OSError:
        return None
    return None


def bag_counts(bag: str) -> tuple[dict, list]:
    """Return ({topic: messages}, [(file, bytes, duration s, messages)]) of a split bag."""
    import yaml
    with open(os.path.join(bag, "metadata.yaml"), encoding="utf-8") as f:
        info = yaml.safe_load(f)["rosbag2_bagfile_information"]
    counts = {t["topic_metadata"]["name"]: t["message_count"]
              for t in info["topics_with_message_count"]}
    files = [(fi["path"], os.path.getsize(os.path.join(bag, fi["path"])),
              fi["duration"]["nanoseconds"] / 1e9, fi["message_count"]) for fi in info["files"]]
    return counts, files


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--split", type=float, default=60.0, help="--max-bag-duration [s]")
    ap.add_argument("--every", type=float, default=10.0, help="seconds between RSS readings")
    args = ap.parse_args()
    from wip_core import params
    T = params.config(params.load(CONFIG, [])).T
    tmp = tempfile.mkdtemp(prefix="soak_")
    bag, js = os.path.join(tmp, "bag"), os.path.join(tmp, "s.json")
    argv = [sys.executable, "-m", "wip_bringup.bringup", "--netns", "--config", CONFIG,
            "--quiet", "--mode", "realtime", "--duration", f"{args.minutes * 60 / T:.1f}",
            "--record", bag, "--max-bag-duration", str(args.split), "--json", js]
    env = dict(os.environ, ROS_DOMAIN_ID=str(150 + os.getpid() % 50))
    s0, t0 = steal(), time.monotonic()
    pr = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                          env=env)
    readings: dict[str, list] = {}
    out_lines = []
    reader = threading.Thread(target=lambda: out_lines.extend(pr.stdout), daemon=True)
    reader.start()
    while pr.poll() is None:
        now = time.monotonic() - t0
        for role, pid in processes(pr.pid).items():
            kb = rss_kb(pid)
            if kb is not None:
                readings.setdefault(role, []).append((now, kb))
        time.sleep(args.every)
    reader.join(10)
    wall = time.monotonic() - t0
    st = (steal() - s0) / os.sysconf("SC_CLK_TCK")
    text = "".join(out_lines)
    print(f"soak: {args.minutes:g} min realtime, recorded, split every {args.split:g} s; "
          f"wip-bringup exit {pr.returncode}, wall {wall:.0f} s, CPU steal {st:.1f} s")
    if pr.returncode != 0:
        print(text[-3000:])
    print("memory (VmRSS): after the first minute -> at the end (largest step between readings "
          "after the first minute)")
    for role, rs in sorted(readings.items()):
        late = [kb for t, kb in rs if t >= 60.0] or [rs[-1][1]]
        steps = [b - a for a, b in zip(late, late[1:])] or [0]
        print(f"  {role:>9}: {late[0] / 1024:7.1f} MB -> {late[-1] / 1024:7.1f} MB "
              f"(max step {max(steps) / 1024:+.1f} MB, {len(rs)} readings)")
    with open(js, encoding="utf-8") as f:
        s = json.load(f)
    counts, files = bag_counts(bag)
    pl, ob, pi = s["plant"], s.get("observer", {}), s.get("pid", {})
    published = {"/wip/true_state": pl["periods"] + 1, "/wip/imu": pl["samples"],
                 "/wip/paper_accel": pl["samples"], "/wip/wheel/joint_states": pl["samples"],
                 "/wip/estimate": ob.get("updates"), "/wip/effort_controller/commands":
                 pi.get("commands")}
    print(f"loop: {pl['periods']} periods, {pl['samples']} samples "
          f"({pl.get('skipped_samples', 0)} not published), deadline misses "
          f"{pl['deadline_misses']}, fallen {pl['fallen']}")
    print("messages: published (the publisher's summary) -> in the bag")
    for topic, n in sorted(counts.items()):
        p = published.get(topic)
        ps = "" if p is None else f"{p:8d} -> "
        lost = ("" if p is None else "  (all)" if p == n else f"  ({p - n} lost)" if p > n
                else f"  ({n - p} more than the summary counts)")
        print(f"  {topic:<34} {ps}{n:8d}{lost}")
    m = re.search(r"wip-record: .* (\d+) messages, cpu ([0-9.]+) s", text)
    if m:
        print(f"recorder: {m.group(1)} messages, cpu {m.group(2)} s")
    print("files: bytes, duration, bytes/s")
    rates = []
    for path, size, dur, n in files:
        rate = size / dur if dur > 0 else float("nan")
        rates.append(rate)
        print(f"  {path:<14} {size / 1e6:8.2f} MB {dur:7.1f} s {n:8d} messages "
              f"{rate / 1e3:8.1f} kB/s")
    full = [r for r, (_p, _s, d, _n) in zip(rates, files) if d >= 0.9 * args.split]
    if full:
        mean = sum(full) / len(full)
        total = sum(f[1] for f in files)
        dur = sum(f[2] for f in files)
        print(f"  predicted from the whole files' mean rate {mean / 1e3:.1f} kB/s: "
              f"{mean * dur / 1e6:.2f} MB for {dur:.0f} s; on disk {total / 1e6:.2f} MB "
              f"({total / (mean * dur):.3f} x)")
    print(f"bag: {bag}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
