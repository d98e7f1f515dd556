"""Speed of the controllers and of the closed-loop simulation: `./dmr bench controller`.

Prints the time per control step of each controller, and the library-level closed loop's speed
as a multiple of real time for a 60 s scenario with ideal velocities.
"""

import sys
import time
import timeit

from dmr_bringup.closed_loop import simulate
from dmr_bringup.scenario import load_scenario
from dmr_controller import make_controller
from dmr_controller.base import Observation
from dmr_controller.trajectory import Sinusoid
from dmr_dynamics.model import DMRModel, warm


def main(argv=None):
    model = DMRModel()
    traj = Sinusoid(60, polar_origin=(-2.0, 0.0))
    ref = traj.sample(5.0)
    obs = Observation((ref.x + 0.01, ref.y - 0.01, ref.th1 + 0.02), (ref.x - 0.1, ref.y, ref.th2))
    for name in ("robust", "smc", "pid", "lyapunov"):
        ctrl = make_controller(name, model, traj.origin)
        per = min(timeit.repeat(lambda ctrl=ctrl: ctrl.step(obs, (0.15, 0.05), ref, 0.1), number=500, repeat=5)) / 500
        print(f"controller {name:9s} {per * 1e6:8.1f} us/step")
    scenario = load_scenario("trial1_sinusoid").with_(duration=60.0, estimator="ideal")
    warm()  # the plant's compiled sub-steps loaded before the clock starts
    for substep in (0.005, 0.01):
        start = time.perf_counter()
        simulate(scenario, plant_substep=substep)
        wall = time.perf_counter() - start
        print(
            f"closed loop, 60 s, ideal velocities, plant sub-step {substep * 1e3:.0f} ms: {wall:.2f} s wall, {60.0 / wall:.0f}x real time"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
