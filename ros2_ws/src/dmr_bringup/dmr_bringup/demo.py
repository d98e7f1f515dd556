"""Library-level demo: the true plant driven open loop by a fixed voltage profile.

Stands in for `./dmr launch sim` until the node graph exists; prints the leader's path.
"""

from __future__ import annotations

import argparse
import math

from dmr_dynamics.model import DMRParams
from dmr_dynamics.plant import Plant


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="dmr launch sim", description=__doc__)
    parser.add_argument("--duration", type=float, default=10.0, help="simulated seconds (default 10)")
    args, _ = parser.parse_known_args(argv)
    plant = Plant(DMRParams())
    dt = 0.1  # the paper's 10 Hz command rate
    print(f"{'t [s]':>6} {'x1 [m]':>8} {'y1 [m]':>8} {'th1 [rad]':>9} {'th1-th2':>8} {'v1 [m/s]':>8}")
    for k in range(round(args.duration / dt)):
        t = k * dt
        plant.step(dt, (3.0 + 1.0 * math.sin(0.5 * t), 3.0 - 1.0 * math.sin(0.5 * t)))
        if k % 10 == 9:
            x1, y1, th1 = plant.model.leader_pose(plant.q)
            v1, _ = plant.model.leader_velocity(plant.q, plant.z)
            print(f"{plant.t:6.1f} {x1:8.3f} {y1:8.3f} {th1:9.3f} {plant.q[3] - plant.q[2]:8.3f} {v1:8.3f}")
    return 0
