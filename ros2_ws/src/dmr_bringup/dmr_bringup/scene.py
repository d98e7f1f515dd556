"""The scene of a run, as plain shapes (no rclpy, no Foxglove): both robots as bodies with their
wheels and heading, the rigid links through the hitch, the planned path, the reference point,
trails of both robots and the polar origin; and the frames world -> leader, world -> follower,
leader -> hitch. The viewer renders the same shapes twice: as visualization_msgs/MarkerArray on
DDS (RViz, the bag) and as a Foxglove SceneUpdate on its WebSocket.

Geometry (the paper's Fig. 1, Table I): the hitch is h1 behind the leader's centre (x1, y1) along
its heading theta1; the follower's centre (x2, y2) is h2 behind the hitch along theta2. The
leader's wheels are b either side of its centre, radius r.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

from dmr_common.conversions import quaternion_to_yaw

from dmr_controller.messages import from_point
from dmr_controller.trajectory import carried
from dmr_dynamics.model import DMRParams

LEADER_COLOR = (0.15, 0.45, 0.85, 0.9)
FOLLOWER_COLOR = (0.9, 0.5, 0.1, 0.9)
WHEEL_COLOR = (0.1, 0.1, 0.1, 1.0)
LINK_COLOR = (0.4, 0.4, 0.4, 1.0)
PLAN_COLOR = (0.2, 0.7, 0.2, 0.8)
REFERENCE_COLOR = (0.9, 0.1, 0.1, 1.0)
ORIGIN_COLOR = (0.5, 0.1, 0.6, 1.0)
PLAN_POINTS = 150
BODY_HEIGHT = 0.04
WHEEL_WIDTH = 0.02


@dataclass(frozen=True)
class Shape:
    """One primitive in the world frame. kind: cube / sphere / arrow (size = length, shaft
    diameter, head diameter) / line (a strip through `points`, size[0] its width)."""

    ns: str  # what it belongs to (a Foxglove entity, a Marker namespace)
    kind: str
    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    yaw: float = 0.0
    size: tuple = (0.01, 0.01, 0.01)
    color: tuple = (1.0, 1.0, 1.0, 1.0)
    points: tuple = ()  # ((x, y), ...) for a line


def hitch_point(x1: float, y1: float, th1: float, h1: float) -> tuple[float, float]:
    return x1 - h1 * math.cos(th1), y1 - h1 * math.sin(th1)


def _at(x, y, yaw, dx, dy):
    """The point (dx, dy) of a body at (x, y, yaw), in the world."""
    return x + dx * math.cos(yaw) - dy * math.sin(yaw), y + dx * math.sin(yaw) + dy * math.cos(yaw)


def wrap(angle: float) -> float:
    return (angle + math.pi) % (2 * math.pi) - math.pi


class Scene:
    """The latest state of the run, and its shapes. Feed it poses (x, y, theta), the plan and the
    reference as they come; `shapes()` and `frames()` draw what it has."""

    def __init__(self, params: DMRParams, polar_origin=(0.0, 0.0), trail_length: int = 100):
        self.params = params
        self.polar_origin = tuple(polar_origin)
        self.leader = self.follower = self.reference = None
        self.plan: tuple = ()
        self.trails = {"leader": deque(maxlen=trail_length), "follower": deque(maxlen=trail_length)}

    def set_poses(self, leader, follower):
        """Poses (x, y, theta) as the controller sees them (measured, or predicted where the
        estimator's gate left the measurement out); a None or non-finite one keeps the last."""
        for name, pose in (("leader", leader), ("follower", follower)):
            if pose is not None and all(math.isfinite(v) for v in pose):
                setattr(self, name, tuple(pose))
                self.trails[name].append(pose[:2])

    def set_plan(self, points):
        """The plan's leader positions, at most PLAN_POINTS of them (a point per period is far more
        than a line on screen needs, and it goes into every scene message)."""
        points = [(float(x), float(y)) for x, y in points]
        step = max(1, math.ceil(len(points) / PLAN_POINTS))
        self.plan = tuple(points[::step] + ([points[-1]] if (len(points) - 1) % step else []))

    def set_reference(self, pose):
        self.reference = tuple(pose)

    def set_reference_point(self, point, dt: float):
        """The reference from a /dmr/reference point stamped dt s before the poses (either sign):
        carried there by its own rates as the controller does (trajectory.carried: in real time
        the planner's and the mocap's stamps are up to a period apart); a point without rates, or
        one on the polar origin itself (a bag without its run's origin), as it is."""
        if not point.transforms:
            return
        t = point.transforms[0]
        pose = (t.translation.x, t.translation.y, quaternion_to_yaw(t.rotation))
        if dt == 0.0:  # lockstep: the point is the reference at the poses' stamp
            self.set_reference(pose)
            return
        try:
            ref = carried(from_point(point, self.polar_origin), dt, self.params.h1, self.params.h2, self.polar_origin)
            pose = (ref.x, ref.y, ref.th1)
        except (ValueError, ZeroDivisionError):
            pass
        self.set_reference(pose)

    def tracking_error(self):
        """(e_x, e_y, e_theta) = leader pose - reference, or None."""
        if self.leader is None or self.reference is None:
            return None
        (x, y, th), (xd, yd, thd) = self.leader, self.reference
        return x - xd, y - yd, wrap(th - thd)

    def _robot(self, name, pose, color, half_length):
        p = self.params
        x, y, th = pose
        half_width = p.b if name == "leader" else 0.8 * p.b
        out = [
            Shape(name, "cube", x, y, BODY_HEIGHT / 2 + p.r / 2, th, (2 * half_length, 2 * half_width - WHEEL_WIDTH, BODY_HEIGHT), color),
            Shape(name, "arrow", x, y, BODY_HEIGHT + p.r, th, (1.5 * half_length, 0.01, 0.025), color),
        ]
        for side in (1, -1):
            wx, wy = _at(x, y, th, 0.0, side * half_width)
            out.append(Shape(name, "cube", wx, wy, p.r, th, (2 * p.r, WHEEL_WIDTH, 2 * p.r), WHEEL_COLOR))
        return out

    def shapes(self) -> list[Shape]:
        p = self.params
        out = [Shape("polar_origin", "sphere", *self.polar_origin, 0.01, 0.0, (0.04, 0.04, 0.04), ORIGIN_COLOR)]
        if len(self.plan) >= 2:
            out.append(Shape("plan", "line", size=(0.005, 0, 0), color=PLAN_COLOR, points=self.plan))
        if self.reference is not None:
            out.append(Shape("reference", "sphere", self.reference[0], self.reference[1], 0.02, 0.0, (0.03, 0.03, 0.03), REFERENCE_COLOR))
        for name, color in (("leader", LEADER_COLOR), ("follower", FOLLOWER_COLOR)):
            if len(self.trails[name]) >= 2:
                out.append(Shape(f"{name}_trail", "line", size=(0.004, 0, 0), color=color[:3] + (0.5,), points=tuple(self.trails[name])))
        if self.leader is not None:
            out += self._robot("leader", self.leader, LEADER_COLOR, 0.6 * max(p.h1, 0.05) + 0.02)
        if self.follower is not None:
            out += self._robot("follower", self.follower, FOLLOWER_COLOR, 0.6 * max(p.h2, 0.05) + 0.02)
        if self.leader is not None and self.follower is not None:
            hx, hy = hitch_point(*self.leader, p.h1)
            links = ((self.leader[0], self.leader[1]), (hx, hy), (self.follower[0], self.follower[1]))
            out.append(Shape("hitch", "line", z=BODY_HEIGHT + p.r, size=(0.008, 0, 0), color=LINK_COLOR, points=links))
            out.append(Shape("hitch", "sphere", hx, hy, BODY_HEIGHT + p.r, 0.0, (0.02, 0.02, 0.02), LINK_COLOR))
        return out

    def frames(self) -> list[tuple[str, str, float, float, float]]:
        """(parent, child, x, y, yaw): world -> leader, world -> follower, leader -> hitch."""
        out = []
        if self.leader is not None:
            out.append(("world", "leader", *self.leader))
            out.append(("leader", "hitch", -self.params.h1, 0.0, 0.0))
        if self.follower is not None:
            out.append(("world", "follower", *self.follower))
        return out
