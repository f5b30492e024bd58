"""wip-plant's console entry point (wip_ros.entry: --help without rclpy)."""
from wip_ros.entry import node_main


def main(argv=None) -> int:
    return node_main("wip_sim_node.plant_node", "wip-plant", "plant", argv)
