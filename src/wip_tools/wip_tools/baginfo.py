"""wip-bag-info: what `ros2 bag info BAG` prints, for a rosbag2 bag (MCAP or sqlite3).

Files (each with its size), bag size, storage, ROS distribution, duration, start and end
(local time and seconds since the epoch, as ros2 bag info), message count, and per topic its
type, message count, serialization format and the QoS profiles its publishers offered
(rmw names; durations in seconds, "infinite" for rosbag2's infinite duration). A split bag
is one bag: its metadata.yaml lists the files. A bag without metadata.yaml (its recorder
was killed) is refused with a pointer to wip-bag-recover.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path


def human_size(n: int) -> str:
    size = float(n)
    for unit in ("B", "KiB", "MiB", "GiB"):
        if size < 1024 or unit == "GiB":
            return f"{size:.1f} {unit}" if unit != "B" else f"{n} B"
        size /= 1024
    return f"{n} B"


def stamp(ns: int) -> str:
    sec, frac = divmod(int(ns), 10**9)
    return (time.strftime("%b %e %Y %H:%M:%S", time.localtime(sec))
            + f".{frac:09d} ({sec}.{frac:09d})")


def _duration(t) -> str:
    from .bagio import INFINITE_TIME
    if (t.sec, t.nsec) == tuple(INFINITE_TIME):
        return "infinite"
    return f"{t.sec + t.nsec * 1e-9:g} s"


def qos_text(q) -> str:
    return (f"reliability={q.reliability.name.lower()} durability={q.durability.name.lower()} "
            f"history={q.history.name.lower()} depth={q.depth} deadline={_duration(q.deadline)} "
            f"lifespan={_duration(q.lifespan)} liveliness={q.liveliness.name.lower()} "
            f"lease={_duration(q.liveliness_lease_duration)}")


def info(bag: Path) -> str:
    import yaml
    from rosbags.rosbag2 import Reader
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    with Reader(bag) as r:
        files = [bag / p for p in meta["relative_file_paths"]]
        sizes = [f.stat().st_size if f.exists() else None for f in files]
        pad = " " * 19
        lines = []
        for i, (f, n) in enumerate(zip(files, sizes)):
            size = human_size(n) if n is not None else "MISSING"
            lines.append(f"{'Files:' if i == 0 else '':<19}{f.name} ({size})")
        lines.append(f"{'Bag size:':<19}{human_size(sum(n or 0 for n in sizes))}")
        lines.append(f"{'Storage id:':<19}{meta['storage_identifier']}")
        lines.append(f"{'ROS Distro:':<19}{meta.get('ros_distro', 'unknown')}")
        dur = r.duration if r.message_count else 0
        lines.append(f"{'Duration:':<19}{dur // 10**9}.{dur % 10**9:09d}s")
        if r.message_count:
            lines.append(f"{'Start:':<19}{stamp(r.start_time)}")
            lines.append(f"{'End:':<19}{stamp(r.end_time - 1)}")
        lines.append(f"{'Messages:':<19}{r.message_count}")
        for i, c in enumerate(sorted(r.connections, key=lambda c: c.topic)):
            head = "Topic information: " if i == 0 else pad
            lines.append(f"{head}Topic: {c.topic} | Type: {c.msgtype} | Count: {c.msgcount} | "
                         f"Serialization Format: {c.ext.serialization_format}")
            profiles = list(c.ext.offered_qos_profiles)
            if not profiles:
                lines.append(f"{pad}  Offered QoS: none recorded")
            for q in profiles:
                lines.append(f"{pad}  Offered QoS: {qos_text(q)}")
        lines.append(f"{'Service:':<19}0")
        lines.append("Service information: ")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="wip-bag-info", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("bag", help="bag folder (with metadata.yaml)")
    args = ap.parse_args(argv)
    bag = Path(args.bag)
    if not bag.is_dir():
        print(f"wip-bag-info: {bag} is not a bag folder", file=sys.stderr)
        return 2
    if not (bag / "metadata.yaml").exists():
        print(f"wip-bag-info: {bag} has no metadata.yaml (its recorder was killed?): "
              f"wip-bag-recover {bag}", file=sys.stderr)
        return 2
    try:
        print(info(bag))
    except Exception as e:  # noqa: BLE001 - a damaged bag is said in one line
        print(f"wip-bag-info: {bag}: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
