"""Foxglove WebSocket server of the WIP suite (wip-foxglove).

The suite's topics live, as DDS delivered them (ros2msg schema, cdr encoding), and the nodes'
parameters through their own rcl_interfaces services, for the Foxglove app without a ROS
install.
"""
