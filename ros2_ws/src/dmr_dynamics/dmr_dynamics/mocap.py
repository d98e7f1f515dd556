"""The motion-capture system as the robots' sensor: what it reports of the true state.

Both poses with Gaussian noise on x, y (std `position`, m) and heading (std `heading`, rad),
and the leader's velocity (v1, w1) with the paper's measurement noise delta_k (std `velocity`,
m/s, and `yaw_rate`, rad/s; Section V-A). One draw of eight standard normals per measurement,
in a fixed order, so the library loop (dmr_bringup.closed_loop) and the graph (vicon_sim) make
the same measurements of the same truth with the same seed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .model import wrap_angle


@dataclass(frozen=True)
class MocapNoise:
    position: float = 0.0  # m, std on each measured x, y
    heading: float = 0.0  # rad, std on each measured heading
    velocity: float = 0.1  # m/s, std on the measured v1
    yaw_rate: float = 0.3  # rad/s, std on the measured w1


class Mocap:
    def __init__(self, noise: MocapNoise, seed: int):
        self.noise = noise
        self.rng = np.random.default_rng(seed)
        n = noise
        self._scale = np.array([n.position, n.position, n.heading] * 2 + [n.velocity, n.yaw_rate])

    def measure(self, leader, follower, velocity):
        """(leader pose, follower pose, (v1, w1)) as measured, from the true (x, y, heading) of
        each robot and the true (v1, w1); headings wrapped to [-pi, pi)."""
        d = (self.rng.standard_normal(8) * self._scale).tolist()
        measured_leader = (leader[0] + d[0], leader[1] + d[1], wrap_angle(leader[2] + d[2]))
        measured_follower = (follower[0] + d[3], follower[1] + d[4], wrap_angle(follower[2] + d[5]))
        return measured_leader, measured_follower, (velocity[0] + d[6], velocity[1] + d[7])
