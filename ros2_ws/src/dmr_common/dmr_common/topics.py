"""Every DMR topic once: name, type and QoS (../shared/DESIGN.md). Nodes publish and subscribe
through these, the recorder records them, replay re-latches the latched ones, and the graph
description (dmr_bringup.graph) says who publishes and who subscribes each.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass


def message_class(type_name: str):
    """The Python class of `pkg/msg/Type`."""
    pkg, _, name = type_name.split("/")
    return getattr(importlib.import_module(f"{pkg}.msg"), name)


WRITER_HISTORY = 1000  # samples a writer keeps for a slow reliable reader (100 s of a 10 Hz topic)


@dataclass(frozen=True)
class Topic:
    name: str
    type: str  # pkg/msg/Type
    latched: bool = False  # transient-local: a late subscriber still gets the last message
    periodic: bool = True  # once per control period in a lockstep run (else once, at 1 Hz, or as the markers)
    depth: int = 20

    @property
    def msg_class(self):
        return message_class(self.type)

    def qos(self, depth: int | None = None, writer: bool = False):
        """Reliable; transient-local for latched topics. A writer of a volatile topic keeps
        WRITER_HISTORY samples: a reader that falls behind (the recorder on a loaded machine, while
        lockstep runs at 40 periods a second) still gets every one; the default 20 lost messages
        from bags under load."""
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

        durability = DurabilityPolicy.TRANSIENT_LOCAL if self.latched else DurabilityPolicy.VOLATILE
        if writer and not self.latched:
            depth = WRITER_HISTORY
        depth = depth or (1 if self.latched else self.depth)
        return QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE, durability=durability)


LEADER_POSE = Topic("/vrpn_mocap/leader/pose", "geometry_msgs/msg/PoseStamped")
FOLLOWER_POSE = Topic("/vrpn_mocap/follower/pose", "geometry_msgs/msg/PoseStamped")
LEADER_TWIST = Topic("/vrpn_mocap/leader/twist", "geometry_msgs/msg/TwistStamped")
REFERENCE = Topic("/dmr/reference", "trajectory_msgs/msg/MultiDOFJointTrajectory")
TRAJECTORY = Topic("/dmr/trajectory", "trajectory_msgs/msg/MultiDOFJointTrajectory", latched=True, periodic=False)
# what the controller acts on: [leader, follower] poses as the estimator accepted (or, a body unseen
# or gated out, predicted) them; empty while it is not tracking
TRACKED_POSES = Topic("/dmr/tracked_poses", "geometry_msgs/msg/PoseArray")
VELOCITY_ESTIMATE = Topic("/dmr/velocity_estimate", "geometry_msgs/msg/TwistWithCovarianceStamped")
WHEEL_TORQUE = Topic("/dmr/wheel_torque_cmd", "sensor_msgs/msg/JointState")
WHEEL_VOLTAGE = Topic("/dmr/wheel_voltage_cmd", "sensor_msgs/msg/JointState")
TRUTH_LEADER = Topic("/dmr/ground_truth/leader", "nav_msgs/msg/Odometry")
TRUTH_FOLLOWER = Topic("/dmr/ground_truth/follower", "nav_msgs/msg/Odometry")
CLOCK = Topic("/clock", "rosgraph_msgs/msg/Clock")
DIAGNOSTICS = Topic("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray", periodic=False, depth=10)
# the viewer's scene for RViz and bags (dmr_bringup.scene), and the tracking error it plots:
# x = x1 - x_d, y = y1 - y_d (m), z = theta1 - theta_d (rad), as ./dmr report
MARKERS = Topic("/dmr/markers", "visualization_msgs/msg/MarkerArray", periodic=False)  # every viewer markers_period
PATH = Topic("/dmr/path", "nav_msgs/msg/Path", latched=True, periodic=False)
TRACKING_ERROR = Topic("/dmr/tracking_error", "geometry_msgs/msg/Vector3Stamped")
START = Topic("/dmr/start", "std_msgs/msg/Empty", latched=True, periodic=False)
# the start handshake (dmr_common.handshake): each node's matched publishers and subscriptions;
# graph plumbing like /rosout, so not one of TOPICS (not recorded, not replayed)
READY = Topic("/dmr/ready", "diagnostic_msgs/msg/DiagnosticStatus", latched=True, periodic=False)
# lockstep: dmr_sim has run the last period (end_time), so the run's every message is out: the
# launcher ends a --fast run on it instead of reading every /clock. Plumbing too, as READY
FINISHED = Topic("/dmr/finished", "std_msgs/msg/Empty", latched=True, periodic=False)

TOPICS = {
    t.name: t
    for t in (
        LEADER_POSE,
        FOLLOWER_POSE,
        LEADER_TWIST,
        REFERENCE,
        TRAJECTORY,
        TRACKED_POSES,
        VELOCITY_ESTIMATE,
        WHEEL_TORQUE,
        WHEEL_VOLTAGE,
        TRUTH_LEADER,
        TRUTH_FOLLOWER,
        CLOCK,
        DIAGNOSTICS,
        MARKERS,
        PATH,
        TRACKING_ERROR,
        START,
    )
}

WHEELS = ("right_wheel", "left_wheel")  # JointState names on the torque and voltage topics
WORLD_FRAME = "world"
