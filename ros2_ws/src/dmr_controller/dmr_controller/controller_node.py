"""`controller`: tracked poses + velocity estimate + reference -> /dmr/wheel_torque_cmd.

One step per velocity estimate (the estimator runs once per control period). The poses are the
estimator's /dmr/tracked_poses (geometry_msgs/PoseArray [leader, follower]), not the raw mocap:
a frame the estimator's innovation gate rejected never reaches the torque. Stale or missing
inputs (poses or estimate older than `input_timeout`, no reference yet, a malformed message), no
wheel voltage from the bridge for `input_timeout` (no frames reach the robot: link down, bridge
dead), and an estimator that is not tracking (empty poses) give zero torque (the bridge's stop: 0 V) and an
error on /diagnostics, never a guess; when control resumes the torque ramps in over
`resume_ramp` s and the law sees the reference at most `catch_up` m from the leader until it has
caught up (base.ResumeRamp). With `sync_stamps` (lockstep simulation) a step waits for the
poses and reference of the estimate's own stamp; in real time the newest reference is carried
from its own stamp to the estimate's (trajectory.carried: the planner's timer and the mocap run
in an arbitrary phase, up to a period apart).

The torque message (sensor_msgs/JointState, `right_wheel`, `left_wheel`: effort in N m, and
velocity: the wheel speeds in rad/s of the velocity estimate the torque was computed at, which
the bridge's back-EMF compensation uses) carries the stamp of the measurement it answers.
"""

from __future__ import annotations

import math

from dmr_common import cdr
from dmr_common.conversions import pose_tuple, stamp_seconds
from dmr_common.node import ERROR, OK, DMRNode, Param, ParameterError, positive, status
from dmr_common.stamp_sync import StampSync
from dmr_common.topics import REFERENCE, TRACKED_POSES, VELOCITY_ESTIMATE, WHEEL_TORQUE, WHEEL_VOLTAGE, WHEELS

from dmr_dynamics.model import DMRModel, DMRParams, JackknifeError

from . import CONTROLLERS, default_config, make_controller
from .base import CATCH_UP, RESUME_RAMP, Observation, ResumeRamp
from .messages import from_point
from .trajectory import carried

# its inputs and its torque as dmr_common.cdr's named tuples, taken and written as CDR (rclpy's
# messages: a Python object for each of the reference's numbers)
JointState, Header = cdr.message_type(WHEEL_TORQUE.type), cdr.message_type("std_msgs/msg/Header")


class ControllerNode(DMRNode):
    PARAMS = [
        Param("controller", "robust", f"control law: {', '.join(CONTROLLERS)}", lambda v: v in CONTROLLERS, " | ".join(CONTROLLERS)),
        Param("polar_origin", [-2.0, 0.0], "origin of the polar coordinates (x, y), m", lambda v: len(v) == 2, "2 numbers"),
        Param("rate_hz", 10.0, "control rate (the period the laws integrate over)", positive, "> 0"),
        Param("input_timeout", 0.3, "s: older poses or estimates, or no wheel voltage for as long, give zero torque", positive, "> 0"),
        Param("sync_stamps", False, "wait for poses and reference of the estimate's stamp (lockstep simulation)"),
        Param("resume_ramp", RESUME_RAMP, "s over which the torque ramps back in after a stop", positive, "> 0"),
        Param("catch_up", CATCH_UP, "m: after a stop, the law sees the reference at most this far from the leader", positive, "> 0"),
    ]

    def __init__(self):
        super().__init__("controller")
        cfg = self.cfg
        model = DMRModel(self.declare_section("model", DMRParams))
        base = default_config(cfg["controller"])
        gains = self.declare_section("gains", type(base), defaults=base)
        try:
            self.law = make_controller(cfg["controller"], model, tuple(cfg["polar_origin"]), gains.to_dict())
        except ValueError as exc:
            raise ParameterError(f"parameters 'gains.*': {exc}") from exc
        self.dt = 1.0 / cfg["rate_hz"]
        timeout = cfg["input_timeout"]
        self.sync = StampSync(
            "estimate",
            ("poses", "reference"),
            exact=cfg["sync_stamps"],
            timeouts={"poses": timeout, "reference": timeout},
        )
        # estimates further apart than input_timeout: the bridge has sent 0 V meanwhile, a stop
        self.ramp = ResumeRamp(cfg["resume_ramp"], max_gap=timeout, catch_up=cfg["catch_up"])
        self.steps = 0
        self.zero_reason = "no estimate yet"
        self._last_estimate = None
        self._last_voltage = None  # stamp of the bridge's latest wheel-voltage message
        self.pub = self.publisher(WHEEL_TORQUE, as_cdr=True)
        self.subscribe(TRACKED_POSES, lambda m: self._on("poses", m), as_cdr=True)
        self.subscribe(REFERENCE, lambda m: self._on("reference", m), as_cdr=True)
        self.subscribe(VELOCITY_ESTIMATE, lambda m: self._on("estimate", m), as_cdr=True)
        self.subscribe(WHEEL_VOLTAGE, self._on_voltage, as_cdr=True)

    def _on_voltage(self, msg):
        # the newest stamp: a bridge working off a backlog publishes the voltage of an old command
        # (rejected, at 0 V) after newer ones; taken as the latest, it read as a link down for 0.3 s
        stamp = stamp_seconds(msg.header.stamp)
        self._last_voltage = stamp if self._last_voltage is None else max(self._last_voltage, stamp)

    def _on(self, name, msg):
        if name == "estimate":
            self._last_estimate = self.now()
        for step in self.sync.add(name, stamp_seconds(msg.header.stamp), msg):
            self._step(step.stamp, step.trigger, step.inputs["poses"], step.inputs["reference"])

    def _step(self, t, estimate, poses, ref_msg):
        tau, reason = (0.0, 0.0), ""
        if poses is None:
            reason = "no recent tracked poses from the estimator"
        elif len(poses.poses) != 2:
            reason = "the estimator is not tracking the robots (unseen too long, moved, or re-converging)"
        elif ref_msg is None:
            reason = "no reference (not started, or the planner is silent)"
        elif self._last_voltage is not None and t - self._last_voltage > self.cfg["input_timeout"]:
            # the bridge writes no frames (link down, bridge dead): the robot's watchdog stopped
            # it, so when frames flow again it is a resume (ramp, catch_up), not a continuation
            reason = f"no wheel voltage from the bridge for {t - self._last_voltage:.2f} s (link down?)"
        else:
            v, w = estimate.twist.twist.linear.x, estimate.twist.twist.angular.z
            try:
                ref = from_point(ref_msg.points[0], self.law.origin) if ref_msg.points else None
                if ref is None:
                    raise ValueError("empty reference")
                p = self.law.model.params
                ref = carried(ref, t - stamp_seconds(ref_msg.header.stamp), p.h1, p.h2, self.law.origin)
                obs = Observation(pose_tuple(poses.poses[0]), pose_tuple(poses.poses[1]))
                values = (*obs.leader, *obs.follower, v, w)
                if not all(math.isfinite(x) for x in values):
                    raise ValueError("non-finite pose or estimate")
                out, _ = self.law.step(obs, (v, w), self.ramp.reference(t, ref, obs.leader, self.law.origin), self.dt)
                tau = (float(out[0]), float(out[1]))
                if not all(math.isfinite(x) for x in tau):
                    tau, reason = (0.0, 0.0), "the control law returned a non-finite torque"
            except (ValueError, JackknifeError, ZeroDivisionError) as exc:
                tau, reason = (0.0, 0.0), f"cannot compute: {exc}"
        tau = self.ramp(t, tau, active=not reason)
        v, w = estimate.twist.twist.linear.x, estimate.twist.twist.angular.z
        speeds = list(self.law.model.wheel_speeds_of(v, w)) if math.isfinite(v) and math.isfinite(w) else [0.0, 0.0]
        if reason:
            self.zero_reason = reason
            self.get_logger().warn(f"zero torque: {reason}", throttle_duration_sec=2.0)
        else:
            self.zero_reason = ""
            self.steps += 1
        self.pub.publish(JointState(Header(estimate.header.stamp), name=WHEELS, velocity=speeds, effort=tau))

    def diagnostics(self):
        if self._last_estimate is None or self.now() - self._last_estimate > self.cfg["input_timeout"]:
            self.zero_reason = "no fresh velocity estimate: not commanding (the bridge sends 0 V)"
        if self.zero_reason:
            level, message = ERROR, f"zero torque: {self.zero_reason}"
        else:
            level, message = OK, "controlling (catching up after a stop)" if self.ramp.catching_up else "controlling"
        return status(f"controller: {self.cfg['controller']}", message, level, steps=self.steps, incomplete_inputs=self.sync.incomplete)


main = ControllerNode.main

if __name__ == "__main__":
    raise SystemExit(main())
