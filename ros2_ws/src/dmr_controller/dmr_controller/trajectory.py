"""Reference trajectories of the leader, and the follower heading that the hitch implies.

Each family gives the leader's desired position (x_d1, y_d1)(t) with derivatives up to the third
(analytically, or from a spline for `waypoints`). From them: th_d1 = atan2(y', x'), v_d1, w_d1
and their rates; the follower's th_d2 by integrating the hitch kinematics (3) along the path,
w2 = (v1 sin(th1 - th2) - h1 w1 cos(th1 - th2)) / h2; z_d (20) and z_d_dot; and the polar
coordinates rho_d1, phi_d1 of the leader about `polar_origin` with two derivatives (16).

`check_plan` tests the whole plan against Assumption 1 (no jack-knife), Assumption 2
(|cos(phi1 - th1)| and rho1 bounded away from zero) and forward motion, and raises PlanError
saying which assumption fails, when, and by how much.
"""

from __future__ import annotations

import bisect
import functools
import inspect
import json
import math
from dataclasses import dataclass

import numpy as np

FAMILIES = ("line", "arc", "sinusoid", "lemniscate", "lane_change", "waypoints")


class PlanError(ValueError):
    """The reference violates an assumption of the controller; the message says where."""


@dataclass(frozen=True)
class RefSample:
    """The reference at one instant (SI units, radians)."""

    t: float
    x: float
    y: float
    th1: float
    v1: float
    w1: float
    v1_dot: float
    w1_dot: float
    th2: float
    w2: float
    z: tuple  # z_d (20)
    z_dot: tuple
    rho: float
    rho_dot: float
    rho_ddot: float
    phi: float
    phi_dot: float
    phi_ddot: float


def reference_sample(t, x, y, th1, v1, w1, v1_dot, w1_dot, th2, w2, origin) -> RefSample:
    """The full reference from the leader's desired pose, speed, yaw rate and their rates and the
    follower's heading and yaw rate: what /dmr/reference carries. z_d (20), its rate from (27),
    and the polar coordinates about `origin` with two derivatives."""
    d = th1 - th2
    z = (v1 * math.cos(d), w1)
    z_dot = (v1_dot * math.cos(d) - v1 * (w1 - w2) * math.sin(d), w1_dot)
    c, s = math.cos(th1), math.sin(th1)
    dx, dy = v1 * c, v1 * s
    ddx, ddy = v1_dot * c - v1 * w1 * s, v1_dot * s + v1 * w1 * c
    ex, ey = x - origin[0], y - origin[1]
    rho = math.hypot(ex, ey)
    rho_dot = (ex * dx + ey * dy) / rho
    rho_ddot = (dx * dx + dy * dy + ex * ddx + ey * ddy - rho_dot**2) / rho
    phi = math.atan2(ey, ex)
    phi_dot = (ex * dy - ey * dx) / rho**2
    phi_ddot = (ex * ddy - ey * ddx) / rho**2 - 2 * rho_dot * phi_dot / rho
    return RefSample(t, x, y, th1, v1, w1, v1_dot, w1_dot, th2, w2, z, z_dot, rho, rho_dot, rho_ddot, phi, phi_dot, phi_ddot)


def follower_yaw_rate(v1, w1, th1, th2, h1: float, h2: float):
    """w2 by the hitch kinematics (3): (v1 sin(th1 - th2) - h1 w1 cos(th1 - th2)) / h2 (numbers or arrays)."""
    d = th1 - th2
    xp = np if isinstance(d, np.ndarray) else math  # math on floats: the plan's integration calls it 16,000 times
    return (v1 * xp.sin(d) - h1 * w1 * xp.cos(d)) / h2


def carried(ref: RefSample, dt: float, h1: float, h2: float, origin) -> RefSample:
    """The reference dt s after `ref` (dt may be negative), from the sample alone: the leader a
    unicycle whose v1, w1 change at the sample's v1_dot, w1_dot, the follower's heading by (3),
    one RK4 step of (x_d1, y_d1, th_d1, th_d2). What it leaves out is the path's jerk over dt.

    Why: in real time the planner's timer and the mocap run at the same rate in an arbitrary
    phase, so the newest reference at a pose is up to a period older than it; the law would track
    a reference that lags the plan by that much (5 mm along the path at 0.15 m/s and 33 ms)."""
    if dt == 0.0:
        return ref

    def rates(tau, th1, th2):
        v, w = ref.v1 + ref.v1_dot * tau, ref.w1 + ref.w1_dot * tau
        return np.array((v * math.cos(th1), v * math.sin(th1), w, follower_yaw_rate(v, w, th1, th2, h1, h2)))

    s = np.array((ref.x, ref.y, ref.th1, ref.th2))
    k1 = rates(0.0, s[2], s[3])
    k2 = rates(0.5 * dt, *(s + 0.5 * dt * k1)[2:])
    k3 = rates(0.5 * dt, *(s + 0.5 * dt * k2)[2:])
    k4 = rates(dt, *(s + dt * k3)[2:])
    x, y, th1, th2 = s + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    v1, w1 = ref.v1 + ref.v1_dot * dt, ref.w1 + ref.w1_dot * dt
    w2 = float(follower_yaw_rate(v1, w1, th1, th2, h1, h2))
    return reference_sample(ref.t + dt, float(x), float(y), float(th1), v1, w1, ref.v1_dot, ref.w1_dot, float(th2), w2, origin)


class Hermite:
    """The cubic Hermite interpolant of the values y and slopes dy at the knots t (increasing),
    extrapolating with the end pieces: scipy's CubicHermiteSpline (a test holds the two equal)
    without scipy.interpolate's import, 0.4-0.6 s of CPU in every planner start (a waypoint plan
    still takes scipy's CubicSpline); a float path for the one sample per period."""

    def __init__(self, t, y, dy):
        self.t, self.y, self.dy = (np.asarray(a, dtype=float) for a in (t, y, dy))
        self._knots, self._y, self._dy = self.t.tolist(), self.y.tolist(), self.dy.tolist()

    def __call__(self, x):
        if np.ndim(x) == 0:
            k = min(max(bisect.bisect_right(self._knots, float(x)) - 1, 0), len(self._knots) - 2)
            t0, h = self._knots[k], self._knots[k + 1] - self._knots[k]
            return self._piece(float(x) - t0, h, self._y[k], self._y[k + 1], self._dy[k], self._dy[k + 1])
        x = np.asarray(x, dtype=float)
        k = np.clip(np.searchsorted(self.t, x, side="right") - 1, 0, len(self.t) - 2)
        h = self.t[k + 1] - self.t[k]
        return self._piece(x - self.t[k], h, self.y[k], self.y[k + 1], self.dy[k], self.dy[k + 1])

    @staticmethod
    def _piece(d, h, y0, y1, m0, m1):
        """The cubic through (0, y0) and (h, y1) with slopes m0, m1, at d (numbers or arrays)."""
        slope = (y1 - y0) / h
        c2 = (3 * slope - 2 * m0 - m1) / h
        c3 = (m0 + m1 - 2 * slope) / (h * h)
        return y0 + d * (m0 + d * (c2 + d * c3))


class Trajectory:
    """Base: subclasses define `_path(t)` -> (x, y, x', y', x'', y'', x''', y''') for arrays t."""

    def __init__(self, duration: float, h1: float = 0.05, h2: float = 0.05, polar_origin=(-1.0, 0.0), grid_dt: float = 0.01):
        if not duration > 0:
            raise ValueError(f"duration must be > 0, got {duration!r}")
        if not (h2 > 0 and h1 >= 0):
            raise ValueError(f"need h2 > 0 and h1 >= 0, got h1={h1!r}, h2={h2!r}")
        self.duration = float(duration)
        self.h1, self.h2 = float(h1), float(h2)
        self.origin = (float(polar_origin[0]), float(polar_origin[1]))
        self._grid = np.linspace(0.0, self.duration, max(2, math.ceil(self.duration / grid_dt) + 1))
        self._integrate_follower()

    # -------------------------------------------------------------- leader
    def _path(self, t):
        raise NotImplementedError

    def leader(self, t):
        """Arrays (x, y, th1, v1, w1, v1_dot, w1_dot) at times t."""
        x, y, dx, dy, ddx, ddy, dddx, dddy = self._path(np.asarray(t, dtype=float))
        v = np.hypot(dx, dy)
        v_safe = np.where(v > 1e-9, v, 1e-9)
        th = np.arctan2(dy, dx)
        cross = dx * ddy - dy * ddx
        w = cross / v_safe**2
        v_dot = (dx * ddx + dy * ddy) / v_safe
        w_dot = (dx * dddy - dy * dddx) / v_safe**2 - 2 * cross * (dx * ddx + dy * ddy) / v_safe**4
        return x, y, th, v, w, v_dot, w_dot

    # -------------------------------------------------------------- follower, by (3)
    def _w2(self, th1, th2, v, w):
        return follower_yaw_rate(v, w, th1, th2, self.h1, self.h2)

    def _integrate_follower(self):
        t = self._grid
        _, _, th1, v, w, _, _ = self.leader(t)
        mid = self.leader(0.5 * (t[1:] + t[:-1]))
        # the loop on Python floats (lists), numpy's scalars cost several times more per operation
        tl, th1l, vl, wl = t.tolist(), th1.tolist(), v.tolist(), w.tolist()
        mid_th1, mid_v, mid_w = mid[2].tolist(), mid[3].tolist(), mid[4].tolist()
        th2l = [th1l[0]]  # the plan starts aligned
        for k in range(len(tl) - 1):  # RK4 with the path evaluated exactly at the stage times
            h = tl[k + 1] - tl[k]
            a = th2l[k]
            k1 = self._w2(th1l[k], a, vl[k], wl[k])
            k2 = self._w2(mid_th1[k], a + 0.5 * h * k1, mid_v[k], mid_w[k])
            k3 = self._w2(mid_th1[k], a + 0.5 * h * k2, mid_v[k], mid_w[k])
            k4 = self._w2(th1l[k + 1], a + h * k3, vl[k + 1], wl[k + 1])
            th2l.append(a + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4))
        th2 = np.array(th2l)
        # th1 unwrapped on the grid so that th1 - th2 is continuous
        th1u = np.unwrap(th1)
        th2 += th1u[0] - th1[0]
        self._th2 = Hermite(t, th2, self._w2(th1u, th2, v, w))

    # -------------------------------------------------------------- samples
    def sample(self, t: float) -> RefSample:
        t = min(max(float(t), 0.0), self.duration)
        x, y, th1, v, w, v_dot, w_dot = (float(a[0]) for a in self.leader(np.array([t])))
        th2 = float(self._th2(t))
        return reference_sample(t, x, y, th1, v, w, v_dot, w_dot, th2, float(self._w2(th1, th2, v, w)), self.origin)

    def follower_heading(self, t):
        return self._th2(np.clip(t, 0.0, self.duration))

    # -------------------------------------------------------------- assumptions
    def check_plan(self, jackknife_margin: float = 0.35, tangential_margin: float = 0.2, rho_min: float = 0.1, v_min: float = 0.01):
        """Refuse a plan that breaks Assumption 1, Assumption 2 or forward motion (PlanError)."""
        t = self._grid
        x, y, th1, v, _, _, _ = self.leader(t)
        hitch = np.abs((th1 - self._th2(t) + np.pi) % (2 * np.pi) - np.pi)
        k = int(np.argmax(hitch))
        if hitch[k] > math.pi / 2 - jackknife_margin:
            raise PlanError(
                f"Assumption 1 (no jack-knife) violated at t = {t[k]:.2f} s: |th1 - th2| = {hitch[k]:.3f} rad "
                f"exceeds pi/2 - {jackknife_margin} = {math.pi / 2 - jackknife_margin:.3f} rad"
            )
        k = int(np.argmin(v))
        if v[k] < v_min:
            raise PlanError(f"forward-motion assumption violated at t = {t[k]:.2f} s: v1 = {v[k]:.4f} m/s < {v_min} m/s")
        rho = np.hypot(x - self.origin[0], y - self.origin[1])
        k = int(np.argmin(rho))
        if rho[k] < rho_min:
            raise PlanError(
                f"Assumption 2 violated at t = {t[k]:.2f} s: the leader passes {rho[k]:.3f} m from the polar "
                f"origin {self.origin} (minimum {rho_min} m); move polar_origin"
            )
        phi = np.arctan2(y - self.origin[1], x - self.origin[0])
        radial = np.abs(np.cos(phi - th1))
        k = int(np.argmin(radial))
        if radial[k] < tangential_margin:
            raise PlanError(
                f"Assumption 2 violated at t = {t[k]:.2f} s: |cos(phi1 - th1)| = {radial[k]:.3f} < "
                f"{tangential_margin} (the leader moves tangentially around the polar origin {self.origin}); "
                f"move polar_origin or shorten the plan"
            )
        return {
            "max_hitch_angle": float(hitch.max()),
            "min_speed": float(v.min()),
            "min_rho": float(rho.min()),
            "min_radial_cos": float(radial.min()),
        }


class Line(Trajectory):
    def __init__(self, duration, speed=0.2, heading=0.0, start=(0.0, 0.0), **kw):
        self.speed, self.heading, self.start = float(speed), float(heading), tuple(map(float, start))
        super().__init__(duration, **kw)

    def _path(self, t):
        c, s = math.cos(self.heading), math.sin(self.heading)
        zero = np.zeros_like(t)
        return (
            self.start[0] + self.speed * c * t,
            self.start[1] + self.speed * s * t,
            zero + self.speed * c,
            zero + self.speed * s,
            zero,
            zero,
            zero,
            zero,
        )


class Arc(Trajectory):
    """Circle of `radius` about `center`, run at `speed` from angle `start_angle` (counter-clockwise
    when `turn` = 1, clockwise when -1)."""

    def __init__(self, duration, radius=1.0, speed=0.2, center=(0.0, 1.0), start_angle=-math.pi / 2, turn=1, **kw):
        self.radius, self.speed, self.center = float(radius), float(speed), tuple(map(float, center))
        self.start_angle, self.turn = float(start_angle), 1.0 if turn >= 0 else -1.0
        super().__init__(duration, **kw)

    def _path(self, t):
        R, om = self.radius, self.turn * self.speed / self.radius
        a = self.start_angle + om * t
        c, s = np.cos(a), np.sin(a)
        return (
            self.center[0] + R * c,
            self.center[1] + R * s,
            -R * om * s,
            R * om * c,
            -R * om**2 * c,
            -R * om**2 * s,
            R * om**3 * s,
            -R * om**3 * c,
        )


class Sinusoid(Trajectory):
    """x = x0 + speed t, y = y0 + amplitude sin(2 pi frequency t)."""

    def __init__(self, duration, speed=0.15, amplitude=0.3, frequency=0.05, start=(0.0, 0.0), **kw):
        self.speed, self.amplitude, self.frequency = float(speed), float(amplitude), float(frequency)
        self.start = tuple(map(float, start))
        super().__init__(duration, **kw)

    def _path(self, t):
        om = 2 * math.pi * self.frequency
        A = self.amplitude
        zero = np.zeros_like(t)
        return (
            self.start[0] + self.speed * t,
            self.start[1] + A * np.sin(om * t),
            zero + self.speed,
            A * om * np.cos(om * t),
            zero,
            -A * om**2 * np.sin(om * t),
            zero,
            -A * om**3 * np.cos(om * t),
        )


class Lemniscate(Trajectory):
    """Figure eight of Gerono: x = x0 + a sin(W t), y = y0 + (a / 2) sin(2 W t)."""

    def __init__(self, duration, size=1.0, period=60.0, start=(0.0, 0.0), **kw):
        self.size, self.omega, self.start = float(size), 2 * math.pi / float(period), tuple(map(float, start))
        super().__init__(duration, **kw)

    def _path(self, t):
        a, W = self.size, self.omega
        s1, c1, s2, c2 = np.sin(W * t), np.cos(W * t), np.sin(2 * W * t), np.cos(2 * W * t)
        return (
            self.start[0] + a * s1,
            self.start[1] + a / 2 * s2,
            a * W * c1,
            a * W * c2,
            -a * W**2 * s1,
            -2 * a * W**2 * s2,
            -a * W**3 * c1,
            -4 * a * W**3 * c2,
        )


class LaneChange(Trajectory):
    """Straight at `speed` along x, moving sideways by `offset` around t = `time` over ~`width` s (tanh)."""

    def __init__(self, duration, speed=0.15, offset=0.4, time=10.0, width=2.5, start=(0.0, 0.0), **kw):
        self.speed, self.offset, self.time, self.width = float(speed), float(offset), float(time), float(width)
        self.start = tuple(map(float, start))
        super().__init__(duration, **kw)

    def _path(self, t):
        u = np.tanh((t - self.time) / self.width)
        k = self.offset / 2
        w = self.width
        sech2 = 1 - u * u
        dy = k * sech2 / w
        ddy = -2 * k * u * sech2 / w**2
        dddy = k * sech2 * (4 * u * u - 2 * sech2) / w**3
        zero = np.zeros_like(t)
        return (self.start[0] + self.speed * t, self.start[1] + k * (1 + u), zero + self.speed, dy, zero, ddy, zero, dddy)


class Waypoints(Trajectory):
    """Leader waypoints [[t, x, y], ...] through a C2 cubic spline (zero acceleration at the ends)."""

    def __init__(self, duration, points, **kw):
        pts = np.asarray(points, dtype=float)
        if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) < 3:
            raise ValueError("waypoints 'points' must be a list of at least 3 [t, x, y] rows")
        if np.any(np.diff(pts[:, 0]) <= 0):
            raise ValueError("waypoints 'points' must have strictly increasing times")
        if pts[0, 0] > 0 or pts[-1, 0] < duration:
            raise ValueError(f"waypoints must cover [0, duration] = [0, {duration}] s; they cover [{pts[0, 0]}, {pts[-1, 0]}] s")
        from scipy.interpolate import CubicSpline

        self._sx = CubicSpline(pts[:, 0], pts[:, 1], bc_type="natural")
        self._sy = CubicSpline(pts[:, 0], pts[:, 2], bc_type="natural")
        super().__init__(duration, **kw)

    def _path(self, t):
        return (self._sx(t), self._sy(t), self._sx(t, 1), self._sy(t, 1), self._sx(t, 2), self._sy(t, 2), self._sx(t, 3), self._sy(t, 3))


_CLASSES = {"line": Line, "arc": Arc, "sinusoid": Sinusoid, "lemniscate": Lemniscate, "lane_change": LaneChange, "waypoints": Waypoints}


def make_trajectory(spec: dict, duration: float, h1: float, h2: float) -> Trajectory:
    """Build from a scenario's `trajectory` mapping: {type, polar_origin, <family parameters>}.
    Memoised by its arguments: a plan is a function of them alone and nothing changes it once
    built, and a sweep or `./dmr bench paper` runs the same few plans hundreds of times (the
    follower's integration was a tenth of a 60 s closed loop's time)."""
    key = json.dumps(spec, sort_keys=True, default=lambda value: np.asarray(value).tolist())  # numpy numbers and arrays too
    return _planned(key, float(duration), float(h1), float(h2))


@functools.lru_cache(maxsize=16)
def _planned(spec_json: str, duration: float, h1: float, h2: float) -> Trajectory:
    spec = json.loads(spec_json)
    kind = spec.pop("type", None)
    if kind not in _CLASSES:
        raise ValueError(f"trajectory.type must be one of {', '.join(FAMILIES)}, got {kind!r}")
    origin = spec.pop("polar_origin", (-1.0, 0.0))
    cls = _CLASSES[kind]
    allowed = [p for p in inspect.signature(cls.__init__).parameters if p not in ("self", "duration", "kw")]
    unknown = sorted(set(spec) - set(allowed))
    if unknown:
        raise ValueError(f"unknown trajectory key(s) for type {kind}: {', '.join(unknown)}; known: {', '.join(allowed)}")
    try:
        return cls(duration, h1=h1, h2=h2, polar_origin=origin, **spec)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"trajectory ({kind}): {exc}") from exc
