"""Speed of the particle filter: `./dmr bench estimator`; its accuracy and the honesty of its
covariance (coverage of the 95 % ellipse, NEES) per trial and plant: `./dmr bench estimator
--accuracy ['{PFConfig field: value, ...}' | levers] [SEEDS]` (levers: MODEL_MISMATCH_LEVERS); what it
is worth in the closed loop, against ideal and raw measured velocities: `./dmr bench estimator
--closed-loop [SEEDS]`.

Prints the time per filter step at 200, 1,000 and 10,000 particles, with numba's kernels (the
default) and with the numpy reference, and the ratio against the baseline kept
here: Algorithm 1 written directly, one particle at a time (scalar model, RK4 per particle,
weights, systematic resampling), run in the same process on the same inputs. Then the
library's closed loop with the filter (trial 1, 60 s) as a multiple of real time, with the
filter's kernels and with its numpy reference, alternated.
"""

import math
import sys
import time

import numpy as np

from dmr_dynamics.model import DMRModel, DMRParams
from dmr_dynamics.plant import Plant
from dmr_estimator.particle_filter import MODEL_MISMATCH_LEVERS, ParticleFilter, PFConfig, systematic_indices


def loop_step(model, p, particles, pose, voltage, measured, dt, rng, cfg):
    """Baseline: one step of Algorithm 1 with a Python loop over the particles."""
    new, logw = [], []
    for v, w in particles:
        th1, th2 = pose[2], pose[3]
        q = np.array([0.0, 0.0, th2, th1])
        z = np.array([v * math.cos(th1 - th2), w])
        h = dt / cfg.substeps
        for _ in range(cfg.substeps):

            def f(q_, z_):
                v1, w1 = model.leader_velocity(q_, z_)
                tau = [p.motor_gain * voltage[i] - p.motor_damping * (v1 + s * p.b * w1) / p.r for i, s in ((0, 1), (1, -1))]
                return model.qdot(q_, z_), np.asarray(model.zdot(q_, z_, tau))

            k1 = f(q, z)
            k2 = f(q + 0.5 * h * k1[0], z + 0.5 * h * k1[1])
            k3 = f(q + 0.5 * h * k2[0], z + 0.5 * h * k2[1])
            k4 = f(q + h * k3[0], z + h * k3[1])
            q = q + h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
            z = z + h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
        v1, w1 = model.leader_velocity(q, z)
        v1 += cfg.process_v * rng.standard_normal()
        w1 += cfg.process_w * rng.standard_normal()
        new.append((v1, w1))
        logw.append(-0.5 * (((measured[0] - v1) / cfg.sigma_v) ** 2 + ((measured[1] - w1) / cfg.sigma_w) ** 2))
    logw = np.array(logw)
    weights = np.exp(logw - logw.max())
    weights /= weights.sum()
    estimate = (sum(wi * s[0] for wi, s in zip(weights, new)), sum(wi * s[1] for wi, s in zip(weights, new)))
    idx = systematic_indices(weights, rng)
    return [new[i] for i in idx], estimate


def inputs(steps=22):
    plant = Plant(z0=(0.15, 0.1))
    rng = np.random.default_rng(0)
    out = []
    for k in range(steps):
        x1, y1, th1 = plant.model.leader_pose(plant.q)
        v, w = plant.model.leader_velocity(plant.q, plant.z)
        out.append((k * 0.1, (x1, y1, th1, plant.q[2]), (1.1, 1.0), (v + 0.1 * rng.normal(), w + 0.3 * rng.normal())))
        plant.step(0.1, (1.1, 1.0))
    return out


def main(argv=None):
    """`--accuracy [YAML [SEEDS]]`: the accuracy and honesty table instead (YAML: PFConfig overrides)."""
    argv = list(argv or [])
    if argv[:1] == ["--accuracy"]:
        import yaml

        overrides = argv[1] if len(argv) > 1 else "{}"
        seeds = int(argv[2]) if len(argv) > 2 else 3
        accuracy(MODEL_MISMATCH_LEVERS if overrides == "levers" else yaml.safe_load(overrides), seeds)
        return 0
    if argv[:1] == ["--closed-loop"]:
        closed_loop(int(argv[1]) if len(argv) > 1 else 3)
        return 0
    data = inputs()
    results = {}
    for n in (200, 1000, 10_000):
        for compiled in (False, True):  # the numpy reference first, then numba's kernel
            pf = ParticleFilter(DMRParams(), PFConfig(particles=n, compiled=compiled), seed=0)
            pf.update(*data[0][:2], (0.0, 0.0), data[0][3])
            pf.update(*data[1][:3], data[1][3])  # the first propagation loads (or compiles) the kernel
            start = time.perf_counter()
            for t, pose, volts, meas in data[2:]:
                pf.update(t, pose, volts, meas)
            results[n, compiled] = (time.perf_counter() - start) / (len(data) - 2)
        ratio = results[n, False] / results[n, True]
        print(
            f"particle filter, {n:>6} particles: {results[n, True] * 1e3:8.2f} ms/step "
            f"(numpy reference {results[n, False] * 1e3:.2f} ms, {ratio:.1f}x)"
        )
    model, p, cfg = DMRModel(), DMRParams(), PFConfig(particles=1000)
    rng = np.random.default_rng(0)
    particles = [(0.15 + 0.2 * rng.normal(), 0.1 + 0.6 * rng.normal()) for _ in range(1000)]
    start = time.perf_counter()
    steps = 3
    for _t, pose, volts, meas in data[1 : 1 + steps]:
        particles, _ = loop_step(model, p, particles, pose, volts, meas, 0.1, rng, cfg)
    loop = (time.perf_counter() - start) / steps
    print(f"baseline loop over particles, 1000: {loop * 1e3:8.2f} ms/step")
    print(f"speed-up at 1000 particles: {loop / results[1000, True]:.0f}x (numpy reference {loop / results[1000, False]:.0f}x)")
    closed_loop_speed()
    return 0


def closed_loop_speed(rounds=3):
    """The library's closed loop with the filter (trial 1, 60 s, 200 particles) with the filter's
    kernels and with its numpy reference, alternated `rounds` times (a drift of the host within
    a round cancels in the median)."""
    from dmr_bringup.closed_loop import simulate
    from dmr_bringup.scenario import load_scenario

    scenario = load_scenario("trial1_sinusoid").with_(duration=60.0, estimator="particle_filter")
    simulate(scenario.with_(duration=1.0))  # the plant's and the filter's kernels loaded, the plan built
    walls = {True: [], False: []}
    for _ in range(rounds):
        for compiled in (True, False):
            start = time.perf_counter()
            simulate(scenario.with_(estimator_params={"compiled": compiled}))
            walls[compiled].append(time.perf_counter() - start)
    kernels, reference = (float(np.median(walls[c])) for c in (True, False))
    print(
        f"closed loop with the filter, 60 s, trial 1: {kernels:.2f} s wall, {60.0 / kernels:.0f}x real time "
        f"(per round {', '.join(f'{60.0 / w:.0f}x' for w in walls[True])}); with the filter's numpy reference "
        f"{reference:.2f} s, {60.0 / reference:.0f}x ({reference / kernels:.2f}x the wall)"
    )


def _accuracy_run(job):
    """One 40 s library run: (v RMSE / measured, w RMSE / measured, 95 % coverage, NEES) or the fold."""
    from dmr_bringup.closed_loop import simulate
    from dmr_bringup.scenario import ROBOTS, load_scenario
    from dmr_dynamics.model import JackknifeError

    plant_name, trial, seed, estimator_params = job
    scenario = load_scenario(trial).with_(plant=ROBOTS[plant_name], estimator_params=estimator_params, duration=40.0, seed=seed)
    try:
        m = simulate(scenario).metrics
    except JackknifeError:
        return None
    est, mea, c = m["estimation_rmse"], m["measurement_rmse"], m["estimate_consistency"]
    return est["v"] / mea["v"], est["w"] / mea["w"], c["coverage_95"], c["nees"]


def accuracy(estimator_params: dict, seeds: int = 3):
    """Accuracy and honesty of the estimate on each shipped trial, on the idealised plant, the
    tune's realistic robot, that robot with a motor gain spread and the plant's disturbance, and
    the realistic robot with the real-time graph's latency (ROBOTS), over `seeds` seeds (one
    run's coverage scatters by several per cent between seeds: the band 90-99 % is judged on
    their mean). The runs go to a process per core."""
    from concurrent.futures import ProcessPoolExecutor

    from dmr_bringup.scenario import PAPER_TRIALS, ROBOTS

    jobs = [(plant, trial, seed, estimator_params) for plant in ROBOTS for trial in PAPER_TRIALS for seed in range(1, seeds + 1)]
    with ProcessPoolExecutor() as pool:
        results = {job[:3]: r for job, r in zip(jobs, pool.map(_accuracy_run, jobs))}
    print(f"estimate against truth after the transient (40 s runs, {seeds} seeds, estimator_params {estimator_params or 'default'}):")
    print("  plant          trial                v/meas max  w/meas max  coverage95 mean (min-max)  NEES mean  folded")
    for plant in ROBOTS:
        for trial in PAPER_TRIALS:
            runs = np.array([r for (p, t, _), r in results.items() if (p, t) == (plant, trial) and r is not None]).reshape(-1, 4)
            folded = seeds - len(runs)
            if not len(runs):
                print(f"  {plant:14s} {trial:20s} every run folded")
                continue
            v, w, cov, nees = runs.T
            mark = "" if 0.90 <= cov.mean() <= 0.99 else "  <- outside 90-99 %"
            print(
                f"  {plant:14s} {trial:20s} {v.max():10.2f}  {w.max():10.2f}  {cov.mean():8.3f} ({cov.min():.3f}-{cov.max():.3f})"
                f"  {nees.mean():9.2f}  {folded:6d}{mark}"
            )


def closed_loop(seeds: int):
    """e_rms (after the transient) of the robust loop fed the ideal velocities, the filter's
    estimates (defaults, and with MODEL_MISMATCH_LEVERS) and the raw measured ones, per plant and
    trial, mean over seeds; a run that jack-knifes is counted and left out of the mean."""
    from dmr_bringup.closed_loop import simulate
    from dmr_bringup.scenario import PAPER_TRIALS, ROBOTS, load_scenario
    from dmr_dynamics.model import JackknifeError

    estimators = {
        "ideal": ("ideal", {}),
        "filter": ("particle_filter", {}),
        "filter+levers": ("particle_filter", MODEL_MISMATCH_LEVERS),
        "measured": ("measured", {}),
    }
    print(f"e_rms x+y (cm) / theta (rad) after the transient, mean of {seeds} seeds ('!n': n runs jack-knifed):")
    print(f"  {'plant':14s} {'trial':19s}" + "".join(f"{e:>22s}" for e in estimators))
    for plant_name, plant in ROBOTS.items():
        for trial in PAPER_TRIALS:
            cells = []
            for estimator, params in estimators.values():
                ok, folded = [], 0
                for seed in range(1, seeds + 1):
                    scenario = load_scenario(trial).with_(plant=plant, estimator=estimator, estimator_params=params, seed=seed)
                    try:
                        m = simulate(scenario).metrics["e_rms_steady"]
                        ok.append((m["x"] + m["y"], m["theta"]))
                    except JackknifeError:
                        folded += 1
                xy, th = np.mean(ok, axis=0) if ok else (np.nan, np.nan)
                cells.append(f"{xy * 100:6.2f} / {th:5.3f}" + (f" !{folded}" if folded else "   "))
            print(f"  {plant_name:14s} {trial:19s}" + "".join(f"{c:>22s}" for c in cells))


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
