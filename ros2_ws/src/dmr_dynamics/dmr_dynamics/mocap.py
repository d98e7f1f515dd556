"""The motion-capture system as the robots' sensor: what it reports of the true state.

Both poses with Gaussian noise on x, y (std `position`, m) and heading (std `heading`, rad),
and the leader's velocity (v1, w1) with the paper's measurement noise delta_k (std `velocity`,
m/s, and `yaw_rate`, rad/s; Section V-A). One draw of eight standard normals per measurement,
in a fixed order, so the library loop (dmr_bringup.closed_loop) and the graph (vicon_sim) make
the same measurements of the same truth with the same seed.

Faults of the mocap (scenario `faults:`, MOCAP_FAULTS), applied after the noise so that a run
with faults keeps the noise of the same run without them; their own randomness (latency jitter)
has its own stream. A body the mocap does not report this frame is None:

* `occlusion` {body}: the body's pose (and, for the leader, its twist) is not reported.
* `outlier` {body, offset, direction, flip_heading, frames}: `frames` frames from `at` report the
  body `offset` m away (at `direction` rad from its heading), its heading flipped by pi if asked:
  a marker swap.
* `freeze` {body}: the body's last reported pose is reported again, with each new stamp.
* `latency` {delay, jitter}: what is reported is the truth of `delay` s (+ |N(0, jitter)|) ago.
* `rate_drop` {keep_every}: only every n-th frame is reported; none of the others.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from .faults import Fault
from .model import wrap_angle

BODIES = ("leader", "follower", "both")


@dataclass(frozen=True)
class _OnBody(Fault):
    body: str = "leader"  # leader | follower | both

    def __post_init__(self):
        super().__post_init__()
        self._choice("body", BODIES)


@dataclass(frozen=True)
class Occlusion(_OnBody):
    TYPE = "occlusion"


@dataclass(frozen=True)
class Freeze(_OnBody):
    TYPE = "freeze"


@dataclass(frozen=True)
class Outlier(_OnBody):
    offset: float = 0.3  # m
    direction: float = 0.0  # rad, from the body's heading
    flip_heading: bool = True
    frames: int = 1
    TYPE = "outlier"

    def __post_init__(self):
        super().__post_init__()
        if not (isinstance(self.frames, int) and self.frames >= 1):
            raise ValueError(f"fault 'outlier': 'frames' must be an integer >= 1, got {self.frames!r}")


@dataclass(frozen=True)
class Latency(Fault):
    delay: float = 0.1  # s
    jitter: float = 0.0  # s, std of a half-normal extra delay
    TYPE = "latency"


@dataclass(frozen=True)
class RateDrop(Fault):
    keep_every: int = 2
    TYPE = "rate_drop"

    def __post_init__(self):
        super().__post_init__()
        if not (isinstance(self.keep_every, int) and self.keep_every >= 2):
            raise ValueError(f"fault 'rate_drop': 'keep_every' must be an integer >= 2, got {self.keep_every!r}")


MOCAP_FAULTS = {c.TYPE: c for c in (Occlusion, Outlier, Freeze, Latency, RateDrop)}


def _bodies(body: str) -> tuple:
    return (0, 1) if body == "both" else ((0,) if body == "leader" else (1,))


@dataclass(frozen=True)
class MocapNoise:
    position: float = 0.0  # m, std on each measured x, y
    heading: float = 0.0  # rad, std on each measured heading
    velocity: float = 0.1  # m/s, std on the measured v1
    yaw_rate: float = 0.3  # rad/s, std on the measured w1


class Mocap:
    def __init__(self, noise: MocapNoise, seed: int, faults=()):
        self.noise = noise
        self.rng = np.random.default_rng(seed)
        self.faults = tuple(faults)
        self._fault_rng = np.random.default_rng([seed, 1])  # its own stream: faults never shift the noise
        n = noise
        self._scale = np.array([n.position, n.position, n.heading] * 2 + [n.velocity, n.yaw_rate])
        self._history = deque()  # (t, leader, follower, velocity) of the truth, for latency
        self._reported = [None, None, None]  # last reported leader, follower, velocity (freeze)
        self._frames = {}  # fault -> frames seen since it started (outlier, rate_drop)

    def measure(self, leader, follower, velocity, t: float = 0.0):
        """(leader pose, follower pose, (v1, w1)) as measured at time t, from the true (x, y,
        heading) of each robot and the true (v1, w1); headings wrapped to [-pi, pi). With faults,
        a body not reported this frame is None (its velocity too, for the leader)."""
        d = (self.rng.standard_normal(8) * self._scale).tolist()
        if self.faults:
            leader, follower, velocity = self._delayed(t, leader, follower, velocity)
        out = [
            (leader[0] + d[0], leader[1] + d[1], wrap_angle(leader[2] + d[2])),
            (follower[0] + d[3], follower[1] + d[4], wrap_angle(follower[2] + d[5])),
            (velocity[0] + d[6], velocity[1] + d[7]),
        ]
        if self.faults:
            out = self._apply(t, out)
        return tuple(out)

    def _delayed(self, t, leader, follower, velocity):
        """The truth as of `delay` ago while a latency fault is on (the newest sample that old)."""
        self._history.append((t, leader, follower, velocity))
        horizon = max((f.delay + 6 * f.jitter for f in self.faults if isinstance(f, Latency)), default=0.0)
        while len(self._history) > 1 and self._history[1][0] <= t - horizon:
            self._history.popleft()
        for f in self.faults:
            if isinstance(f, Latency) and f.active(t):
                late = f.delay + abs(f.jitter * self._fault_rng.standard_normal())
                older = [h for h in self._history if h[0] <= t - late + 1e-9]
                return (older[-1] if older else self._history[0])[1:]
        return leader, follower, velocity

    def _apply(self, t, out):
        for f in self.faults:
            if isinstance(f, Outlier):
                seen = self._frames.get(f, 0)
                if t >= f.at - 1e-9 and seen < f.frames:
                    self._frames[f] = seen + 1
                    for b in _bodies(f.body):
                        x, y, th = out[b]
                        heading = th + f.direction
                        out[b] = (
                            x + f.offset * math.cos(heading),
                            y + f.offset * math.sin(heading),
                            wrap_angle(th + math.pi * f.flip_heading),
                        )
            elif isinstance(f, Freeze) and f.active(t):
                for b in _bodies(f.body):
                    if self._reported[b] is not None:
                        out[b] = self._reported[b]
                        if b == 0:
                            out[2] = self._reported[2]
        for b in (0, 1, 2):  # what a frozen tracker repeats: the last pose it reported
            if out[b] is not None:
                self._reported[b] = out[b]
        for f in self.faults:
            if isinstance(f, Occlusion) and f.active(t):
                for b in _bodies(f.body):
                    out[b] = None
                    if b == 0:
                        out[2] = None
            elif isinstance(f, RateDrop) and f.active(t):
                seen = self._frames.get(f, 0)
                self._frames[f] = seen + 1
                if seen % f.keep_every:
                    out = [None, None, None]
        return out
