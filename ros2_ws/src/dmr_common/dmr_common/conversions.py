"""Message <-> number conversions shared by the nodes and the bag tools (message classes only, no rclpy)."""

from __future__ import annotations

import math

from builtin_interfaces.msg import Time

from .topics import message_class


def yaw_to_quaternion(yaw: float):
    """(x, y, z, w) of a rotation by yaw about z (REP-103)."""
    return 0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)


def quaternion_to_yaw(q) -> float:
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def pose_tuple(pose) -> tuple[float, float, float]:
    """(x, y, yaw) of a geometry_msgs/Pose."""
    return pose.position.x, pose.position.y, quaternion_to_yaw(pose.orientation)


def pose_msg(x: float, y: float, yaw: float, make=message_class):
    """The geometry_msgs/Pose of (x, y, yaw) on the ground plane (the inverse of pose_tuple);
    `make`: the class of a message type, rclpy's (message_class) or dmr_common.cdr's named tuple
    (cdr.message_type, for a node that publishes CDR): both are built by keyword."""
    qx, qy, qz, qw = yaw_to_quaternion(float(yaw))
    return make("geometry_msgs/msg/Pose")(
        position=make("geometry_msgs/msg/Point")(x=float(x), y=float(y)),
        orientation=make("geometry_msgs/msg/Quaternion")(x=qx, y=qy, z=qz, w=qw),
    )


def stamp_seconds(stamp) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


def seconds_to_stamp(t: float) -> Time:
    sec, nanosec = divmod(int(round(t * 1e9)), 1_000_000_000)
    return Time(sec=sec, nanosec=nanosec)


def twist_covariance(cov) -> list[float]:
    """The 6x6 row-major covariance of a TwistWithCovariance holding the 2x2 covariance of (v1, w1)
    in its (linear.x, angular.z) entries: indices 0, 5, 30, 35; the rest zero."""
    out = [0.0] * 36
    out[0], out[5], out[30], out[35] = float(cov[0][0]), float(cov[0][1]), float(cov[1][0]), float(cov[1][1])
    return out
