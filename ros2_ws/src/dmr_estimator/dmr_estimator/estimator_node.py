"""`estimator`: the particle filter as a node.

Subscribes the mocap poses (/vrpn_mocap/{leader,follower}/pose), the measured twist when there
is one (/vrpn_mocap/leader/twist) and what the bridge sent (/dmr/wheel_voltage_cmd, the voltages
applied over the last period); publishes /dmr/velocity_estimate
(geometry_msgs/TwistWithCovarianceStamped, frame `leader`: linear.x = v1, angular.z = w1,
covariance of (v1, w1) in the (0, 0), (0, 5), (5, 0), (5, 5) entries).

A step runs per leader pose (at most `rate_hz` per second). With `sync_stamps` (lockstep
simulation) a step waits until the follower pose and twist of the same stamp and the voltage of
the previous step are in, so that a run does not depend on message arrival order.
"""

from __future__ import annotations

import math

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseStamped, TwistStamped, TwistWithCovarianceStamped
from rclpy.node import Node
from sensor_msgs.msg import JointState

from dmr_dynamics.model import DMRParams
from dmr_dynamics.node_utils import (
    Param,
    build_dataclass,
    declare_dataclass,
    declare_params,
    diagnostic,
    positive,
    publish_diagnostics,
    quaternion_to_yaw,
    run_node,
    stamp_seconds,
)

from .particle_filter import ParticleFilter, PFConfig

PARAMS = [
    Param("rate_hz", 10.0, "filter steps per second at most (one per leader pose)", positive, "> 0"),
    Param("use_twist", True, "use /vrpn_mocap/leader/twist as the measured velocity (else differentiate poses)"),
    Param("sync_stamps", False, "wait for inputs of matching stamps (lockstep simulation)"),
    Param("stale_timeout", 0.5, "s: a follower pose or twist older than this is not used", positive, "> 0"),
    Param("seed", 0, "random seed of the filter"),
    Param("leader_pose_topic", "/vrpn_mocap/leader/pose", "leader pose topic"),
    Param("follower_pose_topic", "/vrpn_mocap/follower/pose", "follower pose topic"),
    Param("twist_topic", "/vrpn_mocap/leader/twist", "measured leader twist topic"),
]


def pose_of(msg: PoseStamped):
    return msg.pose.position.x, msg.pose.position.y, quaternion_to_yaw(msg.pose.orientation)


class EstimatorNode(Node):
    def __init__(self):
        super().__init__("estimator")
        cfg = declare_params(self, PARAMS)
        params = build_dataclass(DMRParams, "model", declare_dataclass(self, "model", DMRParams()))
        pf_cfg = build_dataclass(PFConfig, "pf", declare_dataclass(self, "pf", PFConfig()))
        self.cfg = cfg
        self.filter = ParticleFilter(params, pf_cfg, seed=cfg["seed"])
        self._leader, self._follower, self._twist = {}, {}, {}  # stamp -> msg
        self._voltages = {}  # stamp -> (V_R, V_L)
        self._latest_voltage = (0.0, 0.0)
        self._last_step = None
        self.published = 0
        self.pub = self.create_publisher(TwistWithCovarianceStamped, "/dmr/velocity_estimate", 10)
        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.create_subscription(PoseStamped, cfg["leader_pose_topic"], lambda m: self._store(self._leader, m), 20)
        self.create_subscription(PoseStamped, cfg["follower_pose_topic"], lambda m: self._store(self._follower, m), 20)
        if cfg["use_twist"]:
            self.create_subscription(TwistStamped, cfg["twist_topic"], lambda m: self._store(self._twist, m), 20)
        self.create_subscription(JointState, "/dmr/wheel_voltage_cmd", self._on_voltage, 20)
        self.create_timer(1.0, self._diagnostics)

    def _store(self, table, msg):
        table[stamp_seconds(msg.header.stamp)] = msg
        self._try_steps()

    def _on_voltage(self, msg: JointState):
        try:
            names = list(msg.name)
            v = (float(msg.effort[names.index("right_wheel")]), float(msg.effort[names.index("left_wheel")]))
        except (ValueError, IndexError):
            return
        self._voltages[stamp_seconds(msg.header.stamp)] = v
        self._latest_voltage = v
        self._try_steps()

    def _try_steps(self):
        while self._leader:
            t = min(self._leader)
            if self.cfg["sync_stamps"]:
                needs_twist = self.cfg["use_twist"]
                behind = len(self._leader) >= 3  # two newer periods waiting: give up on what is missing
                if (t not in self._follower or (needs_twist and t not in self._twist)) and not behind:
                    return
                if self._last_step is not None and self._last_step not in self._voltages and not behind:
                    return  # the voltage applied since the previous step is still on its way
                if t not in self._follower:
                    self._leader.pop(t)
                    continue
                voltage = self._voltages.get(self._last_step, (0.0, 0.0))
                follower, twist = self._follower[t], self._twist.get(t)
            else:
                follower = self._latest(self._follower, t)
                twist = self._latest(self._twist, t)
                voltage = self._latest_voltage
            leader = self._leader.pop(t)
            self._prune(t)
            if self._last_step is not None and t - self._last_step < 1.0 / self.cfg["rate_hz"] - 1e-6:
                continue
            if follower is None:
                self.get_logger().warn("no recent follower pose: skipping the filter step", throttle_duration_sec=2.0)
                continue
            self._step(t, leader, follower, twist, voltage)

    def _latest(self, table, t):
        if not table:
            return None
        s = max(table)
        return table[s] if abs(t - s) <= self.cfg["stale_timeout"] else None

    def _prune(self, t):
        for table in (self._follower, self._twist, self._voltages):
            for s in [s for s in table if s < t - 2.0]:
                del table[s]

    def _step(self, t, leader, follower, twist, voltage):
        x1, y1, th1 = pose_of(leader)
        th2 = pose_of(follower)[2]
        measured = None if twist is None else (twist.twist.linear.x, twist.twist.angular.z)
        est = self.filter.update(t, (x1, y1, th1, th2), voltage, measured)
        self._last_step = t
        if not est.accepted:
            self.get_logger().warn(f"input rejected: {est.reason}", throttle_duration_sec=2.0)
        msg = TwistWithCovarianceStamped()
        msg.header.stamp = leader.header.stamp
        msg.header.frame_id = "leader"
        msg.twist.twist.linear.x, msg.twist.twist.angular.z = est.v, est.w
        cov = [0.0] * 36
        cov[0], cov[5], cov[30], cov[35] = (
            float(est.covariance[0, 0]),
            float(est.covariance[0, 1]),
            float(est.covariance[1, 0]),
            float(est.covariance[1, 1]),
        )
        msg.twist.covariance = cov
        self.pub.publish(msg)
        self.published += 1

    def _diagnostics(self):
        stats = self.filter.stats
        rejected = stats.get("rejected", 0)
        level = DiagnosticStatus.OK if self.published else DiagnosticStatus.WARN
        last = self.filter.last
        publish_diagnostics(
            self,
            self.diag_pub,
            diagnostic(
                "estimator: particle filter",
                "estimating" if self.published else "waiting for poses",
                level,
                steps=stats.get("steps", 0),
                rejected=rejected,
                resampled=stats.get("resampled", 0),
                reinitialised=sum(v for k, v in stats.items() if k.startswith("reinitialised")),
                v=f"{last.v:.4f}" if last else "nan",
                w=f"{last.w:.4f}" if last else "nan",
                std_v=f"{math.sqrt(max(last.covariance[0, 0], 0)):.4f}" if last else "nan",
            ),
        )


def main(args=None) -> int:
    return run_node(EstimatorNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
