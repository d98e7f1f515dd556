"""`ros2 launch dmr_bringup dmr_sim.launch.py [scenario:=NAME] [fast:=true]` on a full ROS 2 install.

The parameters come from dmr_bringup.launcher.node_parameters, the function `./dmr launch sim`
uses, so the two cannot drift apart. After start-up, publish the start once:
`ros2 topic pub --once -t 1 /dmr/start std_msgs/msg/Empty --qos-durability transient_local`.
"""

import tempfile

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from dmr_bringup.launcher import SIM_NODES, node_parameters
from dmr_bringup.scenario import load_scenario

EXECUTABLES = {
    "recorder": "recorder",
    "dmr_sim": "dmr_sim",
    "vicon_sim": "vicon_sim",
    "estimator": "estimator",
    "trajectory_planner": "trajectory_planner",
    "controller": "controller",
    "xbee_bridge": "xbee_bridge",
}
PACKAGES = {
    "recorder": "dmr_bringup",
    "dmr_sim": "dmr_dynamics",
    "vicon_sim": "dmr_dynamics",
    "estimator": "dmr_estimator",
    "trajectory_planner": "dmr_controller",
    "controller": "dmr_controller",
    "xbee_bridge": "dmr_xbee_bridge",
}


def _nodes(context):
    scenario = load_scenario(LaunchConfiguration("scenario").perform(context))
    fast = LaunchConfiguration("fast").perform(context).lower() in ("1", "true", "yes")
    port = tempfile.mkdtemp(prefix="dmr_") + "/robot"
    bag = LaunchConfiguration("bag").perform(context) or None
    params = node_parameters(scenario, fast, port, bag)
    return [
        Node(package=PACKAGES[name], executable=EXECUTABLES[name], name=name, parameters=[params[name]], output="screen")
        for name, _ in SIM_NODES
        if name in params
    ]


def generate_launch_description():
    return LaunchDescription(
        [
            DeclareLaunchArgument("scenario", default_value="trial1_sinusoid"),
            DeclareLaunchArgument("fast", default_value="false"),
            DeclareLaunchArgument("bag", default_value=""),
            OpaqueFunction(function=_nodes),
        ]
    )
