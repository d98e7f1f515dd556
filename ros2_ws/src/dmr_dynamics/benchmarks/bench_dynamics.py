"""Speed of the reduced dynamics (9): `./dmr bench dynamics`.

Prints microseconds per scalar zdot call, batch throughput at N = 200 and 10,000, and the ratio
against the baseline: the straightforward matrix form (4x4 numpy M, V, J, J_dot; J^T M J
products; a 2x2 solve), run in the same process on the same states. Then the plant's control
period (a realistic robot, 10 sub-steps of 10 ms) with numba's kernel (the library's default)
against the plain floats dmr_sim uses, alternated in the same process.
"""

import sys
import time
import timeit

import numpy as np

from dmr_dynamics.model import DMRModel, warm
from dmr_dynamics.plant import Plant, PlantEffects


def baseline_zdot(model, q, z, tau):
    """Reference: z_dot = M_bar^-1 (-V_bar z + B_bar tau) with M_bar = J^T M J etc."""
    J = model.J(q)
    q_dot = J @ z
    M = model.M(q)
    M_bar = J.T @ M @ J
    V_bar = J.T @ (M @ model.J_dot(q, q_dot) + model.V(q, q_dot) @ J)
    return np.linalg.solve(M_bar, -V_bar @ z + model.B_bar(q) @ tau)


def per_call_us(fn, repeat=5, number=2000):
    return min(timeit.repeat(fn, repeat=repeat, number=number)) / number * 1e6


def main(argv=None):
    model = DMRModel()
    rng = np.random.default_rng(0)
    q = np.array([0.1, -0.2, 0.3, 0.7])
    z = np.array([0.3, 0.4])
    tau = np.array([0.02, 0.01])
    assert np.allclose(model.zdot(q, z, tau), baseline_zdot(model, q, z, tau), rtol=1e-9)
    fast = per_call_us(lambda: model.zdot(q, z, tau))
    base = per_call_us(lambda: baseline_zdot(model, q, z, tau), number=500)
    print(f"zdot scalar:        {fast:8.2f} us/call")
    print(f"baseline (matrix):  {base:8.2f} us/call")
    print(f"speed-up:           {base / fast:8.1f} x")
    for n in (200, 10_000):
        th2 = rng.uniform(-np.pi, np.pi, n)
        qs = np.column_stack([rng.normal(size=n), rng.normal(size=n), th2, th2 + rng.uniform(-1, 1, n)])
        zs = rng.normal(scale=0.3, size=(n, 2))
        taus = rng.normal(scale=0.02, size=(n, 2))
        batch = per_call_us(lambda qs=qs, zs=zs, taus=taus: model.zdot_batch(qs, zs, taus), number=200 if n < 1000 else 20)
        loop = per_call_us(
            lambda qs=qs, zs=zs, taus=taus: [model.zdot(a, b, c) for a, b, c in zip(qs, zs, taus)], repeat=3, number=2 if n < 1000 else 1
        )
        print(f"zdot batch N={n:>6}: {batch:8.1f} us/batch  ({n / batch:6.1f} states/us, {loop / batch:5.1f} x a loop of scalar calls)")
    warm()
    effects = PlantEffects(coulomb_friction=0.006, motor_deadband=0.5, actuation_delay=0.05)
    best = {False: float("inf"), True: float("inf")}
    for _ in range(3):
        for compiled in best:
            plant, volts = Plant(effects=effects, z0=(0.1, 0.0), substep=0.01, compiled=compiled), rng.uniform(0.5, 3.0, (300, 2))
            start = time.perf_counter()
            for v in volts:
                plant.step(0.1, v)
            best[compiled] = min(best[compiled], (time.perf_counter() - start) / len(volts) * 1e6)
    print(f"plant, one 0.1 s period: {best[True]:8.1f} us compiled, {best[False]:.1f} us on floats ({best[False] / best[True]:.1f} x)")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
