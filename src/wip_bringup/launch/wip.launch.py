"""The closed loop for a full ROS 2 install.

    ros2 launch wip_bringup wip.launch.py mode:=lockstep duration:=100 observer:=ukf

Starts the plant, observer and PID as managed nodes (launch_ros LifecycleNode) with the
parameter file (default: the one installed with wip_bringup, config/wip.yaml of the source
tree), configures the three and activates each once it is inactive, as wip-bringup does. When
the plant ends the run it deactivates itself; the PID and the observer are then deactivated,
and the launch shuts down when the plant exits. The console script wip-bringup does the same
from the project's venv and prints a summary.
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, EmitEvent, RegisterEventHandler
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown, matches_action
from launch.substitutions import LaunchConfiguration, PythonExpression
from launch_ros.actions import LifecycleNode
from launch_ros.event_handlers import OnStateTransition
from launch_ros.events.lifecycle import ChangeState
from launch_ros.parameter_descriptions import ParameterValue
from lifecycle_msgs.msg import Transition

OBSERVERS = ["exact", "inversion", "small_angle", "ukf", "ekf"]   # wip_core.params


def change(node, transition):
    return EmitEvent(event=ChangeState(lifecycle_node_matcher=matches_action(node),
                                       transition_id=transition))


def generate_launch_description():
    installed = os.path.join(get_package_share_directory("wip_bringup"), "config", "wip.yaml")
    default = installed if os.path.exists(installed) else os.path.join(os.getcwd(), "config",
                                                                       "wip.yaml")
    mode = LaunchConfiguration("mode")
    common = [LaunchConfiguration("params_file"), {
        "ros.mode": mode,
        "ros.duration": ParameterValue(LaunchConfiguration("duration"), value_type=float),
        "observer.method": LaunchConfiguration("observer"),
        "ros.autostart": False,
    }]
    # The PID's watchdog runs on /clock in lockstep (see wip_bringup.bringup.SIM_TIME_ROLES).
    lockstep = ParameterValue(PythonExpression(["'", mode, "' == 'lockstep'"]), value_type=bool)
    plant = LifecycleNode(package="wip_sim_node", executable="wip-plant", name="wip_plant",
                          namespace="", parameters=common, output="screen")
    observer = LifecycleNode(package="wip_observer_node", executable="wip-observer",
                             name="wip_observer", namespace="", parameters=common,
                             output="screen")
    pid = LifecycleNode(package="wip_pid_node", executable="wip-pid", name="wip_pid",
                        namespace="", parameters=common + [{"use_sim_time": lockstep}],
                        output="screen")
    nodes = (pid, observer, plant)
    handlers = [RegisterEventHandler(OnStateTransition(
        target_lifecycle_node=n, start_state="configuring", goal_state="inactive",
        entities=[change(n, Transition.TRANSITION_ACTIVATE)])) for n in nodes]
    # The plant's end of the run: the others stop before their watchdogs see the silence.
    handlers.append(RegisterEventHandler(OnStateTransition(
        target_lifecycle_node=plant, start_state="active", goal_state="deactivating",
        entities=[change(pid, Transition.TRANSITION_DEACTIVATE),
                  change(observer, Transition.TRANSITION_DEACTIVATE)])))
    return LaunchDescription([
        DeclareLaunchArgument("params_file", default_value=default,
                              description="parameter file (ros__parameters form)"),
        DeclareLaunchArgument("mode", default_value="realtime", choices=["realtime", "lockstep"],
                              description="realtime: wall clock; lockstep: /clock, one period "
                                          "per command"),
        DeclareLaunchArgument("duration", default_value="0.0",
                              description="model time to run, a float (0 = until Ctrl-C)"),
        DeclareLaunchArgument("observer", default_value="exact", choices=OBSERVERS,
                              description="observer.method"),
        *nodes, *handlers,
        *[change(n, Transition.TRANSITION_CONFIGURE) for n in nodes],
        RegisterEventHandler(OnProcessExit(target_action=plant,
                                           on_exit=[EmitEvent(event=Shutdown())])),
    ])
