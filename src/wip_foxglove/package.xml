<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>wip_foxglove</name>
  <version>0.1.0</version>
  <description>Foxglove WebSocket server: the suite's topics live (ros2msg/cdr, as DDS delivered them) and the nodes' parameters, without a ROS install.</description>
  <maintainer email="wip@example.com">WIP maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>wip_ros</exec_depend>
  <exec_depend>wip_tools</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
