"""`./dmr tune`: the procedure behind the default SMC gains (the paper used a genetic algorithm).

scipy's differential evolution over (lambda1, kappa1, lambda3, kappa2, gamma) of the default
`robust` controller, minimising the mean over the three shipped trials, each on the paper's
idealised plant and on a robot unlike its model (Coulomb friction, a deadband, 50 ms delay, a
heavier follower: gains tuned on the idealised plant alone turn out fragile), of the
steady-state position error e_rms x + y plus a small penalty on control effort, on the library
closed loop with the particle filter, the paper's noise, 10 Hz and +-5 V. A diverging candidate
(jack-knife) scores a large cost. It prints the
best gains; the defaults in dmr_controller/smc.py are the rounded result of
`./dmr tune --generations 6 --popsize 5`.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np
from scipy.optimize import differential_evolution

from .closed_loop import simulate
from .cluster import dask_client, ordered_map
from .scenario import LINKED_ROBOT, PAPER_TRIALS, REALISTIC_ROBOT, load_scenario

BOUNDS = [(0.5, 5.0), (0.5, 6.0), (1.0, 10.0), (1.0, 8.0), (2.0, 60.0)]  # lambda1, kappa1, lambda3, kappa2, gamma


def cost(x, controller="robust", duration=30.0):
    l1, k1, l3, k2, gamma = x
    params = {"lambdas": (l1, 0.2, l3, 0.2), "kappa": (k1, k2), "gamma": gamma}
    total, n = 0.0, 0
    for name in PAPER_TRIALS:
        for plant in ({}, REALISTIC_ROBOT, LINKED_ROBOT):  # the last: the real-time graph's latency too
            scenario = load_scenario(name).with_(controller=controller, controller_params=params, duration=duration, plant=plant)
            try:
                m = simulate(scenario).metrics
            except ValueError:  # JackknifeError: the candidate folded the robots up
                return 10.0
            e = m["e_rms_steady"]
            total += e["x"] + e["y"] + 0.002 * (m["voltage_std"]["right"] + m["voltage_std"]["left"])
            n += 1
    return total / n


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="dmr tune", description=__doc__)
    parser.add_argument("--generations", type=int, default=8)
    parser.add_argument("--popsize", type=int, default=6)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--workers", type=int, help="local cluster: worker processes (default: one per core)")
    parser.add_argument("--scheduler", metavar="ADDRESS", help="a running Dask scheduler (tcp://HOST:8786); default: a local cluster")
    args = parser.parse_args(argv)
    with dask_client(args.scheduler, args.workers) as client:
        result = differential_evolution(
            cost,
            BOUNDS,
            maxiter=args.generations,
            popsize=args.popsize,
            seed=args.seed,
            workers=ordered_map(client),  # each generation's candidates, spread over the cluster
            updating="deferred",
            polish=False,
            disp=True,
        )
    names = ("lambda1", "kappa1", "lambda3", "kappa2", "gamma")
    print("best:", ", ".join(f"{n} = {v:.3g}" for n, v in zip(names, result.x)), f"cost {result.fun * 100:.3f} cm")
    from dmr_controller.smc import PRESETS

    d = PRESETS["smc"]
    x = np.array([d.lambdas[0], d.kappa[0], d.lambdas[2], d.kappa[1], d.gamma])
    print("defaults:", ", ".join(f"{n} = {v:.3g}" for n, v in zip(names, x)), f"cost {cost(x) * 100:.3f} cm")
    return 0


if __name__ == "__main__":
    sys.exit(main())
