"""`vicon_sim`: the motion-capture system watching the simulated robots.

Subscribes /dmr/ground_truth/{leader,follower}; for each pair with the same stamp (at most
`rate_hz` per second) publishes /vrpn_mocap/{leader,follower}/pose (geometry_msgs/PoseStamped,
frame `world`) and /vrpn_mocap/leader/twist (geometry_msgs/TwistStamped, body frame: linear.x =
v1, angular.z = w1), measured by dmr_dynamics.mocap (the library loop's own measurement model):
the same truth and seed give the same measurements as `./dmr simulate`, faults included
(`faults`: a JSON list of the scenario's mocap faults, times from /dmr/start). A body the mocap
does not report (occluded, dropped) is not published in real time, as a mocap driver does; in
lockstep it is published as a NaN pose (and twist), so that every period still has its poses.
"""

from __future__ import annotations

import math

from dmr_common import cdr
from dmr_common.conversions import pose_msg, pose_tuple, stamp_seconds
from dmr_common.node import OK, WARN, DMRNode, Param, ParameterError, non_negative, positive, status
from dmr_common.rate import RateSchedule
from dmr_common.topics import FOLLOWER_POSE, LEADER_POSE, LEADER_TWIST, START, TRUTH_FOLLOWER, TRUTH_LEADER, WORLD_FRAME

from dmr_dynamics.faults import faults_from_json
from dmr_dynamics.mocap import MOCAP_FAULTS, Mocap, MocapNoise

from .scenario import MOCAP_OWN_NOISE, PAPER_VELOCITY_NOISE

# its inputs and outputs as dmr_common.cdr's named tuples: rclpy's messages were half of its CPU
Header, Twist, Vector3 = (cdr.message_type(t) for t in ("std_msgs/msg/Header", "geometry_msgs/msg/Twist", "geometry_msgs/msg/Vector3"))
PoseStamped, TwistStamped = cdr.message_type(LEADER_POSE.type), cdr.message_type(LEADER_TWIST.type)


class ViconSim(DMRNode):
    PARAMS = [
        Param("rate_hz", 10.0, "measurements per second (at most one per ground-truth stamp)", positive, "> 0"),
        Param("position_noise", MOCAP_OWN_NOISE[0], "std of the measured x, y of each robot, m", non_negative, ">= 0"),
        Param("heading_noise", MOCAP_OWN_NOISE[1], "std of the measured heading of each robot, rad", non_negative, ">= 0"),
        Param("velocity_noise", PAPER_VELOCITY_NOISE[0], "std of the measured v1, m/s (delta_k)", non_negative, ">= 0"),
        Param("yaw_rate_noise", PAPER_VELOCITY_NOISE[1], "std of the measured w1, rad/s (delta_k)", non_negative, ">= 0"),
        Param("publish_twist", True, "publish /vrpn_mocap/leader/twist (without it the estimator differentiates poses)"),
        Param("seed", 0, "random seed of the noise", non_negative, ">= 0"),
        Param("lockstep", False, "simulated time in lockstep: an unseen body is published as a NaN pose, not left out"),
        Param("faults", "[]", f"JSON list of mocap faults ({', '.join(MOCAP_FAULTS)}), times from /dmr/start"),
    ]

    def __init__(self):
        super().__init__("vicon_sim")
        c = self.cfg
        try:
            faults = faults_from_json(c["faults"], MOCAP_FAULTS)
        except ValueError as exc:
            raise ParameterError(f"parameter 'faults': {exc}") from exc
        noise = MocapNoise(c["position_noise"], c["heading_noise"], c["velocity_noise"], c["yaw_rate_noise"])
        self.mocap = Mocap(noise, c["seed"], faults)
        self._start = 0.0 if c["lockstep"] else None  # lockstep: sim time 0 is the start
        self.unseen = 0
        self._pending = {}  # stamp -> {"leader": msg, "follower": msg}
        self.schedule = RateSchedule(c["rate_hz"])
        self.published = 0
        self.pose_pubs = {"leader": self.publisher(LEADER_POSE, as_cdr=True), "follower": self.publisher(FOLLOWER_POSE, as_cdr=True)}
        self.twist_pub = self.publisher(LEADER_TWIST, as_cdr=True)
        self.subscribe(TRUTH_LEADER, lambda msg: self._on_truth("leader", msg), as_cdr=True)
        self.subscribe(TRUTH_FOLLOWER, lambda msg: self._on_truth("follower", msg), as_cdr=True)
        self.subscribe(START, self._on_start)

    def _on_start(self, _msg):
        if self._start is None:
            self._start = self.now()

    def _on_truth(self, name, msg):  # a nav_msgs/Odometry
        t = stamp_seconds(msg.header.stamp)
        entry = self._pending.setdefault(t, {})
        entry[name] = msg
        if len(entry) < 2:
            return
        for stale in [s for s in self._pending if s <= t]:
            del self._pending[stale]
        if not self.schedule.take(t):  # rate_hz on a schedule, as a mocap's frames are
            return
        self._measure(entry["leader"], entry["follower"])

    def _measure(self, leader, follower):
        truth = leader.twist.twist
        # before the start, faults are not yet due
        t = stamp_seconds(leader.header.stamp) - self._start if self._start is not None else -math.inf
        poses = self.mocap.measure(pose_tuple(leader.pose.pose), pose_tuple(follower.pose.pose), (truth.linear.x, truth.angular.z), t)
        lockstep = self.cfg["lockstep"]
        unseen = (math.nan,) * 3
        self.unseen += sum(p is None for p in poses[:2])
        measured = {name: pose if pose is not None else unseen for name, pose in zip(("leader", "follower"), poses[:2])}
        stamp = leader.header.stamp
        if self.cfg["publish_twist"] and (poses[2] is not None or lockstep):
            v, w = poses[2] or (math.nan, math.nan)
            self.twist_pub.publish(TwistStamped(Header(stamp, "leader"), Twist(Vector3(x=v), Vector3(z=w))))
        for name in ("follower", "leader"):  # the leader's pose last: it triggers the estimator's step
            if measured[name] is unseen and not lockstep:
                continue
            self.pose_pubs[name].publish(PoseStamped(Header(stamp, WORLD_FRAME), pose_msg(*measured[name], cdr.message_type)))
        self.published += 1

    def diagnostics(self):
        return status(
            "vicon_sim: mocap",
            "publishing" if self.published else "no ground truth yet",
            OK if self.published else WARN,
            measurements=self.published,
            unseen_bodies=self.unseen,
            faults=len(self.mocap.faults),
        )


main = ViconSim.main

if __name__ == "__main__":
    raise SystemExit(main())
