"""`trajectory_planner`: the reference, checked and published.

Builds the trajectory from `trajectory` (a YAML mapping, as in a scenario file) over `duration`
seconds with the nominal h1, h2, refuses it (and exits) if it breaks an assumption, publishes
the whole plan once on /dmr/trajectory (transient-local) and, after /dmr/start, the current
sample on /dmr/reference at once and then at `rate_hz` (trajectory_msgs/MultiDOFJointTrajectory,
one point, joints `leader` and `follower`). On simulated time in lockstep (`lockstep`) it answers every
/clock tick instead of running a timer, so every control period gets its reference.
"""

from __future__ import annotations

import yaml
from dmr_common import cdr
from dmr_common.conversions import seconds_to_stamp, stamp_seconds
from dmr_common.node import OK, DMRNode, Param, ParameterError, non_negative, positive, status
from dmr_common.topics import CLOCK, REFERENCE, START, TRAJECTORY, WORLD_FRAME
from rosgraph_msgs.msg import Clock

from .messages import JOINTS, to_point
from .trajectory import PlanError, make_trajectory

# the plan and the reference as dmr_common.cdr's named tuples, written as CDR (rclpy's messages:
# a checked Python object for each of a point's 38 numbers)
MultiDOFJointTrajectory, Header = cdr.message_type(REFERENCE.type), cdr.message_type("std_msgs/msg/Header")


class TrajectoryPlanner(DMRNode):
    PARAMS = [
        Param(
            "trajectory",
            "{type: line, speed: 0.15, polar_origin: [-2.0, 0.0]}",
            "the trajectory as a YAML mapping (type, its parameters, polar_origin)",
        ),
        Param("duration", 40.0, "length of the plan, s", positive, "> 0"),
        Param("rate_hz", 10.0, "reference samples per second", positive, "> 0"),
        Param("h1", 0.05, "nominal joint to leader centre of mass, m (for the follower's desired heading)", non_negative, ">= 0"),
        Param("h2", 0.05, "nominal joint to follower centre of mass, m", positive, "> 0"),
        Param("lockstep", False, "answer each /clock tick (lockstep simulation) instead of a timer"),
    ]

    def __init__(self):
        super().__init__("trajectory_planner")
        cfg = self.cfg
        try:
            spec = yaml.safe_load(cfg["trajectory"])
            self.traj = make_trajectory(spec if isinstance(spec, dict) else {}, cfg["duration"], cfg["h1"], cfg["h2"])
            self.margins = self.traj.check_plan()
        except (yaml.YAMLError, ValueError) as exc:  # PlanError is a ValueError
            kind = "plan refused" if isinstance(exc, PlanError) else "bad trajectory"
            raise ParameterError(f"parameter 'trajectory': {kind}: {exc}") from exc
        self.period = 1.0 / cfg["rate_hz"]
        # lockstep: simulated time is the plan's time (dmr_sim ticks only after /dmr/start). References
        # go out from /dmr/start on, when every reader has matched (the start handshake): dmr_sim's
        # /clock(0) at its own start could come first, and its reference reached the recorder but
        # not a controller still being discovered (period 0 then waited dmr_sim's frame_timeout and
        # ran at 0 V, 1 in 4 lockstep runs once this node started faster)
        self.t0 = None
        self._last_tick = None  # the latest /clock seen (not `_clock`: rclpy's Node has one)
        self.published = 0
        self.plan_pub = self.publisher(TRAJECTORY, as_cdr=True)
        self.ref_pub = self.publisher(REFERENCE, as_cdr=True)
        self.subscribe(START, self._on_start)
        self._publish_plan()
        if cfg["lockstep"]:
            self.subscribe(CLOCK, self._on_clock)
        else:
            self.create_timer(self.period, self._on_timer)

    def _publish_plan(self):
        n = int(round(self.cfg["duration"] / self.period)) + 1
        points = [to_point(self.traj.sample(k * self.period), self.cfg["h1"], self.cfg["h2"], cdr.message_type) for k in range(n)]
        # stamped when it was planned; time_from_start counts from /dmr/start
        self.plan_pub.publish(MultiDOFJointTrajectory(Header(self.get_clock().now().to_msg(), WORLD_FRAME), JOINTS, points))

    def _on_start(self, _msg):
        if self.t0 is None:
            if self.cfg["lockstep"]:
                self.t0 = 0.0
                if self._last_tick is not None:  # dmr_sim's /clock(0) came first: its reference now
                    self._publish(self._last_tick)
            else:
                self.t0 = self.now()
                # the plan's first sample now, not at the timer's next tick: a pose in between would
                # find no reference and its period would go without a command (and before the log
                # line: a node's first log call takes 40-90 ms here)
                self._publish(self.t0)
            self.get_logger().info(f"reference starts (plan margins: {self.margins})")

    def _publish(self, now):
        if self.t0 is None:
            return
        point = to_point(self.traj.sample(now - self.t0), self.cfg["h1"], self.cfg["h2"], cdr.message_type)
        self.ref_pub.publish(MultiDOFJointTrajectory(Header(seconds_to_stamp(now), WORLD_FRAME), JOINTS, [point]))
        self.published += 1

    def _on_timer(self):
        self._publish(self.now())

    def _on_clock(self, msg: Clock):
        now = stamp_seconds(msg.clock)
        if now != self._last_tick:  # one reference per tick: dmr_sim's /clock(0) at its start and its period 0 are one
            self._last_tick = now
            self._publish(now)  # nothing before /dmr/start

    def diagnostics(self):
        started = self.t0 is not None
        return status(
            "trajectory_planner: reference",
            "publishing" if started else "waiting for /dmr/start",
            OK,
            samples=self.published,
            **{k: f"{v:.3f}" for k, v in self.margins.items()},
        )


main = TrajectoryPlanner.main

if __name__ == "__main__":
    raise SystemExit(main())
