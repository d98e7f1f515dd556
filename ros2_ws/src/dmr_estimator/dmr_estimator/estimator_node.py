"""`estimator`: the particle filter as a node.

Subscribes the mocap poses (/vrpn_mocap/{leader,follower}/pose), the measured twist when there
is one (/vrpn_mocap/leader/twist) and what the bridge sent (/dmr/wheel_voltage_cmd, the voltages
applied over the last period); publishes, per step, /dmr/tracked_poses (geometry_msgs/PoseArray,
frame `world`: [leader, follower] as the filter's innovation gate accepted them, or predicted
where a body was unseen or gated out; empty while the filter is not tracking, see
ParticleFilter._track) and then /dmr/velocity_estimate (geometry_msgs/TwistWithCovarianceStamped,
frame `leader`: linear.x = v1, angular.z = w1, covariance of (v1, w1) in the (0, 0), (0, 5),
(5, 0), (5, 5) entries).

A step runs per leader pose (at most `rate_hz` per second). With `sync_stamps` (lockstep
simulation) a step waits until the follower pose and twist of the same stamp and the voltage of
the previous step are in, so that a run does not depend on message arrival order; an occluded
body arrives there as a NaN pose (vicon_sim), so the period still happens. In real time an
occluded body is silent, as from a mocap driver: a follower pose (or twist) further than
`stale_timeout` from the leader's stamp counts as unseen (the filter predicts it); a silent
leader means no step, no estimate, so no torque: the bridge's command timeout (0.3 s, the
ride-through) sends 0 V. (Steps on the prediction alone, stamped ahead of a pose that was only
late, threw that pose away as going back in time on a loaded machine: tried, and left out.)
"""

from __future__ import annotations

import math

from dmr_common import cdr
from dmr_common.conversions import pose_msg, pose_tuple, stamp_seconds, twist_covariance
from dmr_common.node import OK, WARN, DMRNode, Param, non_negative, positive, status
from dmr_common.rate import RateSchedule
from dmr_common.stamp_sync import StampSync
from dmr_common.topics import (
    FOLLOWER_POSE,
    LEADER_POSE,
    LEADER_TWIST,
    TRACKED_POSES,
    VELOCITY_ESTIMATE,
    WHEEL_VOLTAGE,
    WHEELS,
    WORLD_FRAME,
)

from dmr_dynamics.model import DMRParams

from .particle_filter import ParticleFilter, PFConfig, warm

# its inputs and outputs as dmr_common.cdr's named tuples, taken and written as CDR: rclpy's
# messages cost more of its CPU than the filter's step
PoseArray, Header = cdr.message_type(TRACKED_POSES.type), cdr.message_type("std_msgs/msg/Header")
TwistWithCovarianceStamped = cdr.message_type(VELOCITY_ESTIMATE.type)
TwistWithCovariance, Twist, Vector3 = (cdr.message_type(f"geometry_msgs/msg/{t}") for t in ("TwistWithCovariance", "Twist", "Vector3"))


class EstimatorNode(DMRNode):
    PARAMS = [
        Param("rate_hz", 10.0, "filter steps per second at most (one per leader pose)", positive, "> 0"),
        Param("use_twist", True, "use /vrpn_mocap/leader/twist as the measured velocity (else differentiate poses)"),
        Param("sync_stamps", False, "wait for inputs of matching stamps (lockstep simulation)"),
        Param("stale_timeout", 0.15, "s: a follower pose or twist this far from the leader's stamp is unseen", positive, "> 0"),
        Param("seed", 0, "random seed of the filter", non_negative, ">= 0"),
        Param("leader_pose_topic", LEADER_POSE.name, "leader pose topic"),
        Param("follower_pose_topic", FOLLOWER_POSE.name, "follower pose topic"),
        Param("twist_topic", LEADER_TWIST.name, "measured leader twist topic"),
    ]

    def __init__(self):
        super().__init__("estimator")
        cfg = self.cfg
        params = self.declare_section("model", DMRParams)
        self.filter = ParticleFilter(params, self.declare_section("pf", PFConfig), seed=cfg["seed"])
        if warning := self.filter.config.calibration_warning():
            self.get_logger().warn(warning)
        if self.filter.config.compiled:
            # numba's import and the kernels' load from their cache (the model's and the filter's
            # step, ~1.5 s here), while Fast DDS discovers the participant, before the
            # subscriptions exist and the node reports ready: never in a step (loaded in the
            # first one, a replay at 4x lost 16 periods)
            warm()
        same = ("follower", "twist") if cfg["use_twist"] else ("follower",)
        stale = cfg["stale_timeout"]
        # the voltage applied since the previous step: in real time the latest, whatever its age
        self.sync = StampSync("leader", same, ("voltage",), exact=cfg["sync_stamps"], timeouts={"follower": stale, "twist": stale})
        self.schedule = RateSchedule(cfg["rate_hz"])  # a 100 Hz mocap stepped at rate_hz
        self.published = 0
        self.poses_pub = self.publisher(TRACKED_POSES, as_cdr=True)
        self.pub = self.publisher(VELOCITY_ESTIMATE, as_cdr=True)
        self.subscribe(LEADER_POSE, lambda m: self._on("leader", m), cfg["leader_pose_topic"], as_cdr=True)
        self.subscribe(FOLLOWER_POSE, lambda m: self._on("follower", m), cfg["follower_pose_topic"], as_cdr=True)
        if cfg["use_twist"]:
            self.subscribe(LEADER_TWIST, lambda m: self._on("twist", m), cfg["twist_topic"], as_cdr=True)
        self.subscribe(WHEEL_VOLTAGE, lambda m: self._on("voltage", m), as_cdr=True)

    def _on(self, name, msg):
        if not self.inputs_matched():  # a respawn: until every input is heard (the voltage above all), no step on a guess
            self.get_logger().warn(f"waiting for a publisher on {', '.join(self.unmatched_inputs())}", throttle_duration_sec=2.0)
            return
        for step in self.sync.add(name, stamp_seconds(msg.header.stamp), msg):
            t = step.stamp
            if not self.schedule.take(t):
                continue
            self._step(t, step.trigger, step.inputs["follower"], step.inputs.get("twist"), _voltage(step.inputs["voltage"]))

    def _step(self, t, leader, follower, twist, voltage):
        x1, y1, th1 = pose_tuple(leader.pose)  # NaN when unseen (vicon_sim in lockstep)
        th2 = pose_tuple(follower.pose)[2] if follower is not None else math.nan
        measured = None if twist is None else (twist.twist.linear.x, twist.twist.angular.z)
        if measured is not None and not all(math.isfinite(x) for x in measured):
            measured = None  # unseen with its body (vicon_sim's NaN in lockstep)
        est = self.filter.update(t, (x1, y1, th1, th2), voltage, measured)
        if not est.accepted:
            self.get_logger().warn(f"input rejected: {est.reason}", throttle_duration_sec=2.0)
        elif not est.tracking:
            self.get_logger().warn("not tracking the robots: no poses for the controller", throttle_duration_sec=2.0)
        stamp = leader.header.stamp  # the measurement's own stamp, exactly
        self._publish_poses(stamp, est, (x1, y1, th1), follower)
        twist = Twist(Vector3(x=float(est.v)), Vector3(z=float(est.w)))
        self.pub.publish(TwistWithCovarianceStamped(Header(stamp, "leader"), TwistWithCovariance(twist, twist_covariance(est.covariance))))
        self.published += 1

    def _publish_poses(self, stamp, est, leader, follower):
        measured_follower = pose_tuple(follower.pose) if follower is not None else (math.nan,) * 3
        tracked = self.filter.tracked_poses(est, leader, measured_follower)
        self.poses_pub.publish(PoseArray(Header(stamp, WORLD_FRAME), [pose_msg(*pose, cdr.message_type) for pose in tracked or ()]))

    def diagnostics(self):
        stats = self.filter.stats
        last = self.filter.last
        return status(
            "estimator: particle filter",
            "estimating" if self.published else "waiting for poses",
            OK if self.published else WARN,
            steps=stats.get("steps", 0),
            rejected=stats.get("rejected", 0),
            gated=stats.get("gated: leader", 0) + stats.get("gated: follower", 0),
            tracking=bool(last and last.tracking),
            resampled=stats.get("resampled", 0),
            reinitialised=sum(v for k, v in stats.items() if k.startswith("reinitialised")),
            incomplete_inputs=self.sync.incomplete,
            v=f"{last.v:.4f}" if last else "nan",
            w=f"{last.w:.4f}" if last else "nan",
            std_v=f"{math.sqrt(max(last.covariance[0, 0], 0)):.4f}" if last else "nan",
            covariance_scale=f"{self.filter.covariance_scale:.3f}",  # the published over the particles' (whiteness_rate)
            # the share of a step still under the previous command, as the filter infers it (delay_rate)
            **({"delay_share": f"{self.filter.delay_share:.3f}"} if self.filter.config.delay_rate > 0 else {}),
        )


def _voltage(msg) -> tuple[float, float]:
    """(V_R, V_L) of a wheel-voltage message; 0 V when there is none or it is malformed."""
    if msg is None:
        return 0.0, 0.0
    try:
        names = list(msg.name)
        return tuple(float(msg.effort[names.index(w)]) for w in WHEELS)
    except (ValueError, IndexError):
        return 0.0, 0.0


main = EstimatorNode.main

if __name__ == "__main__":
    raise SystemExit(main())
