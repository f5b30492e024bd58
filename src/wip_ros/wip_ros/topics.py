"""The suite's topic and frame names, and the summary line's prefix.

No ROS import, so that wip-bringup (a process manager) and --help need neither rclpy nor the
core.

Topic names are relative, so ``--ros-args -r __ns:=/robot`` or ``-r wip/imu:=/real/imu``
remaps them the ROS way; /clock and /diagnostics are the standard absolute names.
"""
from __future__ import annotations

IMU = "wip/imu"                  # gyro (and, from a combined IMU, the specific force)
ACCEL = "wip/accel"              # an accelerometer of its own (drivers timing)
PAPER_ACCEL = "wip/paper_accel"  # the paper's (x'', y''): not what any sensor reads
WHEEL = "wip/wheel/joint_states"
PAPER_FRAME = "wip_paper_axes"   # frame_id of PAPER_ACCEL: x forward, z up (world axes)
COMMAND = "wip/effort_controller/commands"
ESTIMATE = "wip/estimate"
ESTIMATE_COVARIANCE = "wip/estimate/covariance"
TRUE_STATE = "wip/true_state"
CLOCK = "/clock"
DIAGNOSTICS = "/diagnostics"
# Visualisation (ros.markers_hz > 0): the robot as visualization_msgs/MarkerArray in
# MARKER_FRAME, and WHEEL_FRAME (the wheel centre, world axes) for a 3D view to follow.
MARKERS = "wip/markers"
MARKERS_WHEEL_FRAME = "wip/markers/wheel_frame"
MARKER_FRAME = "world"
WHEEL_FRAME = "wip_wheel"

# Every topic the suite publishes, with its type (what wip-bringup --record subscribes to
# before the run starts).
SUITE_TOPICS = ((IMU, "sensor_msgs/msg/Imu"), (ACCEL, "sensor_msgs/msg/Imu"),
                (PAPER_ACCEL, "geometry_msgs/msg/AccelWithCovarianceStamped"),
                (WHEEL, "sensor_msgs/msg/JointState"),
                (COMMAND, "std_msgs/msg/Float64MultiArray"),
                (ESTIMATE, "sensor_msgs/msg/JointState"),
                (ESTIMATE_COVARIANCE, "std_msgs/msg/Float64MultiArray"),
                (TRUE_STATE, "sensor_msgs/msg/JointState"),
                (CLOCK, "rosgraph_msgs/msg/Clock"),
                (DIAGNOSTICS, "diagnostic_msgs/msg/DiagnosticArray"),
                (MARKERS, "visualization_msgs/msg/MarkerArray"),
                (MARKERS_WHEEL_FRAME, "geometry_msgs/msg/TransformStamped"))
# Each node's last line on stdout: this prefix and its summary as JSON (read by wip-bringup).
SUMMARY_PREFIX = "WIP_SUMMARY "
