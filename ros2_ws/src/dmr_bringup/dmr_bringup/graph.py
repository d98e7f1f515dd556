"""The DMR graph, described once: each node with its module, what it publishes and subscribes,
in start order (the launcher stops them in reverse: the bridge first, so that it sends 0 V, with
the nodes that read it; the recorder last, so that it records the stop). The topics themselves (names, types, QoS) are
dmr_common.topics. The recorder's topic list, replay's latched set, the ros2 launch file and
`launch replay` derive from here; a graph test holds the running nodes' publishers and
subscriptions against it.
"""

from __future__ import annotations

from dataclasses import dataclass

from dmr_common.topics import (
    CLOCK,
    DIAGNOSTICS,
    FINISHED,
    FOLLOWER_POSE,
    LEADER_POSE,
    LEADER_TWIST,
    MARKERS,
    PATH,
    REFERENCE,
    START,
    TOPICS,
    TRACKED_POSES,
    TRACKING_ERROR,
    TRAJECTORY,
    TRUTH_FOLLOWER,
    TRUTH_LEADER,
    VELOCITY_ESTIMATE,
    WHEEL_TORQUE,
    WHEEL_VOLTAGE,
    Topic,
)


@dataclass(frozen=True)
class NodeSpec:
    name: str
    package: str
    executable: str  # console script (ros2 run / ros2 launch)
    module: str  # what `python -m` runs
    publishes: tuple[Topic, ...]
    subscribes: tuple[Topic, ...]
    simulation_only: bool = False  # hardware runs replace it with the real thing
    ready_line: str = ""  # a line the node prints when the nodes that need it may start
    needs: tuple[str, ...] = ()  # nodes whose ready line this one waits for (when they run) before it starts
    replayable: bool = False  # `launch replay` can run it again on a bag's inputs


NODES = (
    NodeSpec(
        "recorder",
        "dmr_bringup",
        "recorder",
        "dmr_bringup.recorder",
        (DIAGNOSTICS,),
        tuple(TOPICS.values()),
    ),
    NodeSpec(
        "viewer",
        "dmr_bringup",
        "viewer",
        "dmr_bringup.viewer_node",
        (MARKERS, PATH, TRACKING_ERROR, DIAGNOSTICS),
        (TRACKED_POSES, REFERENCE, TRAJECTORY),  # the scene's inputs; the rest while a client wants them
        ready_line="viewer: serving ",  # then its ws:// address
    ),
    NodeSpec(
        "dmr_sim",
        "dmr_bringup",
        "dmr_sim",
        "dmr_bringup.sim_node",
        (TRUTH_LEADER, TRUTH_FOLLOWER, CLOCK, FINISHED, DIAGNOSTICS),
        (START,),
        simulation_only=True,
        ready_line="dmr_sim: serial port",
    ),
    NodeSpec(
        "vicon_sim",
        "dmr_bringup",
        "vicon_sim",
        "dmr_bringup.vicon_sim_node",
        (LEADER_POSE, FOLLOWER_POSE, LEADER_TWIST, DIAGNOSTICS),
        (TRUTH_LEADER, TRUTH_FOLLOWER, START),
        simulation_only=True,
    ),
    NodeSpec(
        "estimator",
        "dmr_estimator",
        "estimator",
        "dmr_estimator.estimator_node",
        (TRACKED_POSES, VELOCITY_ESTIMATE, DIAGNOSTICS),
        (LEADER_POSE, FOLLOWER_POSE, LEADER_TWIST, WHEEL_VOLTAGE),
        replayable=True,
    ),
    NodeSpec(
        "trajectory_planner",
        "dmr_controller",
        "trajectory_planner",
        "dmr_controller.planner_node",
        (TRAJECTORY, REFERENCE, DIAGNOSTICS),
        (START, CLOCK),
    ),
    NodeSpec(
        "controller",
        "dmr_controller",
        "controller",
        "dmr_controller.controller_node",
        (WHEEL_TORQUE, DIAGNOSTICS),
        (TRACKED_POSES, REFERENCE, VELOCITY_ESTIMATE, WHEEL_VOLTAGE),  # voltage: a link stop is a stop
        replayable=True,
    ),
    NodeSpec(
        "xbee_bridge",
        "dmr_xbee_bridge",
        "xbee_bridge",
        "dmr_xbee_bridge.bridge_node",
        (WHEEL_VOLTAGE, DIAGNOSTICS),
        (WHEEL_TORQUE, CLOCK),  # /clock: lockstep periods run without a frame (at 0 V)
        needs=("dmr_sim",),  # it opens the pty dmr_sim makes
    ),
)
BY_NAME = {n.name: n for n in NODES}
LATCHED = {t.name for t in TOPICS.values() if t.latched}


def nodes_for(hardware: bool, record: bool = True, view: bool = True) -> list[NodeSpec]:
    return [n for n in NODES if not (hardware and n.simulation_only) and (record or n.name != "recorder") and (view or n.name != "viewer")]


def outputs(node: str) -> list[str]:
    """The data topics a node publishes (what `launch replay` records anew)."""
    return [t.name for t in BY_NAME[node].publishes if t is not DIAGNOSTICS]
