"""wip-pid's console entry point (wip_ros.entry: --help without rclpy)."""
from wip_ros.entry import node_main


def main(argv=None) -> int:
    return node_main("wip_pid_node.pid_node", "wip-pid", "pid", argv)
