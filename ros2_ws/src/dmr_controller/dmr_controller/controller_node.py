"""`controller`: poses + velocity estimate + reference -> /dmr/wheel_torque_cmd.

One step per velocity estimate (the estimator runs once per control period). Stale or missing
inputs (a pose or estimate older than `input_timeout`, no reference yet, a malformed message)
give zero torque and an error on /diagnostics, never a guess. With `sync_stamps` (lockstep
simulation) a step waits for the poses and reference of the estimate's own stamp.

The torque message (sensor_msgs/JointState, `right_wheel`, `left_wheel`, effort in N m) carries
the stamp of the measurement it answers.
"""

from __future__ import annotations

import math

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseStamped, TwistWithCovarianceStamped
from rclpy.node import Node
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import MultiDOFJointTrajectory

from dmr_dynamics.model import DMRParams, JackknifeError
from dmr_dynamics.node_utils import (
    Param,
    ParameterError,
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

from . import CONTROLLERS, make_controller
from .base import Observation
from .messages import from_point

PARAMS = [
    Param("controller", "robust", f"control law: {', '.join(CONTROLLERS)}", lambda v: v in CONTROLLERS, " | ".join(CONTROLLERS)),
    Param("polar_origin", [-2.0, 0.0], "origin of the polar coordinates (x, y), m", lambda v: len(v) == 2, "2 numbers"),
    Param("rate_hz", 10.0, "control rate (the period the laws integrate over)", positive, "> 0"),
    Param("input_timeout", 0.3, "s: older poses or estimates give zero torque", positive, "> 0"),
    Param("sync_stamps", False, "wait for poses and reference of the estimate's stamp (lockstep simulation)"),
    Param("leader_pose_topic", "/vrpn_mocap/leader/pose", "leader pose topic"),
    Param("follower_pose_topic", "/vrpn_mocap/follower/pose", "follower pose topic"),
]


class ControllerNode(Node):
    def __init__(self):
        super().__init__("controller")
        cfg = declare_params(self, PARAMS)
        self.cfg = cfg
        params = build_dataclass(DMRParams, "model", declare_dataclass(self, "model", DMRParams()))
        from dmr_dynamics.model import DMRModel

        probe = make_controller(cfg["controller"], DMRModel(params), tuple(cfg["polar_origin"]))
        gains = declare_dataclass(self, "gains", probe.config)
        gains = {k: (math.inf if v == 1e300 else v) for k, v in gains.items()}
        try:
            self.law = make_controller(cfg["controller"], DMRModel(params), tuple(cfg["polar_origin"]), gains)
        except ValueError as exc:
            raise ParameterError(f"parameters 'gains.*': {exc}") from exc
        self.dt = 1.0 / cfg["rate_hz"]
        self._leader, self._follower, self._ref = {}, {}, {}
        self._estimates = {}
        self.steps = 0
        self.zero_reason = "no estimate yet"
        self._last_estimate = None
        self.pub = self.create_publisher(JointState, "/dmr/wheel_torque_cmd", 10)
        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.create_subscription(PoseStamped, cfg["leader_pose_topic"], lambda m: self._store(self._leader, m), 20)
        self.create_subscription(PoseStamped, cfg["follower_pose_topic"], lambda m: self._store(self._follower, m), 20)
        self.create_subscription(MultiDOFJointTrajectory, "/dmr/reference", lambda m: self._store(self._ref, m), 20)
        self.create_subscription(TwistWithCovarianceStamped, "/dmr/velocity_estimate", lambda m: self._store(self._estimates, m), 20)
        self.create_timer(1.0, self._diagnostics)

    def _store(self, table, msg):
        if table is self._estimates:
            self._last_estimate = self.get_clock().now().nanoseconds * 1e-9
        table[stamp_seconds(msg.header.stamp)] = msg
        for s in [s for s in table if s < stamp_seconds(msg.header.stamp) - 2.0]:
            del table[s]
        self._try_steps()

    def _pick(self, table, t):
        if self.cfg["sync_stamps"]:
            return table.get(t)
        if not table:
            return None
        s = max(table)
        return table[s] if abs(t - s) <= self.cfg["input_timeout"] else None

    def _try_steps(self):
        while self._estimates:
            t = min(self._estimates)
            leader, follower, ref = self._pick(self._leader, t), self._pick(self._follower, t), self._pick(self._ref, t)
            if self.cfg["sync_stamps"] and (leader is None or follower is None or ref is None):
                if len(self._estimates) < 3:
                    return  # the rest of this period's inputs are on their way
                # two newer periods are waiting: this one's inputs were lost (zero torque below)
            estimate = self._estimates.pop(t)
            self._step(t, estimate, leader, follower, ref)

    def _step(self, t, estimate, leader, follower, ref_msg):
        tau, reason = (0.0, 0.0), ""
        if leader is None or follower is None:
            reason = "no recent pose of the leader or the follower"
        elif ref_msg is None:
            reason = "no reference (not started, or the planner is silent)"
        else:
            v, w = estimate.twist.twist.linear.x, estimate.twist.twist.angular.z
            try:
                ref = from_point(ref_msg.points[0], self.law.origin) if ref_msg.points else None
                if ref is None:
                    raise ValueError("empty reference")
                obs = Observation(
                    (leader.pose.position.x, leader.pose.position.y, quaternion_to_yaw(leader.pose.orientation)),
                    (follower.pose.position.x, follower.pose.position.y, quaternion_to_yaw(follower.pose.orientation)),
                )
                values = (*obs.leader, *obs.follower, v, w)
                if not all(math.isfinite(x) for x in values):
                    raise ValueError("non-finite pose or estimate")
                out, _ = self.law.step(obs, (v, w), ref, self.dt)
                tau = (float(out[0]), float(out[1]))
                if not all(math.isfinite(x) for x in tau):
                    tau, reason = (0.0, 0.0), "the control law returned a non-finite torque"
            except (ValueError, JackknifeError, ZeroDivisionError) as exc:
                tau, reason = (0.0, 0.0), f"cannot compute: {exc}"
        if reason:
            self.zero_reason = reason
            self.get_logger().warn(f"zero torque: {reason}", throttle_duration_sec=2.0)
        else:
            self.zero_reason = ""
            self.steps += 1
        msg = JointState()
        msg.header.stamp = estimate.header.stamp
        msg.name = ["right_wheel", "left_wheel"]
        msg.effort = list(tau)
        self.pub.publish(msg)

    def _diagnostics(self):
        now = self.get_clock().now().nanoseconds * 1e-9
        if self._last_estimate is None or now - self._last_estimate > self.cfg["input_timeout"]:
            self.zero_reason = "no fresh velocity estimate: not commanding (the bridge sends 0 V)"
        if self.zero_reason:
            level, message = DiagnosticStatus.ERROR, f"zero torque: {self.zero_reason}"
        else:
            level, message = DiagnosticStatus.OK, "controlling"
        publish_diagnostics(self, self.diag_pub, diagnostic(f"controller: {self.cfg['controller']}", message, level, steps=self.steps))


def main(args=None) -> int:
    return run_node(ControllerNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
