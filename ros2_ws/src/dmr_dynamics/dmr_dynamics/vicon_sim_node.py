"""`vicon_sim`: the motion-capture system watching the simulated robots.

Subscribes /dmr/ground_truth/{leader,follower}; for each pair with the same stamp (at most
`rate_hz` per second) publishes /vrpn_mocap/{leader,follower}/pose (geometry_msgs/PoseStamped,
frame `world`) with Gaussian position and heading noise, and /vrpn_mocap/leader/twist
(geometry_msgs/TwistStamped, body frame: linear.x = v1, angular.z = w1) with the paper's noise
delta_k. Seeded: the same truth and seed give the same measurements.
"""

from __future__ import annotations

import math

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped, TwistStamped
from nav_msgs.msg import Odometry
from rclpy.node import Node

from .node_utils import (
    Param,
    declare_params,
    diagnostic,
    non_negative,
    positive,
    publish_diagnostics,
    quaternion_to_yaw,
    run_node,
    stamp_seconds,
    yaw_to_quaternion,
)

PARAMS = [
    Param("rate_hz", 10.0, "measurements per second (at most one per ground-truth stamp)", positive, "> 0"),
    Param("position_noise", 0.001, "std of the measured x, y of each robot, m", non_negative, ">= 0"),
    Param("heading_noise", 0.005, "std of the measured heading of each robot, rad", non_negative, ">= 0"),
    Param("velocity_noise", 0.1, "std of the measured v1, m/s (delta_k)", non_negative, ">= 0"),
    Param("yaw_rate_noise", 0.3, "std of the measured w1, rad/s (delta_k)", non_negative, ">= 0"),
    Param("publish_twist", True, "publish /vrpn_mocap/leader/twist (without it the estimator differentiates poses)"),
    Param("seed", 0, "random seed of the noise"),
]


class ViconSim(Node):
    def __init__(self):
        super().__init__("vicon_sim")
        self.cfg = declare_params(self, PARAMS)
        self.rng = np.random.default_rng(self.cfg["seed"])
        self._pending = {}  # stamp -> {"leader": msg, "follower": msg}
        self._last = -math.inf
        self.published = 0
        self.pub = {name: self.create_publisher(PoseStamped, f"/vrpn_mocap/{name}/pose", 20) for name in ("leader", "follower")}
        self.twist_pub = self.create_publisher(TwistStamped, "/vrpn_mocap/leader/twist", 20)
        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        for name in ("leader", "follower"):
            self.create_subscription(Odometry, f"/dmr/ground_truth/{name}", lambda msg, n=name: self._on_truth(n, msg), 20)
        self.create_timer(
            1.0,
            lambda: publish_diagnostics(
                self,
                self.diag_pub,
                diagnostic(
                    "vicon_sim: mocap",
                    "publishing" if self.published else "no ground truth yet",
                    0 if self.published else 1,
                    measurements=self.published,
                ),
            ),
        )

    def _on_truth(self, name, msg: Odometry):
        t = stamp_seconds(msg.header.stamp)
        entry = self._pending.setdefault(t, {})
        entry[name] = msg
        if len(entry) < 2:
            return
        for stale in [s for s in self._pending if s <= t]:
            del self._pending[stale]
        if t - self._last < 1.0 / self.cfg["rate_hz"] - 1e-6:
            return
        self._last = t
        self._measure(entry["leader"], entry["follower"])

    def _measure(self, leader: Odometry, follower: Odometry):
        c = self.cfg
        noise = self.rng.standard_normal(8)
        for i, (name, odom) in enumerate((("follower", follower), ("leader", leader))):  # leader last: it triggers
            msg = PoseStamped()
            msg.header.stamp = odom.header.stamp
            msg.header.frame_id = "world"
            p = odom.pose.pose.position
            msg.pose.position.x = p.x + c["position_noise"] * noise[3 * i]
            msg.pose.position.y = p.y + c["position_noise"] * noise[3 * i + 1]
            yaw = quaternion_to_yaw(odom.pose.pose.orientation) + c["heading_noise"] * noise[3 * i + 2]
            o = msg.pose.orientation
            o.x, o.y, o.z, o.w = yaw_to_quaternion(math.remainder(yaw, 2 * math.pi))
            if name == "leader" and c["publish_twist"]:
                twist = TwistStamped()
                twist.header.stamp = odom.header.stamp
                twist.header.frame_id = "leader"
                twist.twist.linear.x = leader.twist.twist.linear.x + c["velocity_noise"] * noise[6]
                twist.twist.angular.z = leader.twist.twist.angular.z + c["yaw_rate_noise"] * noise[7]
                self.twist_pub.publish(twist)
            self.pub[name].publish(msg)
        self.published += 1


def main(args=None) -> int:
    return run_node(ViconSim, args)


if __name__ == "__main__":
    raise SystemExit(main())
