"""The status levels of the core's reports: diagnostic_msgs/DiagnosticStatus's values.

The ROS layer publishes them as they are (wip_ros.wire re-exports them for the nodes).
"""
OK, WARN, ERROR = 0, 1, 2
