"""`ros2 launch dmr_bringup dmr_sim.launch.py [scenario:=NAME] [fast:=true]` on a full ROS 2 install.

The nodes come from dmr_bringup.graph and their parameters from run_config.node_parameters,
what `./dmr launch sim` uses, so the two cannot drift apart. After start-up, publish the start
once: `ros2 topic pub --once -t 1 /dmr/start std_msgs/msg/Empty --qos-durability transient_local`.
`respawn:=estimator,controller` (and `respawn_delay:=1.0`) start those nodes again when they die,
as `./dmr launch --respawn` does; the scenario's `kill` faults are `./dmr launch`'s alone.
"""

import tempfile

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from dmr_bringup.graph import nodes_for
from dmr_bringup.run_config import node_parameters
from dmr_bringup.scenario import load_scenario


def _nodes(context):
    scenario = load_scenario(LaunchConfiguration("scenario").perform(context))
    fast = LaunchConfiguration("fast").perform(context).lower() in ("1", "true", "yes")
    port = tempfile.mkdtemp(prefix="dmr_") + "/robot"
    bag = LaunchConfiguration("bag").perform(context) or None
    params = node_parameters(scenario, fast, port, bag)
    respawn = {n for n in LaunchConfiguration("respawn").perform(context).split(",") if n}
    delay = float(LaunchConfiguration("respawn_delay").perform(context))
    return [
        Node(
            package=spec.package,
            executable=spec.executable,
            name=spec.name,
            parameters=[params[spec.name]],
            output="screen",
            respawn=spec.name in respawn,
            respawn_delay=delay,
        )
        for spec in nodes_for(hardware=False, record=bag is not None)
    ]


def generate_launch_description():
    return LaunchDescription(
        [
            DeclareLaunchArgument("scenario", default_value="trial1_sinusoid"),
            DeclareLaunchArgument("fast", default_value="false"),
            DeclareLaunchArgument("bag", default_value=""),
            DeclareLaunchArgument("respawn", default_value="", description="nodes to start again when they die, comma-separated"),
            DeclareLaunchArgument("respawn_delay", default_value="1.0"),
            OpaqueFunction(function=_nodes),
        ]
    )
