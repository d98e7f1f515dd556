"""Reference samples <-> trajectory_msgs/MultiDOFJointTrajectoryPoint (joints `leader`,
`follower`). No rclpy: message classes only.

Leader: transform = desired pose (x_d1, y_d1, th_d1); velocity linear.x = v_d1, angular.z =
w_d1 (body frame); acceleration linear.x = v_d1', angular.z = w_d1'. Follower: transform =
desired pose from (1)-(2) with the nominal h1, h2 and th_d2; velocity angular.z = w_d2.
"""

from __future__ import annotations

import math

from dmr_common.conversions import quaternion_to_yaw, yaw_to_quaternion
from dmr_common.topics import message_class

from .trajectory import RefSample, reference_sample

JOINTS = ["leader", "follower"]

# `make`: as dmr_common.conversions.pose_msg's (the planner's is cdr.message_type)


def pose_transform(x, y, yaw, make=message_class):
    qx, qy, qz, qw = yaw_to_quaternion(yaw)
    return make("geometry_msgs/msg/Transform")(
        translation=make("geometry_msgs/msg/Vector3")(x=float(x), y=float(y)),
        rotation=make("geometry_msgs/msg/Quaternion")(x=qx, y=qy, z=qz, w=qw),
    )


def _twist(linear_x, angular_z, make):
    vector = make("geometry_msgs/msg/Vector3")
    return make("geometry_msgs/msg/Twist")(linear=vector(x=float(linear_x)), angular=vector(z=float(angular_z)))


def desired_transforms(x, y, th1, th2, h1: float, h2: float, make=message_class) -> list:
    """The point's transforms: the leader's desired pose, and the follower's from (1)-(2) with
    the nominal h1, h2."""
    x2 = x - h2 * math.cos(th2) - h1 * math.cos(th1)
    y2 = y - h2 * math.sin(th2) - h1 * math.sin(th1)
    return [pose_transform(x, y, th1, make), pose_transform(x2, y2, th2, make)]


def to_point(ref: RefSample, h1: float, h2: float, make=message_class):
    """A trajectory_msgs/MultiDOFJointTrajectoryPoint of the reference sample."""
    sec, nanosec = divmod(int(round(ref.t * 1e9)), 1_000_000_000)
    return make("trajectory_msgs/msg/MultiDOFJointTrajectoryPoint")(
        transforms=desired_transforms(ref.x, ref.y, ref.th1, ref.th2, h1, h2, make),
        velocities=[_twist(ref.v1, ref.w1, make), _twist(0.0, ref.w2, make)],
        accelerations=[_twist(ref.v1_dot, ref.w1_dot, make), _twist(0.0, 0.0, make)],
        time_from_start=make("builtin_interfaces/msg/Duration")(sec=sec, nanosec=nanosec),
    )


def from_point(point, origin) -> RefSample:
    """Rebuild the controller's reference sample from a MultiDOFJointTrajectoryPoint (either
    kind); ValueError if the point is malformed."""
    if len(point.transforms) < 2 or len(point.velocities) < 2 or len(point.accelerations) < 1:
        raise ValueError("reference point needs transforms and velocities for leader and follower")
    lead, foll = point.transforms[0], point.transforms[1]
    values = (
        lead.translation.x,
        lead.translation.y,
        quaternion_to_yaw(lead.rotation),
        point.velocities[0].linear.x,
        point.velocities[0].angular.z,
        point.accelerations[0].linear.x,
        point.accelerations[0].angular.z,
        quaternion_to_yaw(foll.rotation),
        point.velocities[1].angular.z,
    )
    if not all(math.isfinite(v) for v in values):
        raise ValueError("reference point holds a non-finite value")
    t = point.time_from_start.sec + point.time_from_start.nanosec * 1e-9
    return reference_sample(t, *values, origin)
