"""The closed loop for a full ROS 2 install: ros2 launch wip_bringup wip.launch.py mode:=lockstep

Starts the plant, observer and PID nodes with the parameter file (default: the one installed
with wip_bringup, config/wip.yaml of the source tree) plus ros.mode and ros.duration. The
console script wip-bringup does the same from the project's venv and prints a summary.
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, EmitEvent, RegisterEventHandler
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch.substitutions import LaunchConfiguration, PythonExpression
from launch_ros.actions import Node


def generate_launch_description():
    installed = os.path.join(get_package_share_directory("wip_bringup"), "config", "wip.yaml")
    default = installed if os.path.exists(installed) else os.path.join(os.getcwd(), "config",
                                                                       "wip.yaml")
    params = LaunchConfiguration("params_file")
    mode = LaunchConfiguration("mode")
    duration = LaunchConfiguration("duration")
    lockstep = PythonExpression(["'", mode, "' == 'lockstep'"])
    common = [params, {"ros.mode": mode, "ros.duration": duration}]
    plant = Node(package="wip_sim_node", executable="wip-plant", name="wip_plant",
                 parameters=common, output="screen")
    observer = Node(package="wip_observer_node", executable="wip-observer",
                    name="wip_observer", parameters=common, output="screen")
    # The PID's watchdog runs on /clock in lockstep (see wip_bringup.bringup.SIM_TIME_ROLES).
    pid = Node(package="wip_pid_node", executable="wip-pid", name="wip_pid",
               parameters=common + [{"use_sim_time": lockstep}], output="screen")
    return LaunchDescription([
        DeclareLaunchArgument("params_file", default_value=default),
        DeclareLaunchArgument("mode", default_value="realtime",
                              description="realtime | lockstep"),
        DeclareLaunchArgument("duration", default_value="0.0",
                              description="model time to run (0 = until Ctrl-C)"),
        plant, observer, pid,
        # The plant ends the run (duration or a fall): take the others down with it.
        RegisterEventHandler(OnProcessExit(target_action=plant,
                                           on_exit=[EmitEvent(event=Shutdown())])),
    ])
