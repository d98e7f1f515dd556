"""The particle filter: accuracy on the shipped trials, honesty, robustness to bad input."""

import math

import numpy as np
import pytest

from dmr_bringup.closed_loop import nees_series, simulate
from dmr_bringup.scenario import LINKED_ROBOT, ROBOTS, load_scenario
from dmr_dynamics.model import DMRParams
from dmr_dynamics.plant import Plant
from dmr_estimator.particle_filter import LEVERS_PARTICLES, MODEL_MISMATCH_LEVERS, RESAMPLERS, ParticleFilter, PFConfig

TRIALS = ["trial1_sinusoid", "trial2_lane_change", "trial3_waypoints"]
CASES = ["measurement_noise", "unmodeled_dynamics", "parametric_uncertainty"]


@pytest.mark.parametrize("case", CASES)
@pytest.mark.parametrize("name", TRIALS)
def test_estimate_beats_the_raw_measurement_twice(name, case):
    m = simulate(load_scenario(name).with_(case=case)).metrics
    for k in ("v", "w"):
        assert m["estimation_rmse"][k] <= 0.5 * m["measurement_rmse"][k], m


@pytest.mark.parametrize("controller", ["robust", "smc"])
@pytest.mark.parametrize("name", TRIALS)
def test_the_filter_pays_in_the_closed_loop(name, controller):
    pf = simulate(load_scenario(name).with_(controller=controller, estimator="particle_filter")).metrics["e_rms"]
    raw = simulate(load_scenario(name).with_(controller=controller, estimator="measured")).metrics["e_rms"]
    assert pf["x"] < raw["x"] and pf["theta"] < raw["theta"], (pf, raw)


@pytest.mark.parametrize("name", ["trial1_sinusoid", "trial2_lane_change"])
def test_covariance_is_honest(name):
    """Over three seeds: one run's coverage scatters by several per cent between seeds."""
    runs = [simulate(load_scenario(name).with_(seed=seed)).metrics for seed in (1, 2, 3)]
    mean = np.mean([m["estimate_consistency"]["coverage_95"] for m in runs])
    assert 0.80 <= mean <= 0.995, mean


def drive(pf, plant, steps, rng, start=0, measured=True, voltage=(1.2, 1.0), corrupt=None):
    out = []
    for k in range(start, start + steps):
        x1, y1, th1 = plant.model.leader_pose(plant.q)
        v, w = plant.model.leader_velocity(plant.q, plant.z)
        meas = (v + 0.1 * rng.normal(), w + 0.3 * rng.normal()) if measured else None
        pose = (
            x1 + 1e-3 * rng.normal(),
            y1 + 1e-3 * rng.normal(),
            math.remainder(th1, 2 * math.pi),
            math.remainder(plant.q[2], 2 * math.pi),
        )
        if corrupt is not None:
            pose, meas = corrupt(k, np.array(pose), meas)
        est = pf.update(k * 0.1, pose, voltage if k > start else (0.0, 0.0), meas)
        out.append((est, v, w))
        plant.step(0.1, voltage)
    return out


def test_converges_from_random_particles_within_twenty_steps():
    plant = Plant(DMRParams(), z0=(0.2, 0.1))
    pf = ParticleFilter(DMRParams(), seed=3)
    rng = np.random.default_rng(0)
    pf.update(-0.1, (*plant.model.leader_pose(plant.q), plant.q[2]))  # no velocity at all: particles around 0
    assert abs(pf.last.v - 0.2) > 0.1
    out = drive(pf, plant, 20, rng)  # 2 s at 10 Hz
    est, v, w = out[-1]
    assert abs(est.v - v) < 0.03 and abs(est.w - w) < 0.15


def test_recovers_from_a_forced_weight_collapse():
    plant = Plant(z0=(0.15, 0.0))
    pf = ParticleFilter(seed=1)
    rng = np.random.default_rng(1)
    drive(pf, plant, 20, rng)
    pf.weights[:] = np.nan  # every weight lost
    est, v, w = drive(pf, plant, 1, rng, start=20)[0]
    assert pf.stats["recovered: weights collapsed"] == 1
    assert np.isfinite(est.v) and np.isfinite(est.w) and np.all(np.isfinite(est.covariance))
    est, v, w = drive(pf, plant, 15, rng, start=21)[-1]
    assert abs(est.v - v) < 0.03


def test_same_seed_same_estimates_bit_for_bit():
    runs = []
    for _ in range(2):
        plant, pf, rng = Plant(z0=(0.15, 0.1)), ParticleFilter(seed=7), np.random.default_rng(2)
        runs.append([(e.v, e.w, e.covariance.tobytes()) for e, _, _ in drive(pf, plant, 30, rng)])
    assert runs[0] == runs[1]
    plant, pf, rng = Plant(z0=(0.15, 0.1)), ParticleFilter(seed=8), np.random.default_rng(2)
    assert [(e.v, e.w) for e, _, _ in drive(pf, plant, 30, rng)] != [r[:2] for r in runs[0]]


def test_numbas_kernel_gives_the_numpy_references_estimates():
    """The filter with its compiled propagation (the default) and with the numpy reference: the
    same estimates, step by step, on the levers' configuration too, and with the likelihood
    tempered (numpy's in both: between the kernels)."""
    for extra in ({}, MODEL_MISMATCH_LEVERS, {"pose_likelihood": True, "min_ess": 0.5}):
        runs = []
        for compiled in (True, False):
            plant, rng = Plant(z0=(0.15, 0.1)), np.random.default_rng(2)
            pf = ParticleFilter(config=PFConfig(compiled=compiled, **extra), seed=7)
            runs.append(np.array([(e.v, e.w, *e.covariance.ravel()) for e, _, _ in drive(pf, plant, 40, rng)]))
        np.testing.assert_allclose(runs[0], runs[1], rtol=1e-9, atol=1e-12)


def test_the_steps_kernels_are_their_numpy_references_with_lost_particles_in_the_batch():
    """The step's kernels (prior moments, log-likelihoods, posterior) against their numpy
    references on a batch where particles diverged (NaN, inf) or reached the jack-knife, with
    and without a measured velocity and the pose likelihood, and with weights that collapse: the
    same good particles, moments, weights, z and estimate, to rounding; the same underflow. The
    likelihood with the follower's heading too (carry_pose's), and with its own std per axis."""
    from dmr_dynamics.model import JACKKNIFE_COS_MIN
    from dmr_estimator.particle_filter import _kernels

    rng = np.random.default_rng(4)
    n = 50
    kernels, pf = _kernels(), ParticleFilter(config=PFConfig(particles=n))
    for case in range(6):
        base = np.column_stack([rng.normal(0, 0.01, (n, 3)), rng.normal(0, 0.3, n), rng.normal(0.2, 0.05, n), rng.normal(0, 0.3, n)])
        base[3, 0], base[7, 5], base[11, 4] = np.nan, np.inf, -np.inf  # diverged
        base[15, 3] = base[15, 2] + math.pi / 2  # at the jack-knife
        weights = rng.random(n)
        weights /= weights.sum()
        noise_v, noise_w = rng.standard_normal(n), rng.standard_normal(n)
        results = []
        for moments in (kernels.prior_moments, pf._prior_moments_numpy):
            propagated = base.copy()
            c, good, count, mean, spread = moments(propagated, noise_v, noise_w, 0.01, 0.05, weights, JACKKNIFE_COS_MIN)
            results.append((propagated, c, good, count, mean, spread))
        (p_k, c_k, good_k, count_k, mean_k, spread_k), (p_n, c_n, good_n, count_n, mean_n, spread_n) = results
        assert np.array_equal(good_k, good_n) and count_k == count_n == n - 4
        np.testing.assert_array_equal(c_k, c_n)
        np.testing.assert_allclose(p_k[good_k], p_n[good_n], rtol=1e-15)
        np.testing.assert_allclose(np.concatenate([mean_k, spread_k]), np.concatenate([mean_n, spread_n]), rtol=1e-12, atol=1e-18)
        pose = mean_k + rng.normal(0, 0.005, 4)
        measured, use_measured, use_pose, use_follower = rng.normal(0.2, 0.1, 2), case % 2 == 0, case % 3 != 2, case in (1, 2, 4)
        sp, sh, sf = 0.004, 0.01, 0.02
        with np.errstate(all="ignore"):
            v, w = p_n[:, 4] / np.where(good_n, c_n, 1.0), p_n[:, 5]
            logw = pf._log_likelihood(p_n[:, :4], pose, v, w, measured if use_measured else None, use_pose, use_follower, sp, sh, sf)
            reference = np.where(good_n, logw, -np.inf)
        loglik = kernels.log_likelihoods(p_k, c_k, good_k, pose, measured, use_measured, use_pose, use_follower, 0.1, 0.3, sp, sh, sf)
        np.testing.assert_allclose(loglik, reference, rtol=1e-12)
        # the new pose's hitch angle for all, or (carry_pose) each particle's own
        c_new = np.where(good_k, c_k, 1.0) if case % 2 else np.full(n, math.cos(pose[2] - pose[3]))
        if case == 5:  # every weight underflows: both say so, and the caller recovers
            loglik = np.full(n, -np.inf)
        ours, theirs = (
            kernels.posterior(loglik, weights, p_k, c_k, good_k, c_new),
            pf._posterior_numpy(loglik, weights, p_n, c_n, good_n, c_new),
        )
        if case == 5:
            assert not (math.isfinite(ours[1]) and ours[1] > 0) and not (math.isfinite(theirs[1]) and theirs[1] > 0)
            continue
        for a, b in zip(ours, theirs):
            np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-15)
        assert ours[2][3].tolist() == [0.0, 0.0] and ours[0][3] == 0.0  # a lost particle: no weight, z zeroed


def test_the_carried_poses_kernels_are_their_numpy_references():
    """carry_pose's kernels (the walk's matching, the proposal) against ParticleFilter._match_walk
    and _carry on a batch with lost particles, headings across the wrap, each body accepted or
    not: the same innovation means and walks, the same next poses (a lost particle's from the new
    pose), to rounding."""
    from dmr_estimator.particle_filter import _kernels

    rng = np.random.default_rng(8)
    n = 60
    kernels, pf = _kernels(), ParticleFilter(config=PFConfig(particles=n, **MODEL_MISMATCH_LEVERS))
    cfg = pf.config
    for accepted in ([True] * 4, [True, True, True, False], [False, False, False, True], [False] * 4):
        accepted = np.array(accepted)
        propagated = np.column_stack([rng.normal(0, 0.01, (n, 2)), rng.normal(math.pi - 0.01, 0.02, (n, 2)), rng.normal(0, 0.1, (n, 2))])
        good = rng.random(n) > 0.1
        propagated[~good, 0] = np.nan
        propagated[::2, 2:4] -= 2 * math.pi  # a turn more or less: the innovation wraps
        predicted, spread = propagated[good, :4].mean(axis=0), propagated[good, :4].var(axis=0)
        pose = predicted + rng.normal(0, 0.004, 4)
        pose[~accepted] = np.nan  # an unseen body: its pose is not measured
        new_pose = np.where(accepted, pose, predicted)
        walk, innovation_sq = cfg.walk_floor * rng.uniform(1, 3, 4), cfg.mocap_variance * 2.0
        ours = walk.copy(), innovation_sq.copy()
        kernels.matched_walk(pose, predicted, spread, accepted, ours[1], ours[0], cfg.mocap_variance, cfg.walk_floor, cfg.adapt_rate)
        pf._walk_var, pf._pose_innovation_sq = walk.copy(), innovation_sq.copy()
        pf._match_walk(pose, predicted, spread, accepted)
        np.testing.assert_allclose(np.concatenate(ours), np.concatenate([pf._walk_var, pf._pose_innovation_sq]), rtol=1e-13)
        assert np.isfinite(pf._walk_var).all() and (pf._walk_var >= cfg.walk_floor).all()
        normals = rng.standard_normal((n, 4))
        carried = kernels.carried(propagated, good, new_pose, accepted, pf._walk_var, cfg.mocap_variance, normals)
        with np.errstate(invalid="ignore"):
            reference = np.where(good[:, None], pf._carry(propagated[:, :4], new_pose, accepted, normals), new_pose)
        np.testing.assert_allclose(carried, reference, rtol=1e-13, atol=1e-15)
        assert np.isfinite(carried).all() and (carried[~good] == new_pose).all()


def test_the_compiled_resampling_is_the_numpy_one_bit_for_bit():
    """The resampling's kernel against the numpy path, systematic and stratified, with and
    without roughening, weights from even to nearly degenerate, with and without carried poses:
    the same particles, biases, delay shares and poses to the bit, and the random stream left at
    the same place."""
    rng = np.random.default_rng(5)
    n = 200
    for resampler in ("systematic", "stratified"):
        for roughening in (0.0, 0.02):
            for sharpness, carried in ((0.0, 4), (1.0, 0), (30.0, 4)):
                weights = np.exp(-sharpness * rng.random(n))
                states = rng.normal(size=(n, 2)), rng.normal(scale=0.005, size=(n, 2)), rng.random(n), rng.normal(size=(n, carried))
                results = []
                for compiled in (True, False):
                    pf = ParticleFilter(config=PFConfig(compiled=compiled, resampler=resampler, roughening=roughening), seed=11)
                    pf.weights = weights / weights.sum()
                    pf.z, pf.bias, pf.delay_shares, pf.poses = (a.copy() for a in states)
                    pf._resample()
                    results.append((pf.z, pf.bias, pf.delay_shares, pf.poses, pf.weights, pf.rng.random()))
                assert results[0][3].shape == (n, carried)
                for ours, theirs in zip(*results):
                    assert np.array_equal(ours, theirs)
                if sharpness > 1 and roughening == 0:  # a few heavy particles were duplicated
                    assert len({tuple(row) for row in results[0][0]}) < n / 2


def test_bad_inputs_never_give_nan():
    plant = Plant(z0=(0.15, 0.05))
    pf = ParticleFilter(seed=2)
    rng = np.random.default_rng(3)
    drive(pf, plant, 10, rng)
    pose = (*plant.model.leader_pose(plant.q), plant.q[2])
    t = pf._t
    cases = [
        (t + 0.1, (0, 0, 0), (1, 1), (0.1, 0.0), "malformed pose"),
        (t + 0.1, pose, (1, 1), (np.inf, 0.0), "non-finite or malformed measured velocity"),
        (t + 0.1, pose, (np.nan, 1), (0.1, 0.0), "non-finite or malformed voltage"),
        (t, pose, (1, 1), (0.1, 0.0), "repeated timestamp"),
        (t - 0.5, pose, (1, 1), (0.1, 0.0), "timestamp went backwards"),
        (float("nan"), pose, (1, 1), (0.1, 0.0), "non-finite timestamp"),
    ]
    for stamp, p, volts, meas, reason in cases:
        est = pf.update(stamp, p, volts, meas)
        assert not est.accepted and est.reason == reason
        assert np.isfinite(est.v) and np.isfinite(est.w)
        assert pf.stats[f"rejected: {reason}"] == 1
    est = pf.update(t + 2.1, pose, (1, 1), (0.15, 0.05))  # a 2 s gap
    assert est.accepted and np.isfinite(est.v) and pf.stats["reinitialised: gap"] == 1
    est = pf.update(t + 2.2, pose, (1, 1), (0.15, 0.05))
    assert np.isfinite(est.v) and np.all(np.isfinite(est.covariance))


def test_a_diverged_particle_is_lost_not_stepped_without_end():
    """A long unseen prediction once took a particle near the jack-knife to 1e96 m/s, still
    finite: the sub-step count it asked for overflowed the kernel's integer (and on the numpy
    path would have run for ever). Capped, the particle goes non-finite and is resampled away."""
    plant = Plant(z0=(0.15, 0.05))
    pf = ParticleFilter(seed=2)
    rng = np.random.default_rng(3)
    drive(pf, plant, 10, rng)
    pf.z[7] = (1e96, 1e96)
    lost = pf.stats["particles lost"]
    est, v, w = drive(pf, plant, 1, rng, start=10)[0]
    assert pf.stats["particles lost"] > lost and np.all(np.isfinite(pf.z)) and np.abs(pf.z).max() < 10
    assert abs(est.v - v) < 0.05 and np.all(np.isfinite(est.covariance))


def _true_pose(plant):
    return np.array([*plant.model.leader_pose(plant.q), plant.q[2]])


def test_an_outlier_frame_is_gated_out_and_the_prediction_used():
    """A marker swap: one leader frame 0.3 m off with its heading flipped by pi. Against the same
    run without it (same seeds): the pose used is the prediction, the estimate hardly moves."""

    def swap(k, pose, meas):
        return (pose + [0.3, 0.0, math.pi, 0.0], meas) if k == 30 else (pose, meas)

    def run(config, corrupt):
        plant, pf, rng = Plant(z0=(0.15, 0.1)), ParticleFilter(config=config, seed=3), np.random.default_rng(3)
        drive(pf, plant, 30, rng)
        truth = _true_pose(plant)
        return pf, truth, [e for e, _, _ in drive(pf, plant, 2, rng, start=30, corrupt=corrupt)]

    pf, truth, (est, after) = run(PFConfig(), swap)
    _, _, (clean, clean_after) = run(PFConfig(), None)
    assert est.pose_measured == (False, True) and est.tracking and pf.stats["gated: leader"] == 1
    assert np.hypot(*(np.array(est.pose[:2]) - truth[:2])) < 0.01 and abs(math.remainder(est.pose[2] - truth[2], 2 * math.pi)) < 0.05
    assert abs(est.v - clean.v) < 0.01 and abs(est.w - clean.w) < 0.05
    assert after.pose_measured == (True, True) and after.tracking and abs(after.v - clean_after.v) < 0.01
    _, _, (ungated, _) = run(PFConfig(innovation_gate=False), swap)  # without the gate: straight into the state
    assert ungated.pose_measured == (True, True) and np.hypot(*(np.array(ungated.pose[:2]) - truth[:2])) > 0.25


def test_an_occlusion_rides_through_on_the_prediction_then_stops_and_recovers():
    plant, pf, rng = Plant(z0=(0.15, 0.1)), ParticleFilter(seed=5), np.random.default_rng(5)
    drive(pf, plant, 30, rng)

    def occlude(first, last):
        def corrupt(k, pose, meas):
            if first <= k <= last:
                pose[:3] = np.nan
                return pose, None
            return pose, meas

        return corrupt

    short = drive(pf, plant, 3, rng, start=30, corrupt=occlude(30, 32))  # 0.3 s: ride_through
    assert all(e.tracking and e.pose_measured == (False, True) for e, _, _ in short)
    assert np.hypot(*(np.array(short[-1][0].pose[:2]) - _true_pose(plant)[:2])) < 0.05
    back = drive(pf, plant, 2, rng, start=33)
    assert all(e.tracking and e.pose_measured == (True, True) for e, _, _ in back)
    long = drive(pf, plant, 8, rng, start=35, corrupt=occlude(35, 40))  # 0.6 s
    assert [e.tracking for e, _, _ in long[:6]] == [True] * 3 + [False] * 3  # lost from the 4th unseen frame (0.4 s)
    resumed = [e.tracking for e, _, _ in drive(pf, plant, 30, rng, start=43)]
    assert resumed[-1] and pf.stats["resumed"] == 1
    assert all(np.isfinite(e.v) for e, _, _ in long)


def test_a_sustained_jump_is_a_new_track_after_a_few_frames():
    """The robots were moved by hand: 0.5 m away, and they stay there."""
    plant, pf, rng = Plant(z0=(0.15, 0.1)), ParticleFilter(seed=6), np.random.default_rng(6)
    drive(pf, plant, 30, rng)
    moved = drive(pf, plant, 20, rng, start=30, corrupt=lambda k, pose, meas: (pose + [0.5, 0.2, 0.0, 0.0], meas))
    tracking = [e.tracking for e, _, _ in moved]
    assert tracking[:3] == [True, False, False]  # predicted once, then lost: the controller stops
    assert pf.stats["reinitialised: new track"] == 1 and tracking[-1]
    assert np.hypot(*(np.array(moved[-1][0].pose[:2]) - _true_pose(plant)[:2] - [0.5, 0.2])) < 0.05
    errors = np.array([(e.v - v, e.w - w) for e, v, w in moved[-5:]])
    assert np.abs(errors).max(axis=0).tolist() < [0.05, 0.3]


def test_heading_wrap_and_pose_differencing():
    """Turning through +-pi with wrapped headings, and no measured velocity: differentiate poses."""
    plant = Plant(q0=(0, 0, 3.0, 3.0), z0=(0.15, 0.3))
    pf = ParticleFilter(config=PFConfig(sigma_v=0.03, sigma_w=0.1), seed=4)
    out = drive(pf, plant, 60, np.random.default_rng(4), measured=False, voltage=(1.4, 1.0))
    assert plant.q[3] > math.pi + 0.5  # it did cross the wrap
    errors = np.array([(e.v - v, e.w - w) for e, v, w in out[20:]])
    assert np.sqrt(np.mean(errors**2, axis=0)).max() < 0.05
    assert pf.stats["differentiated"] > 50


@pytest.mark.parametrize("resampler", RESAMPLERS)
def test_resamplers_and_ess_threshold(resampler):
    plant = Plant(z0=(0.15, 0.05))
    pf = ParticleFilter(config=PFConfig(resampler=resampler, ess_threshold=0.5), seed=5)
    out = drive(pf, plant, 30, np.random.default_rng(5))
    est, v, w = out[-1]
    assert abs(est.v - v) < 0.03
    assert 0 < pf.stats["resampled"] < 30  # only when the ESS fell below half
    assert pf.states().shape == (200, 8)


def test_config_validation():
    for bad, key in [
        ({"particles": 1}, "particles"),
        ({"resampler": "best"}, "resampler"),
        ({"sigma_v": 0.0}, "sigma_v"),
        ({"ess_threshold": 1.5}, "ess_threshold"),
        ({"substeps": 0}, "substeps"),
        ({"substeps": 101}, "substeps"),  # beyond MAX_SUBSTEPS, the cap on what the speed asks for
        ({"pose_model_error": -0.001}, "pose_model_error"),
        ({"whiteness_rate": 0.01}, "whiteness_rate needs carry_pose"),
        ({"carry_pose": True, "whiteness_rate": 1.5}, "whiteness_rate"),
        ({"carry_pose": True, "whiteness_bound": 0.5}, "whiteness_bound"),
        ({"delay_rate": 1.5}, "delay_rate"),
        ({"delay_init": -0.1}, "delay_init"),
        ({"delay_spread": -0.1}, "delay_spread"),
        ({"delay_rate": 0.2, "delay_walk": 0.02}, "two models of the actuation delay"),
    ]:
        with pytest.raises(ValueError, match=key):
            PFConfig(**bad)


@pytest.mark.parametrize("trial", ["trial1_sinusoid", "trial2_lane_change"])
def test_a_precise_measurement_does_not_collapse_the_filter(trial):
    """A velocity measured far more precisely than the paper's (here 100x: 3 mm/s, 3 mrad/s; the
    pose 100x too) gave one particle all the weight every step, roughening (which scales with the
    cloud's spread) added nothing, and the paper's filter sat up to 1-2 rad/s off a measurement it
    could not reach, claiming a covariance near zero. The default tempering (min_ess) keeps the
    cloud: the estimate at least as good as the measurement, the ellipse honest."""
    scenario = load_scenario(trial)
    n = scenario.noise
    precise = scenario.with_(
        noise=type(n)(position=n.position / 100, heading=n.heading / 100, velocity=n.velocity / 100, yaw_rate=n.yaw_rate / 100),
        duration=40.0,
    )
    m = simulate(precise).metrics
    assert m["estimation_rmse"]["w"] <= 1.5 * m["measurement_rmse"]["w"], m["estimation_rmse"]
    assert m["estimation_rmse"]["v"] <= 1.5 * m["measurement_rmse"]["v"], m["estimation_rmse"]
    assert m["estimate_consistency"]["coverage_95"] >= 0.85, m["estimate_consistency"]
    untempered = simulate(precise.with_(estimator_params={"min_ess": 0.0})).metrics
    assert untempered["estimation_rmse"]["w"] > 10 * m["estimation_rmse"]["w"], untempered["estimation_rmse"]


# The levers for a robot unlike its model (off by default, MODEL_MISMATCH_LEVERS turns them on;
# `./dmr bench estimator --accuracy` prints what they do on the shipped trials).
def _filtered(trial, plant, seed=None, **params):
    """A 40 s library run's metrics on `plant` with these PFConfig overrides (the trial's own seed
    unless `seed`)."""
    from dmr_bringup.closed_loop import simulate as sim

    scenario = load_scenario(trial).with_(plant=plant, estimator_params=params, duration=40.0)
    return sim(scenario if seed is None else scenario.with_(seed=seed)).metrics


@pytest.mark.parametrize("plant", ["realistic", "harder"])
def test_on_a_robot_unlike_its_model_the_levers_make_the_filter_accurate_and_honest(plant):
    robot = ROBOTS[plant]
    m = _filtered("trial2_lane_change", robot, **MODEL_MISMATCH_LEVERS)
    ratio = {k: m["estimation_rmse"][k] / m["measurement_rmse"][k] for k in ("v", "w")}
    assert ratio["v"] <= 0.3 and ratio["w"] <= 0.5, ratio
    assert m["estimate_consistency"]["coverage_95"] >= 0.90, m["estimate_consistency"]
    if plant == "harder":  # where the default filter claims a certainty it does not have
        assert _filtered("trial2_lane_change", robot)["estimate_consistency"]["coverage_95"] < 0.8


@pytest.mark.parametrize(
    ("plant", "trial"),
    [
        ("idealised", "trial2_lane_change"),
        ("realistic", "trial2_lane_change"),
        ("idealised", "trial3_waypoints"),
        ("harder", "trial2_lane_change"),
        ("harder", "trial3_waypoints"),
        ("realistic+link", "trial1_sinusoid"),
    ],
)
def test_with_the_levers_the_covariance_is_honest_where_the_model_is_right_and_where_not(plant, trial):
    """The 95 % ellipse holds the truth 90-99 % of the time, mean of twelve seeds (one run's
    coverage scatters by several per cent, the mean of three by about 2 %): not overconfident on
    the harder robot nor at the graph's latency, not wider than it must be where the model is
    right (the earlier levers, tempered, held it 100 % on the idealised plant; the levers before
    the whiteness scale 99.4 % and 99.7 % on the idealised and realistic trial 2)."""
    runs = [_filtered(trial, ROBOTS[plant], seed, **MODEL_MISMATCH_LEVERS) for seed in range(1, 13)]
    mean = np.mean([m["estimate_consistency"]["coverage_95"] for m in runs])
    assert 0.90 <= mean <= 0.99, mean


# the levers of sessions 6-15: the leader's pose in the likelihood, every step from the mocap pose again
# the earlier levers as they were measured: untempered (min_ess was 0 by default then)
POSE_LIKELIHOOD_LEVERS = {
    "pose_likelihood": True,
    "pose_model_error": 0.006,
    "adapt_rate": 0.05,
    "delay_walk": 0.02,
    "bias_walk": 0.001,
    "min_ess": 0.0,
}


@pytest.mark.parametrize("plant", ["idealised", "realistic"])
def test_carried_poses_bring_trial_1s_w_within_half_the_measurement(plant):
    """Trial 1's 0.05 rad of heading noise bounded w while every step started from the mocap
    pose again (Algorithm 1, and the pose-likelihood levers before carry_pose): with each
    particle's pose carried and filtered, w is within 0.5x the measurement on every seed, below
    the pose likelihood's on each, and v is within 0.15x."""
    ratios = {}
    for name, levers in (("carried", MODEL_MISMATCH_LEVERS), ("pose likelihood", POSE_LIKELIHOOD_LEVERS)):
        runs = [_filtered("trial1_sinusoid", ROBOTS[plant], seed, **levers) for seed in (1, 2, 3)]
        ratios[name] = np.array([[m["estimation_rmse"][k] / m["measurement_rmse"][k] for k in ("v", "w")] for m in runs])
    carried, before = ratios["carried"], ratios["pose likelihood"]
    assert carried[:, 1].max() <= 0.5 and (carried[:, 1] < before[:, 1]).all() and carried[:, 0].max() <= 0.15, ratios


def test_a_carried_position_walks_at_least_by_the_mocap_noise():
    """PFConfig.walk_floor: a walk below the mocap's noise is one covariance matching cannot tell from
    noise; assumed away (position_walk_share 0: the floor is pose_model_error's 2 mm against
    trial 1's 4 mm of noise), the harder robot's trial 1 is less honest (mean of six seeds: 0.91
    against 0.94; below 0.90 with the delay per particle, before session 24)."""
    runs = {
        share: np.mean(
            [
                _filtered("trial1_sinusoid", ROBOTS["harder"], seed, **{**MODEL_MISMATCH_LEVERS, "position_walk_share": share})[
                    "estimate_consistency"
                ]["coverage_95"]
                for seed in range(1, 7)
            ]
        )
        for share in (0.0, 1.0)
    }
    assert runs[0.0] + 0.015 < runs[1.0] and runs[1.0] > 0.92, runs


def test_with_carried_poses_covariance_matching_keeps_the_harder_robot_honest():
    """The walk matched to the pose innovations (_match_walk, with the velocities' _match_covariance):
    without it (adapt_rate 0) the 95 % ellipse holds the harder robot's truth a quarter of the
    time on trial 2."""
    off = _filtered("trial2_lane_change", ROBOTS["harder"], **{**MODEL_MISMATCH_LEVERS, "adapt_rate": 0.0})
    on = _filtered("trial2_lane_change", ROBOTS["harder"], **MODEL_MISMATCH_LEVERS)
    assert off["estimate_consistency"]["coverage_95"] < 0.5 < 0.9 <= on["estimate_consistency"]["coverage_95"], (off, on)


def test_carried_poses_with_fewer_particles_than_calibrated_are_overconfident_and_say_so():
    """The levers' walks are calibrated at LEVERS_PARTICLES: with half as many the harder robot's
    trial 1 is overconfident (mean of six seeds: below the 90 % band's floor; over twelve 0.85
    at 100 and 0.93 at 200 with the whiteness scale, 0.79 at 100 before it), which is what the
    estimator node's start-up warning (PFConfig.calibration_warning) tells whoever lowers
    `pf.particles`; at the calibrated count, more, or without carried poses it says nothing."""
    few = {**MODEL_MISMATCH_LEVERS, "particles": LEVERS_PARTICLES // 2}
    runs = [_filtered("trial1_sinusoid", ROBOTS["harder"], seed, **few)["estimate_consistency"]["coverage_95"] for seed in range(1, 7)]
    assert np.mean(runs) < 0.90, runs
    assert "pf.particles 100" in PFConfig(**few).calibration_warning()
    quiet = [MODEL_MISMATCH_LEVERS, {**MODEL_MISMATCH_LEVERS, "particles": 300}, {"particles": 50}]
    assert not any(PFConfig(**c).calibration_warning() for c in quiet)


def test_prior_variance_ratio_reads_a_kalman_filters_error_off_its_innovations():
    """prior_variance_ratio's derivation, held against a scalar Kalman filter of a random walk
    measured with noise, whose filter assumes a walk 4x too large, the right one, and 4x too
    small: the ratio read off its innovations' lag-1 autocorrelation is its real prior error
    variance over the one it believes."""
    from scipy.signal import lfilter

    from dmr_estimator.particle_filter import prior_variance_ratio

    rng = np.random.default_rng(5)
    r, q, n = 1.0, 0.2, 400_000
    x = np.cumsum(rng.normal(0.0, math.sqrt(q), n))
    y = x + rng.normal(0.0, math.sqrt(r), n)
    ratios = {}
    for assumed in (4 * q, q, q / 4):
        p = 0.5 * (assumed + math.sqrt(assumed**2 + 4 * assumed * r))  # the steady prior: P = P r / (P + r) + Q
        k = p / (p + r)
        posterior = lfilter([k], [1.0, k - 1.0], y)  # x^_i = x^_{i-1} + K (y_i - x^_{i-1})
        prior = np.concatenate([[0.0], posterior[:-1]])
        innovation = (y - prior)[1000:]
        innovation -= innovation.mean()
        rho = np.mean(innovation[1:] * innovation[:-1]) / np.mean(innovation**2)
        real = np.var((x - prior)[1000:]) / p
        ratios[assumed / q] = (prior_variance_ratio(rho, p / r), real)
    for read, real in ratios.values():
        assert read == pytest.approx(real, rel=0.05), ratios
    assert ratios[4.0][1] < 0.8 and ratios[1.0][1] == pytest.approx(1.0, rel=0.05) and ratios[0.25][1] > 1.3, ratios
    assert prior_variance_ratio(0.0, 0.7) == 1.0 and prior_variance_ratio(-0.9, 0.5) == 0.0


def test_the_whiteness_scale_narrows_a_benign_robots_ellipse_and_touches_nothing_else():
    """Where the model is right the levers' fixed walk floors (PFConfig.walk_floor) make the cloud
    wider than the error: on the idealised plant's trial 2 the ellipse held the truth more than
    99 % of the time (mean of six seeds). Its heading innovations say so (negatively correlated):
    scaled by what they say (_covariance_scale), the published covariance holds it 90-99 % of the
    time; the estimates themselves are the same, bit for bit."""

    def runs(rate):
        params = {**MODEL_MISMATCH_LEVERS, "whiteness_rate": rate}
        scenario = load_scenario("trial2_lane_change").with_(plant={}, estimator_params=params, duration=40.0)
        return [simulate(scenario.with_(seed=seed)) for seed in range(1, 7)]

    off, on = runs(0.0), runs(MODEL_MISMATCH_LEVERS["whiteness_rate"])
    coverage = {name: np.mean([r.metrics["estimate_consistency"]["coverage_95"] for r in rs]) for name, rs in (("off", off), ("on", on))}
    assert coverage["off"] > 0.99 and 0.90 <= coverage["on"] <= 0.99, coverage
    for a, b in zip(off, on):
        assert np.array_equal(a.series["v_est"], b.series["v_est"]) and np.array_equal(a.series["w_est"], b.series["w_est"])
        assert not np.array_equal(a.series["cov_ww"], b.series["cov_ww"])


def test_with_carried_poses_tempering_keeps_a_surprise_from_collapsing_the_cloud():
    """A carried pose is weighted by a likelihood as sharp as Q + R: at a turn the prediction
    missed (idealised plant, trial 3, seed 2, t = 17.9 s) every weight but one underflowed and the
    filter claimed w to 1.3 mrad/s while 0.44 rad/s off (NEES 1.3e5). Tempering to an effective
    sample size of 5 % (min_ess, among the levers) keeps the cloud: no step's NEES above 100.
    That was with the delay per particle (delay_walk), as here. With the levers' one delay for the
    robot, whose shares are drawn anew each step, no run collapsed untempered (12 seeds of four
    plant-trials, the worst NEES 52): the draws keep the cloud diverse. Tempering stays, for a
    surprise that diversity does not cover."""
    per_particle_delay = {**MODEL_MISMATCH_LEVERS, "delay_rate": 0.0, "delay_walk": 0.02}

    def worst_nees(**levers):
        s = simulate(load_scenario("trial3_waypoints").with_(plant={}, estimator_params=levers, duration=40.0, seed=2)).series
        return float(nees_series(s, s["t"] >= 10.0).max())

    untempered, tempered = worst_nees(**{**per_particle_delay, "min_ess": 0.0}), worst_nees(**per_particle_delay)
    assert tempered < 100 < 1e4 < untempered, (tempered, untempered)


def test_the_pose_likelihood_needs_its_model_error_term():
    """Without `pose_model_error` the pose likelihood (from the mocap pose every step, not
    carried) is as sharp as the mocap and takes a period's model error for information:
    overconfident on the harder robot."""
    sharp = {**POSE_LIKELIHOOD_LEVERS, "pose_model_error": 0.0}
    off = _filtered("trial3_waypoints", ROBOTS["harder"], **sharp)["estimate_consistency"]["coverage_95"]
    on = _filtered("trial3_waypoints", ROBOTS["harder"], **POSE_LIKELIHOOD_LEVERS)["estimate_consistency"]["coverage_95"]
    assert off < 0.88 < on, (off, on)
    assert PFConfig(sigma_position=0.004, pose_model_error=0.003).position_std == pytest.approx(0.005)


def test_at_the_graphs_latency_the_loop_is_near_the_one_with_ideal_velocities():
    """With the levers, e_rms with the filter closer to the loop that knows the velocities than to
    the loop fed the raw measured ones; on this seed, at the graph's latency, the default filter
    folds the robots."""
    from dmr_dynamics.model import JackknifeError

    scenario = load_scenario("trial3_waypoints").with_(plant=LINKED_ROBOT, seed=1)
    levers = scenario.with_(estimator_params=MODEL_MISMATCH_LEVERS)
    e = {est: simulate(levers.with_(estimator=est)).metrics["e_rms_steady"] for est in ("ideal", "measured", "particle_filter")}
    xy = {est: m["x"] + m["y"] for est, m in e.items()}
    assert abs(xy["particle_filter"] - xy["ideal"]) < abs(xy["particle_filter"] - xy["measured"]), xy
    assert e["particle_filter"]["theta"] < e["measured"]["theta"], e
    with pytest.raises(JackknifeError):
        simulate(scenario)


def test_inferring_the_actuation_delay_recovers_the_yaw_rate():
    """Per particle (delay_walk) or one for the robot (delay_rate, the levers'), on the idealised
    plant at the linked robot's delay."""
    delayed = {"actuation_delay": 0.075}  # the realistic robot's, and the real-time graph's latency
    runs = {
        "off": _filtered("trial1_sinusoid", delayed),
        "per particle": _filtered("trial1_sinusoid", delayed, delay_walk=0.02),
        "one": _filtered("trial1_sinusoid", delayed, delay_rate=0.2),
    }
    ratio = {m: r["estimation_rmse"]["w"] / r["measurement_rmse"]["w"] for m, r in runs.items()}
    for model in ("per particle", "one"):
        assert ratio[model] < 0.8 * ratio["off"] and ratio[model] < 0.5, ratio


def _inferred_delay_share(delay: float, **config) -> float:
    """delay_rate's share, the mean of its second half, of a robot with this actuation delay (s)
    driven open loop by wheel voltages that jump every period (what shows a delay); `config`
    overrides the filter's."""
    from dmr_dynamics.mocap import Mocap, MocapNoise
    from dmr_dynamics.plant import PlantEffects

    T = 0.1
    plant = Plant(effects=PlantEffects(actuation_delay=delay))
    mocap = Mocap(MocapNoise(position=0.001, heading=0.01), seed=3)
    pf = ParticleFilter(config=PFConfig(**{**MODEL_MISMATCH_LEVERS, "delay_walk": 0.0, "delay_rate": 0.2, **config}), seed=1)
    rng = np.random.default_rng(2)
    voltage, shares = (0.0, 0.0), []
    for k in range(300):
        q, z = plant.q, plant.z
        leader, follower, measured = mocap.measure(plant.model.leader_pose(q), tuple(q[:3]), plant.model.leader_velocity(q, z), k * T)
        pf.update(k * T, (*leader, follower[2]), voltage, measured)
        shares.append(pf.delay_share)
        turn = 0.3 * math.sin(0.4 * k * T)  # a slow weave at about 0.25 m/s
        voltage = tuple(1.0 + side * turn + rng.uniform(-0.5, 0.5) for side in (1.0, -1.0))
        plant.step(T, voltage)
    return float(np.mean(shares[150:]))


def test_one_delay_for_the_robot_follows_its_actuation_delay():
    """delay_rate: no delay is found near none, and a longer delay as a larger share. The share is
    the blend of the two commands' mean that explains the poses, not the delay over the period:
    the poses integrate a period's early voltage longer than its late one (25 ms: about 0.45
    here, 50 ms about 0.8; in the closed loop, smoother, 50 ms about 0.47)."""
    none, short, longer = (_inferred_delay_share(d) for d in (0.0, 0.025, 0.05))
    assert none < 0.25 and short > none + 0.15 and longer > short + 0.15, (none, short, longer)


def test_the_delay_waits_for_the_velocity_to_converge():
    """A share learnt while the cloud still disagrees on v1 confounds a velocity error with a
    delay: the share stays where it starts until std(v1) is below converged_std_v."""
    never_converged = _inferred_delay_share(0.05, converged_std_v=1e-9)
    assert never_converged == PFConfig.delay_init, never_converged


def test_covariance_matching_widens_an_overconfident_filter_and_leaves_a_right_one():
    disturbed = {"tau_d": 0.002, "motor_gain_spread": 0.1}
    off, on = _filtered("trial2_lane_change", disturbed), _filtered("trial2_lane_change", disturbed, adapt_rate=0.05)
    assert off["estimate_consistency"]["coverage_95"] < 0.7 < on["estimate_consistency"]["coverage_95"], (off, on)
    right_off, right_on = _filtered("trial2_lane_change", {}), _filtered("trial2_lane_change", {}, adapt_rate=0.05)
    assert (
        abs(right_on["estimate_consistency"]["nees"] - right_off["estimate_consistency"]["nees"])
        < 0.3 * right_off["estimate_consistency"]["nees"]
    )


def test_tempering_keeps_the_effective_sample_size():
    pf = ParticleFilter(DMRParams(), PFConfig(min_ess=0.5), seed=0)
    rng = np.random.default_rng(1)
    prior = np.log(np.full(200, 1 / 200))
    sharp = -0.5 * (rng.normal(size=200) * 20) ** 2  # a likelihood that only a few particles survive

    def ess(logw):
        w = np.exp(logw - logw.max())
        return w.sum() ** 2 / (w * w).sum()

    assert ess(sharp) < 20
    tempered = pf._tempered(sharp, prior)
    assert 99 <= ess(tempered) <= 101  # the largest beta that keeps ESS at 0.5 I: not more tempering than that
    assert np.all(np.argsort(tempered) == np.argsort(sharp))  # the order of the particles is kept
    mild = -0.5 * rng.normal(size=200) ** 2 * 0.01
    assert np.array_equal(pf._tempered(mild, prior), mild)  # nothing to temper
