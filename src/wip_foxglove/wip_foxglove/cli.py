"""wip-foxglove's command line, parsed before rclpy or the Foxglove SDK is imported.

So that ``--help`` and a bad option answer at once; the server is wip_foxglove.foxglove_node.
"""
from __future__ import annotations

import argparse
import sys

from wip_ros.entry import module_doc
from wip_ros.node_args import split

from .book import DEFAULT_INCLUDE

DEFAULT_PARAM_NODES = r"(^|/)wip_(plant|observer|pid)$"


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="wip-foxglove",
                                 description=module_doc("wip_foxglove.foxglove_node"),
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--host", default="127.0.0.1",
                    help="address to bind (default 127.0.0.1). Any other address lets whoever "
                         "reaches it watch every topic and set the robot's gains: there is no "
                         "authentication")
    ap.add_argument("--port", type=int, default=8765, help="TCP port (default 8765; 0: any)")
    ap.add_argument("--max-clients", type=int, default=4,
                    help="connections served at once (default 4); more are refused")
    ap.add_argument("--include", default=DEFAULT_INCLUDE, help="regex of topics served")
    ap.add_argument("--exclude", default=None, help="regex of topics never served")
    ap.add_argument("--param-nodes", default=DEFAULT_PARAM_NODES,
                    help="regex of the nodes (fully qualified) whose parameters are served")
    ap.add_argument("--param-timeout", type=float, default=2.0,
                    help="seconds to wait for a node's parameter service")
    ap.add_argument("--depth", type=int, default=200,
                    help="queue depth of each (best-effort) DDS subscription")
    ap.add_argument("--forward-period", type=float, default=0.02,
                    help="seconds between handing the queued messages to the clients")
    ap.add_argument("--discovery-period", type=float, default=0.5,
                    help="seconds between looks at the ROS graph")
    ap.add_argument("--sched-idle", action=argparse.BooleanOptionalAction, default=True,
                    help="run under SCHED_IDLE (default): the server gets only the CPU time "
                         "the control loop's nodes leave, and any of their wake-ups preempts "
                         "it at once (on a machine the loop keeps busy, the live view stalls "
                         "first); --no-sched-idle: the niceness of --nice")
    ap.add_argument("--nice", type=int, default=10,
                    help="with --no-sched-idle, niceness added to this process (default 10)")
    ap.add_argument("--flood-bytes", type=int, default=8 << 20,
                    help="bytes a client may send per second before it is cut off")
    return ap


def main(argv=None) -> int:
    argv = list(sys.argv if argv is None else argv)
    opts = build_parser().parse_args(split(argv)[0])
    if opts.max_clients < 1:
        print("wip-foxglove: --max-clients must be at least 1", file=sys.stderr)
        return 2
    from .foxglove_node import run
    return run(opts, argv)


if __name__ == "__main__":
    raise SystemExit(main())
