# Sourced by every script that may start ROS processes: DDS stays on loopback.
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-$(( ($$ % 200) + 1 ))}"
export RMW_IMPLEMENTATION="${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}"
# Fast DDS announces new participants often enough that processes started together find each
# other at once (src/wip_ros/wip_ros/fastdds_discovery.xml says why); a profile of the user's wins.
export FASTRTPS_DEFAULT_PROFILES_FILE="${FASTRTPS_DEFAULT_PROFILES_FILE:-$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)/src/wip_ros/wip_ros/fastdds_discovery.xml}"
