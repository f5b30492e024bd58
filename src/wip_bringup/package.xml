<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>wip_bringup</name>
  <version>0.1.0</version>
  <description>Bring-up of the WIP closed loop over DDS: wip-bringup console script and a launch file.</description>
  <maintainer email="wip@example.com">WIP maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>wip_sim_node</exec_depend>
  <exec_depend>wip_observer_node</exec_depend>
  <exec_depend>wip_pid_node</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>
  <exec_depend>wip_core</exec_depend>
  <exec_depend>wip_tools</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
