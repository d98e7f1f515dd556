"""Particle-filter velocity estimator: Algorithm 1 of Section IV. No rclpy.

State of each particle, as the paper defines it: x = [x1, y1, th1, th2, x1', y1', th1', th2'].
Internally a particle is (x1, y1, th1, th2) and z = [v1 cos(th1 - th2), w1] (7), which carry the
same information under the no-slip constraints: x1' = v1 cos th1, y1' = v1 sin th1, th1' = w1,
th2' from (3).

One step (`update`), for I particles at once: numba's kernels (`compiled`, the default; a loop per
particle, compiled, `_kernels`) or numpy over the particles (the reference; the tests hold the
two equal). `./dmr bench estimator` prints both:

1. Sampling: every particle starts from a draw of the latest mocap pose (Vicon measures the pose
   well; only the velocities are really uncertain; with `carry_pose`, from its own pose) and its
   own velocity, and is propagated through (6) and (9)
   over the sample period with the applied wheel voltages, each particle with its own back-EMF
   (tau = a V - c omega_wheel + b_i), by RK4 in `substeps`, plus process noise on (v1, w1).
   The propagation is DMRModel.propagate_poses, from the drawn poses to the predicted ones (its
   kernel has the pose conversions (1)-(2) inside it). The step's normal draws are one call.
   b_i is a wheel-torque bias that each particle carries and the filter infers along with the
   velocities (a random walk): friction, a deadband or motor constants off their nominal values
   would otherwise pull every particle to the model's wrong steady speed, faster than any
   measurement can pull them back.
2. Prediction: y = [v1, w1] from (47) (the signed speed along the heading; for forward motion
   it is sqrt(x1'^2 + y1'^2)).
3. Weighting: log-likelihood of the measured velocity theta_k under N(y_i, diag(sigma^2)); with
   `pose_likelihood` also of the leader's new mocap pose under N(pose_i, sigma_pose^2) (beyond
   the paper: pose differences over one period are a far better velocity sensor than delta_k;
   the leader's kinematics do not depend on the uncertain hitch parameters); with `carry_pose`
   of both poses under N(pose_i, Q + R) (`_carry`).
   Log-weights with their maximum subtracted, then normalised; tempered (`min_ess`, `_tempered`)
   where fewer than 5 % of the particles would keep weight. Beyond the paper, and the one
   departure from it by default: a velocity measured more precisely than the cloud is wide (a
   simulation without noise, a good twist sensor) gave one particle all the weight every step;
   roughening, which scales with the cloud's spread, then adds nothing, and the filter sat 1
   rad/s off a perfect measurement with a covariance of zero (trials 1-2, the nominal case).
   At the paper's noise the idealised plant's runs are the same bit for bit (no step tempered);
   on robots unlike the model, where the paper's filter is overconfident either way, individual
   runs differ but not the whole (108 runs, 12 seeds: w 0.61x / 0.60x the measurement on
   average, the ellipse's coverage 74 % / 73 %, with and without).
4. Estimate: weighted mean of y and its 2x2 covariance.
5. Resampling: systematic (default), stratified or multinomial; every step (as the paper) or
   when the effective sample size falls below `ess_threshold` * I; then roughening (jitter of
   `roughening` * spread * I^(-1/2)) against sample impoverishment.

For a robot unlike its model, levers beyond the paper, off by default and on together in
`MODEL_MISMATCH_LEVERS`: `carry_pose`, each particle's pose carried from step to step instead of
drawn from the mocap pose again (`_carry`: the locally optimal proposal of a pose that walks by Q
over a period and is measured with noise R; the weight is the pose's likelihood under Q + R, the
follower's heading included), with the walk Q matched to the pose innovations (`_match_walk`)
and never below what the model misses (`pose_model_error`, `heading_walk`) nor below a share of
the mocap's noise (`PFConfig.walk_floor`); `delay_rate`, the robot's one share of the period still
under the previous command (an actuation delay), inferred from the poses (`_follow_delay`; per
particle instead, `delay_walk`, the cloud collapsed on a few shares and walked with them); `adapt_rate`, process noise
from the velocity innovations beyond their expected scatter (covariance matching), and the walk's
matching too, so that a filter whose model is wrong widens instead of claiming a certainty it
does not have; a faster bias walk (1 mN m per step: a motor gain spread or a disturbance torque
is a bias the default walk cannot reach in a run), more process noise on v1 (and the default
tempering matters more here: a carried pose's likelihood is as sharp as Q + R, and untempered, at
a turn the prediction missed, every weight but one underflowed and the covariance collapsed, NEES
1.3e5 for a step); `whiteness_rate`, the
published covariance scaled by what the carried heading's innovations say of the cloud's width
(`_covariance_scale`, `prior_variance_ratio`). Carrying the
pose is what bounded w on trial 1: from the mocap pose every step, 0.05 rad of heading noise
teaches the filter little of w (0.59x the measurement, worst of 12 seeds, with the earlier
levers), carried and filtered 0.47-0.48x, and v 0.13x against 0.21-0.23x. The earlier levers are
still there: `pose_likelihood` (the leader's new mocap pose in the likelihood, every step from
the mocap pose again) with `pose_model_error` as what the model misses of its position over one
period (`PFConfig.position_std`). What they do, per plant and trial over seeds: `./dmr bench estimator
--accuracy levers 12`, and the table in README ("The velocity estimator"). Not the default: the
paper's Algorithm 1 is; `./dmr launch hardware` runs them (dmr_bringup.scenario.pf_config: a
real robot is never its model).

Faults of the mocap (beyond the paper; `_gate`, `_repeated`, `_track`): before weighting, each
body's measured pose is held against the prediction (the innovation gate); a pose outside it (a
marker swap, a jump) or a body not seen (NaN entries: occluded) is replaced by the prediction, so
no raw outlier reaches the state or the controller (`Estimate.pose`, `pose_measured`). A pose
repeated to the bit while the prediction moves is a frozen tracker, counted as unseen. Unseen
beyond `ride_through`, or gated out twice in a row by poses that agree with each other (the
robots were moved), the filter is lost (`tracking` False: the controller stops); at
`reacquire_frames` such poses it starts a new track there, and tracking resumes once both poses
are accepted and std(v1) is below `converged_std_v`.

From particles spread at random around a first guess (0.2 m/s, 0.6 rad/s), the estimate is
within 0.03 m/s and 0.15 rad/s of the truth after 20 steps (2 s at 10 Hz; a test holds it).

Where the paper is silent: inputs that are NaN or infinite, timestamps that repeat or go back,
and poses after a gap longer than `max_gap` are handled without ever producing a NaN: rejected
with a reason (counted in `stats`), or, for a gap or when every weight underflows, the particles
are reinitialised around the measurement (counted too).
"""

from __future__ import annotations

import functools
import math
import types
from collections import Counter
from dataclasses import dataclass, replace

import numpy as np

from dmr_dynamics.model import JACKKNIFE_COS_MIN, DMRModel, DMRParams, JackknifeError, wrap_angle

RESAMPLERS = ("systematic", "stratified", "multinomial")
MAX_SUBSTEPS = 100  # RK4 sub-steps of one propagation at most (1 ms at 10 Hz)
LEVERS_PARTICLES = 200  # the particle count MODEL_MISMATCH_LEVERS are calibrated at (PFConfig.calibration_warning)
# PFConfig overrides for a robot unlike its model (see the module docstring): `estimator_params`
# of a scenario, or the estimator node's parameters
MODEL_MISMATCH_LEVERS = {
    "carry_pose": True,
    "pose_model_error": 0.002,
    "adapt_rate": 0.05,
    "delay_rate": 0.2,
    "bias_walk": 0.001,
    "process_v": 0.006,
    "whiteness_rate": 0.01,
}


@dataclass(frozen=True)
class PFConfig:
    particles: int = 200
    sigma_v: float = 0.1  # m/s, std of the measured v1 (delta_k)
    sigma_w: float = 0.3  # rad/s, std of the measured w1
    process_v: float = 0.001  # m/s per step, process noise on v1
    process_w: float = 0.01  # rad/s per step, process noise on w1
    init_v: float = 0.2  # m/s, spread of the initial particles around the first measurement
    init_w: float = 0.6  # rad/s
    resampler: str = "systematic"
    ess_threshold: float = 1.0  # resample when ESS < threshold * I; 1.0 resamples every step (the paper)
    roughening: float = 0.02
    substeps: int = 1  # at least; more when the speed makes the hitch dynamics fast
    pose_likelihood: bool = False
    sigma_position: float = 0.002  # m, std of the mocap position (for pose_likelihood)
    sigma_heading: float = 0.01  # rad
    pose_model_error: float = 0.0  # m, what the model misses of the leader's position over a period (see position_std)
    max_gap: float = 1.0  # s; a longer gap between poses reinitialises the filter
    bias_init: float = 0.005  # N m, spread of each particle's wheel-torque bias at start
    bias_walk: float = 0.0003  # N m per step, random walk of the bias
    min_ess: float = 0.05  # temper the likelihood so that the effective sample size stays >= this * I (0: off, the paper)
    adapt_rate: float = 0.0  # covariance matching: weight of each step's innovation in the process noise (0: off)
    delay_walk: float = 0.0  # random walk per step of each particle's actuation-delay share of the period (0: no delay)
    delay_rate: float = 0.0  # one delay share for the robot instead, each step this far to the cloud's posterior mean (0: off)
    delay_spread: float = 0.2  # ... std of each step's draws of the particles' shares around it
    delay_init: float = 0.5  # ... its first value (half a period under the previous command)
    carry_pose: bool = False  # each particle carries its own pose from step to step, weighted by the mocap pose (_carry)
    whiteness_rate: float = 0.0  # carried poses: a step's weight in the heading innovations' whiteness (0: off)
    whiteness_bound: float = 2.0  # ... which scales the published covariance by at most this factor, either way
    heading_walk: float = 0.004  # rad per step: the least random walk of a carried heading (pose_model_error: of a position)
    position_walk_share: float = 1.0  # ... and at least this share of sigma_position (see walk_floor)
    heading_walk_share: float = 0.5  # ... and of sigma_heading
    innovation_gate: bool = True  # reject poses inconsistent with the prediction (a marker swap, a jump)
    gate_sigmas: float = 5.0  # the gate: this many predicted std of the pose innovation ...
    gate_position: float = 0.05  # m ... plus this (model error over one period) ...
    gate_heading: float = 0.3  # rad ... plus this, per heading
    ride_through: float = 0.3  # s a body may go unseen (occluded, gated out) on the prediction alone
    reacquire_frames: int = 3  # consecutive rejected poses that agree with each other: a new track there
    converged_std_v: float = 0.05  # m/s: the std of v1 under which the estimate counts as converged (a loss ends, delay_rate follows)
    converge_first: bool = False  # the first track waits for that too (a respawned estimator: the robots are moving)
    compiled: bool = True  # numba's kernels (the propagation, the step's arithmetic, the resampling); False: the numpy reference

    def __post_init__(self):
        if not (isinstance(self.particles, int) and self.particles >= 2):
            raise ValueError(f"estimator.particles must be an integer >= 2, got {self.particles!r}")
        for name in (
            "sigma_v",
            "sigma_w",
            "init_v",
            "init_w",
            "sigma_position",
            "sigma_heading",
            "max_gap",
            "gate_sigmas",
            "gate_position",
            "gate_heading",
            "ride_through",
            "converged_std_v",
            "whiteness_bound",
        ):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"estimator.{name} must be a positive number, got {value!r}")
        for name in (
            "process_v",
            "process_w",
            "roughening",
            "pose_model_error",
            "bias_init",
            "bias_walk",
            "min_ess",
            "adapt_rate",
            "delay_walk",
            "delay_rate",
            "delay_spread",
            "delay_init",
            "heading_walk",
            "position_walk_share",
            "heading_walk_share",
            "whiteness_rate",
        ):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ValueError(f"estimator.{name} must be a number >= 0, got {value!r}")
        for name in ("min_ess", "adapt_rate", "whiteness_rate", "delay_rate", "delay_init"):
            if getattr(self, name) > 1:
                raise ValueError(f"estimator.{name} must be in [0, 1], got {getattr(self, name)!r}")
        if self.whiteness_rate > 0 and not self.carry_pose:
            raise ValueError(
                "estimator.whiteness_rate needs carry_pose: it watches the carried heading's innovations"
                " (set whiteness_rate: 0.0 with carry_pose: false)"
            )
        if self.delay_rate > 0 and self.delay_walk > 0:
            raise ValueError("estimator.delay_rate and estimator.delay_walk are two models of the actuation delay: set one of them to 0.0")
        if self.whiteness_bound < 1:
            raise ValueError(f"estimator.whiteness_bound must be >= 1, got {self.whiteness_bound!r}")
        if not 0 < self.ess_threshold <= 1:
            raise ValueError(f"estimator.ess_threshold must be in (0, 1], got {self.ess_threshold!r}")
        if self.resampler not in RESAMPLERS:
            raise ValueError(f"estimator.resampler must be one of {', '.join(RESAMPLERS)}, got {self.resampler!r}")
        if not (isinstance(self.reacquire_frames, int) and self.reacquire_frames >= 2):
            raise ValueError(f"estimator.reacquire_frames must be an integer >= 2, got {self.reacquire_frames!r}")
        if not (isinstance(self.substeps, int) and 1 <= self.substeps <= MAX_SUBSTEPS):
            raise ValueError(f"estimator.substeps must be an integer in 1..{MAX_SUBSTEPS}, got {self.substeps!r}")
        for name in ("pose_likelihood", "carry_pose", "innovation_gate", "converge_first", "compiled"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"estimator.{name} must be true or false, got {getattr(self, name)!r}")

    @property
    def delayed(self) -> bool:
        """The propagation blends the previous command in (an actuation delay): per particle
        (`delay_walk`) or one for the robot (`delay_rate`)."""
        return self.delay_walk > 0 or self.delay_rate > 0

    @property
    def position_std(self) -> float:
        """std of a predicted leader position against the measured one, m: the mocap's noise and
        `pose_model_error` (a robot unlike its model moves, over one period, where no particle
        quite does). Without the second term the pose likelihood takes a period's model error for
        information: with the other levers, on the harder robot the 95 % ellipse held the truth
        70-84 % of the time on trial 3 (three seeds), and on the realistic one 50 % once. An
        additive term, not a factor on the mocap's: trial 1 (4 mm of mocap noise) and trials 2
        and 3 (1 mm) are honest at the same ~6 mm, and 1.75x the mocap's 1 mm was overconfident
        (32 % once on the realistic robot; `./dmr bench estimator --accuracy`)."""
        return math.hypot(self.sigma_position, self.pose_model_error)

    @functools.cached_property
    def jitter_scale(self) -> np.ndarray:
        """(4, 1): the std of each particle's draw of the mocap pose (x1, y1, th1, th2)."""
        return np.array([[self.position_std], [self.position_std], [self.sigma_heading], [self.sigma_heading]])

    @functools.cached_property
    def mocap_variance(self) -> np.ndarray:
        """R (4,): the mocap's variance on (x1, y1, th1, th2)."""
        return np.array([self.sigma_position, self.sigma_position, self.sigma_heading, self.sigma_heading]) ** 2

    @functools.cached_property
    def walk_floor(self) -> np.ndarray:
        """The least walk Q of a carried pose over one period, per axis: what the model misses
        (`pose_model_error`, `heading_walk`) and never below a share of the mocap's own noise.
        Covariance matching (ParticleFilter._match_walk) sees Q through innovations of variance
        spread + Q + R, whose running mean scatters by about half of that (adapt_rate 0.05): a
        walk much below R is one it cannot tell from noise, and one it must therefore assume. Measured
        (`./dmr bench estimator --accuracy`): with the position's floor at half of
        sigma_position the harder robot's trial 1 was overconfident (the 95 % ellipse held the
        truth 87-88 % of the time, 6 seeds); with the heading's at sigma_heading (12 seeds),
        trial 1's heading (0.05 rad of noise) told the filter too little of w (0.50-0.53x the
        measurement against 0.47-0.49x at half of it), and the idealised plant's trial 3 was too
        wide (99.6 %)."""
        share = np.array([self.position_walk_share] * 2 + [self.heading_walk_share] * 2)
        least = np.array([self.pose_model_error] * 2 + [self.heading_walk] * 2)
        return np.maximum(least**2, share**2 * self.mocap_variance)

    def calibration_warning(self) -> str:
        """Why the covariance may claim more than it knows, or '': carried poses with fewer
        particles than MODEL_MISMATCH_LEVERS were calibrated at. Sample impoverishment narrows the
        cloud, and the levers' walks and noises are set to widen it back at LEVERS_PARTICLES:
        with the levers at 100 particles the 95 % ellipse held the truth 78-80 % of the time on
        the harder robot (trials 1 and 3, 12 seeds; 86-88 % at 150; 90-92 % at 200). More
        particles err the other way (at 300, 99.8 % on trial 2: wide, never overconfident)."""
        if self.carry_pose and self.particles < LEVERS_PARTICLES:
            return (
                f"pf.particles {self.particles} with carry_pose: its walks are calibrated at {LEVERS_PARTICLES} particles; "
                "fewer make the published covariance overconfident on a robot unlike its model"
            )
        return ""


@dataclass(frozen=True)
class Estimate:
    t: float
    v: float
    w: float
    covariance: np.ndarray  # 2x2, of (v1, w1)
    accepted: bool  # False: this input was rejected and the estimate is the previous one
    reason: str = ""
    pose: tuple | None = None  # tracked (x1, y1, th1, th2): as measured where it passed the gate, else predicted
    pose_measured: tuple = (True, True)  # (leader, follower): this step's pose was measured and accepted
    tracking: bool = True  # False: lost (unseen beyond ride_through, a jump, re-converging): do not control


def systematic_indices(weights, rng, stratified=False):
    n = len(weights)
    offsets = rng.random(n) if stratified else np.full(n, rng.random())
    positions = (np.arange(n) + offsets) / n
    cumulative = np.cumsum(weights)
    cumulative[-1] = 1.0
    return np.searchsorted(cumulative, positions)


def _resampled(weights, offsets, z, bias, delay, poses, normals, roughening, scale):
    """ParticleFilter._resample's systematic / stratified path as one loop, meant compiled
    (`_kernels`): the same arithmetic in the same order as systematic_indices (the
    positions (k + offsets[k]) / I against the running sum of the weights, its last entry 1, the
    first entry not below each position: numpy's searchsorted) and the roughening ((roughening *
    spread) * scale * normals), so equal to the numpy path bit for bit. Returns the resampled
    (z, bias, delay, poses); poses (I, 4) with carry_pose, else (I, 0)."""
    n = len(weights)
    cumulative = np.empty(n)
    total = 0.0
    for i in range(n):
        total += weights[i]
        cumulative[i] = total
    cumulative[n - 1] = 1.0
    new_z, new_bias, new_delay, new_poses = np.empty_like(z), np.empty_like(bias), np.empty_like(delay), np.empty_like(poses)
    i = 0
    for k in range(n):
        position = (k + offsets[k]) / n
        while i < n - 1 and cumulative[i] < position:
            i += 1
        new_z[k, 0], new_z[k, 1] = z[i, 0], z[i, 1]
        new_bias[k, 0], new_bias[k, 1] = bias[i, 0], bias[i, 1]
        new_delay[k] = delay[i]
        for j in range(poses.shape[1]):
            new_poses[k, j] = poses[i, j]
    if roughening > 0:
        for j in range(2):
            factor = roughening * (new_z[:, j].max() - new_z[:, j].min()) * scale
            for k in range(n):
                new_z[k, j] += factor * normals[k, j]
    return new_z, new_bias, new_delay, new_poses


def _prior_moments(propagated, noise_v, noise_w, q_v, q_w, weights, cos_min):
    """ParticleFilter._step's prediction bookkeeping as one loop, meant compiled
    (`_kernels`): the process noise added to z in place (as the numpy path: q_v * c_i on z1,
    q_w on z2), each particle's cos(th1 - th2), which particles are good (finite, away from
    the jack-knife), and the prior-weighted mean and variance of the good predicted poses.
    Returns (c, good, count of good, mean pose (4,), variance (4,))."""
    n = len(weights)
    c = np.empty(n)
    good = np.empty(n, dtype=np.bool_)
    total, count = 0.0, 0
    for i in range(n):
        ci = math.cos(propagated[i, 2] - propagated[i, 3])
        propagated[i, 4] += q_v * ci * noise_v[i]
        propagated[i, 5] += q_w * noise_w[i]
        ok = abs(ci) > cos_min
        for j in range(6):
            ok = ok and math.isfinite(propagated[i, j])
        c[i], good[i] = ci, ok
        if ok:
            total += weights[i]
            count += 1
    mean, variance = np.zeros(4), np.zeros(4)
    if count == 0:
        return c, good, count, mean, variance
    valid = math.isfinite(total) and total > 0  # else every good particle alike (the weights are recovered later)
    prior = np.zeros(n)
    for i in range(n):
        if good[i]:
            prior[i] = weights[i] / total if valid else 1.0 / count
            for j in range(4):
                mean[j] += prior[i] * propagated[i, j]
    for i in range(n):
        if good[i]:
            for j in range(4):
                variance[j] += prior[i] * (propagated[i, j] - mean[j]) ** 2
    return c, good, count, mean, variance


def _log_likelihoods(propagated, c, good, pose, measured, use_measured, use_pose, use_follower, sigma_v, sigma_w, sp, sh, sf):
    """ParticleFilter._log_likelihood over the good particles as one loop, meant compiled: the
    measured (v1, w1) under N(y_i, diag(sigma^2)), with use_pose the leader's pose under
    N(pose_i, diag(sp^2, sp^2, sh^2)) and with use_follower the follower's heading under
    N(th2_i, sf^2), y_i from z_i and c_i = cos(th1 - th2); -inf for a particle that is not good."""
    n = len(good)
    loglik = np.empty(n)
    for i in range(n):
        if not good[i]:
            loglik[i] = -math.inf
            continue
        value = 0.0
        if use_measured:
            value = value - 0.5 * (
                ((measured[0] - propagated[i, 4] / c[i]) / sigma_v) ** 2 + ((measured[1] - propagated[i, 5]) / sigma_w) ** 2
            )
        if use_pose:
            dx, dy = propagated[i, 0] - pose[0], propagated[i, 1] - pose[1]
            dth = wrap_angle(propagated[i, 2] - pose[2])
            value = value - 0.5 * ((dx**2 + dy**2) / sp**2 + dth**2 / sh**2)
        if use_follower:
            dth2 = wrap_angle(propagated[i, 3] - pose[3])
            value = value - 0.5 * dth2**2 / sf**2
        loglik[i] = value
    return loglik


def prior_variance_ratio(rho: float, u: float) -> float:
    """P* / P: a filtered state's real prior error variance over the one its filter believes, from
    the innovations' lag-1 autocorrelation rho (Mehra's whiteness test of a Kalman filter's gain).
    For a state that walks, measured with noise r and filtered with the gain K = P / (P + r), the
    prior error e' = (1 - K) e - K n + w gives, at the steady state,

        rho = r (P* - P) / ((P + r) (P* + r)),

    zero when the two agree, negative when the filter's prior is wider than its error (its gain
    too high: it over-reacts, and the next innovation undoes part of this one), positive when it
    is narrower. Solved for the ratio, with u = P / r:

        P* / P = (u + rho (u + 1)) / (u (1 - rho (u + 1))),

    0 where the numerator is not positive, inf where the denominator is not."""
    q = rho * (u + 1.0)
    if q >= 1.0:
        return math.inf
    return max(u + q, 0.0) / (u * (1.0 - q))


def _posterior(loglik, weights, propagated, c, good, c_new):
    """ParticleFilter._step's weighting and estimate as one loop, meant compiled: the new
    weights (the prior's times the likelihood, from log-weights with their maximum subtracted,
    normalised), z carried to the hitch angle each particle goes on with (the same (v1, w1):
    z1 * c_new_i / c_i; c_new_i is the new pose's cos(th1 - th2) for all, or with carry_pose the
    particle's own c_i; 0 for a particle that is not good), the weighted mean and covariance of y =
    (v1, w1) and the effective sample size. Returns (weights, their sum before normalising, z,
    mean, covariance, ESS); where that sum is not finite and positive, z, mean and covariance
    are not computed (every weight underflowed: the caller recovers)."""
    n = len(loglik)
    new = np.empty(n)
    top = -math.inf
    for i in range(n):
        new[i] = math.log(max(weights[i], 1e-300)) + loglik[i]
        top = max(top, new[i])
    total = 0.0
    for i in range(n):
        new[i] = math.exp(new[i] - top)
        total += new[i]
    z, mean, cov = np.zeros((n, 2)), np.zeros(2), np.zeros((2, 2))
    if not (math.isfinite(total) and total > 0):
        return new, total, z, mean, cov, 0.0
    squares = 0.0
    for i in range(n):
        new[i] /= total
        squares += new[i] ** 2
        if good[i]:
            z[i, 0], z[i, 1] = propagated[i, 4] * (c_new[i] / c[i]), propagated[i, 5]
        mean[0] += new[i] * (z[i, 0] / c_new[i])
        mean[1] += new[i] * z[i, 1]
    for i in range(n):
        d0, d1 = z[i, 0] / c_new[i] - mean[0], z[i, 1] - mean[1]
        cov[0, 0] += new[i] * d0 * d0
        cov[0, 1] += new[i] * d0 * d1
        cov[1, 0] += new[i] * d1 * d0
        cov[1, 1] += new[i] * d1 * d1
    return new, total, z, mean, cov, 1.0 / squares


def _matched_walk(pose, predicted, spread, accepted, innovation_sq, walk_var, mocap_variance, floor, a):
    """ParticleFilter._match_walk as one loop, meant compiled (the numpy method is the
    reference): the running mean of the pose innovations' squares on the accepted axes
    (`innovation_sq`, x and y sharing theirs) and the walk from what it shows beyond spread + R,
    never below `floor`, both updated in place."""
    square, pooled_spread = np.empty(4), np.empty(4)
    for j in range(4):
        d = pose[j] - predicted[j]
        if j >= 2:
            d = wrap_angle(d)
        square[j], pooled_spread[j] = d * d, spread[j]
    square[0] = square[1] = 0.5 * (square[0] + square[1])
    pooled_spread[0] = pooled_spread[1] = 0.5 * (spread[0] + spread[1])
    for j in range(4):
        if accepted[j]:
            innovation_sq[j] = (1 - a) * innovation_sq[j] + a * square[j]
        walk_var[j] = max(floor[j], (1 - a) * walk_var[j] + a * (innovation_sq[j] - pooled_spread[j] - mocap_variance[j]))


def _carried(propagated, good, pose, accepted, walk, noise, normals):
    """ParticleFilter._carry over the particles as one loop, meant compiled (the numpy method
    is the reference): each good particle's next pose from the proposal N(pi_i + K (m - pi_i),
    K R) on the accepted axes, pi_i + sqrt(Q) * normal on the others; a particle that is not
    good goes on from the new pose `pose`. Returns (I, 4)."""
    n = len(good)
    gain, std = np.empty(4), np.empty(4)
    for j in range(4):
        k = walk[j] / (walk[j] + noise[j])
        gain[j] = k if accepted[j] else 0.0
        std[j] = math.sqrt(k * noise[j]) if accepted[j] else math.sqrt(walk[j])
    out = np.empty((n, 4))
    for i in range(n):
        for j in range(4):
            if not good[i]:
                out[i, j] = pose[j]
                continue
            p = propagated[i, j]
            innovation = (pose[j] if accepted[j] else p) - p
            if j >= 2:
                innovation = wrap_angle(innovation)
            out[i, j] = p + gain[j] * innovation + std[j] * normals[i, j]
    return out


def _moments(z, weights, c):
    """Step 4 in numpy: the weighted mean and covariance of y = (v1, w1) = (z1 / c, z2)."""
    y = np.column_stack([z[:, 0] / c, z[:, 1]])
    mean = weights @ y
    diff = y - mean
    return mean, (weights[:, None] * diff).T @ diff


@functools.cache
def _kernels() -> types.SimpleNamespace:
    """The loops above compiled by numba (cache=True: `warm` compiles them at install, beside
    this file); float64 without fast-math, error_model numpy (a division by zero gives inf)."""
    import numba
    from numba.extending import register_jitable

    register_jitable(wrap_angle)  # the model's own, called from the kernels: one formula for both paths

    def jit(fn):
        return numba.njit(cache=True, error_model="numpy")(fn)

    return types.SimpleNamespace(
        resampled=jit(_resampled),
        prior_moments=jit(_prior_moments),
        log_likelihoods=jit(_log_likelihoods),
        posterior=jit(_posterior),
        matched_walk=jit(_matched_walk),
        carried=jit(_carried),
    )


def warm():
    """Compile (or load from numba's cache) the filter's kernels: the model's and the step's."""
    from dmr_dynamics.model import warm as warm_model

    warm_model()
    for config in (PFConfig(particles=2), PFConfig(particles=2, **MODEL_MISMATCH_LEVERS)):  # the carried poses' kernels too
        pf = ParticleFilter(config=config)
        for t in (0.0, 0.1):  # a first pose, then one step: every kernel is called once
            pf.update(t, (0.0, 0.0, 0.0, 0.0), (1.0, 1.0), (0.1, 0.0))


class ParticleFilter:
    """Velocity estimator for the leader (v1, w1) from mocap poses and measured velocities."""

    def __init__(self, params: DMRParams | None = None, config: PFConfig | None = None, seed: int = 0):
        self.params = params or DMRParams()
        self.config = config or PFConfig()
        self.model = DMRModel(self.params)
        self.rng = np.random.default_rng(seed)
        self.stats: Counter = Counter()
        self._t = None
        self._pose = None  # latest accepted pose (x1, y1, th1, th2), unwrapped headings
        self.z = None  # (I, 2)
        self.weights = None
        self.last = None
        self._mean = self._cov = None  # estimate of the current step, once computed
        self.covariance_scale = 1.0  # the published covariance over the particles' (_covariance_scale)
        self._delay_centre = self.config.delay_init  # with delay_rate: the robot's one share (_follow_delay); a new track keeps it
        self._lost = False  # see _track
        self._seen_at = None  # (leader, follower): time of each body's last accepted pose
        self._candidate, self._candidate_count = None, 0  # consecutive gated-out poses that agree
        self._last_measured = None  # the previous step's measured pose (a frozen tracker repeats it)

    # ------------------------------------------------------------------ state
    @property
    def initialised(self) -> bool:
        return self.z is not None

    def states(self) -> np.ndarray:
        """Particles as the paper's x = [x1, y1, th1, th2, x1', y1', th1', th2'] (I, 8)."""
        n = len(self.z)
        x1, y1, th1, th2 = (self.poses if self.config.carry_pose else np.broadcast_to(self._pose, (n, 4))).T
        d = th1 - th2
        c = np.cos(d)
        v = self.z[:, 0] / c
        w = self.z[:, 1]
        th2d = (v * np.sin(d) - self.params.h1 * w * c) / self.params.h2
        return np.column_stack([x1, y1, th1, th2, v * np.cos(th1), v * np.sin(th1), w, th2d])

    def _initialise(self, pose, measured):
        cfg = self.config
        v0, w0 = measured if measured is not None else (0.0, 0.0)
        n = cfg.particles
        v = v0 + cfg.init_v * self.rng.standard_normal(n)
        w = w0 + cfg.init_w * self.rng.standard_normal(n)
        self.z = np.column_stack([v * math.cos(pose[2] - pose[3]), w])
        self.bias = cfg.bias_init * self.rng.standard_normal((n, 2))
        # per particle (delay_walk) a random first share each; with delay_rate each step draws them anew
        self.delay_shares = self.rng.random(n) if cfg.delay_walk > 0 else np.zeros(n)
        if cfg.carry_pose:  # the first cloud of poses: the mocap pose and its noise
            self.poses = np.asarray(pose, dtype=float) + (self.rng.standard_normal((4, n)) * cfg.jitter_scale).T
            self._walk_var = self.config.walk_floor.copy()
            self._pose_innovation_sq = self._walk_var + self.config.mocap_variance  # as if the model were right
        else:  # each step starts from the mocap pose: nothing carried
            self.poses = np.empty((n, 0))
        self._previous_voltage = np.zeros(2)
        self.weights = np.full(n, 1.0 / n)
        self._innovation_sq = np.array([cfg.sigma_v, cfg.sigma_w]) ** 2  # as if the model were right
        self._extra_q = np.zeros(2)
        # the heading innovation's running mean, variance and lag-1 covariance, the latest one, and
        # its prior's variance over the mocap's (_watch_whiteness): white until shown otherwise
        self._heading_mean, self._heading_c0, self._heading_c1, self._heading_previous, self._heading_u = 0.0, 0.0, 0.0, None, 1.0
        self.covariance_scale = 1.0

    def tracked_poses(self, estimate: Estimate, leader, follower):
        """(leader (x1, y1, th1), follower (x2, y2, th2)) for the controller: each body's measured
        pose where the gate accepted it this step, else the prediction (the follower's position
        from the hitch geometry); None when the filter is not tracking or rejected the input:
        then nothing is to be controlled."""
        if not (estimate.accepted and estimate.tracking) or estimate.pose is None:
            return None
        x1, y1, th1, th2 = estimate.pose
        measured_leader, measured_follower = estimate.pose_measured
        lead = tuple(leader) if measured_leader else (x1, y1, float(wrap_angle(th1)))
        if measured_follower:
            return lead, tuple(follower)
        x2, y2, _, _ = self.model.q_from_leader_pose(x1, y1, th1, th2)
        return lead, (float(x2), float(y2), float(wrap_angle(th2)))

    # ------------------------------------------------------------------ input checks
    def _reject(self, reason: str, t):
        self.stats["rejected"] += 1
        self.stats[f"rejected: {reason}"] += 1
        previous = self.last
        if previous is None:
            covariance = np.diag([self.config.init_v**2, self.config.init_w**2])
            return Estimate(float(t) if np.isfinite(t) else 0.0, 0.0, 0.0, covariance, False, reason, tracking=False)
        return replace(previous, accepted=False, reason=reason)

    def update(self, t: float, pose, voltage=(0.0, 0.0), measured=None) -> Estimate:
        """One filter step at time t (s) with the mocap pose (x1, y1, th1, th2), the wheel voltages
        applied since the previous step (V_R, V_L), and the measured (v1, w1) when there is one
        (None: differentiate successive poses). A body whose entries are not all finite was not
        seen this period (occluded): the step predicts it. Never raises on bad input, never
        returns NaN."""
        # the checks on floats: a handful of numbers, where numpy's per-call cost was a tenth of the step
        pose = np.asarray(pose, dtype=float)
        voltage = np.asarray(voltage, dtype=float)
        if not np.isfinite(t):
            return self._reject("non-finite timestamp", t)
        if pose.shape != (4,):
            return self._reject("malformed pose", t)
        if voltage.shape != (2,) or not all(map(math.isfinite, voltage.tolist())):
            return self._reject("non-finite or malformed voltage", t)
        if measured is not None:
            measured = np.asarray(measured, dtype=float)
            if measured.shape != (2,) or not all(map(math.isfinite, measured.tolist())):
                return self._reject("non-finite or malformed measured velocity", t)
        if self._t is not None and t <= self._t:
            return self._reject("repeated timestamp" if t == self._t else "timestamp went backwards", t)
        x1, y1, th1, th2 = pose.tolist()
        seen = np.array([math.isfinite(x1) and math.isfinite(y1) and math.isfinite(th1), math.isfinite(th2)])
        if self._pose is not None:  # unwrap headings against the previous pose
            _, _, last1, last2 = self._pose.tolist()
            pose[2], pose[3] = last1 + wrap_angle(th1 - last1), last2 + wrap_angle(th2 - last2)
        if not self.initialised or t - self._t > self.config.max_gap:
            if not seen.all():
                return self._reject("no complete pose to start from", t)
            if abs(math.cos(pose[2] - pose[3])) < JACKKNIFE_COS_MIN:
                return self._reject("pose at jack-knife", t)
            if self.initialised:
                self.stats["reinitialised: gap"] += 1
            # the first start is the launcher's to gate (unless converge_first); after a gap, re-converge
            self._lost = self.initialised or self.config.converge_first
            self._start_track(t, pose, measured)
            return self._finish(t, accepted=True)
        used = seen
        try:
            used = self._step(t, pose, seen, voltage, measured)
        except JackknifeError as exc:  # a propagated particle reached the singularity
            self.stats["reinitialised: propagation failed"] += 1
            if not seen.all():
                return self._reject(f"propagation failed with a body unseen: {exc}", t)
            self._start_track(t, pose, measured)
            return self._finish(t, accepted=True, reason=str(exc))
        return self._finish(t, accepted=True, used=used)

    def _start_track(self, t, pose, measured):
        self._initialise(pose, measured)
        self._t, self._pose = t, pose
        self._seen_at = np.array([t, t])
        self._candidate, self._candidate_count = None, 0

    # ------------------------------------------------------------------ the filter
    def _propagate(self, pose, voltage, dt, normals):
        """(6) + (9) for all particles from `pose` over dt, each from its own draw of the pose
        (`normals` (4, I), standard normal) or, with carry_pose, from its own carried pose:
        returns (I, 6), the predicted pose_i and z_i."""
        cfg, p, m = self.config, self.params, self.model
        lim = p.voltage_limit
        applied = np.array([[min(max(v, -lim), lim)] for v in voltage.tolist()])  # (2, 1): clipped, on floats
        if cfg.delayed:
            # each particle's share of the period still under the previous command (actuation delay):
            # the mean voltage over the period, which is what moves the robot over it
            previous = np.clip(self._previous_voltage, -lim, lim)[:, None]
            applied = applied + (previous - applied) * self.delay_shares[None, :]
        drive = p.motor_gain * applied + self.bias.T  # (2, I)
        # each particle starts from its own draw of the (noisy) mocap pose, so that the spread of the
        # predictions carries the pose noise too, the hitch angle's above all
        jitter = (self.poses - pose).T if cfg.carry_pose else normals * cfg.jitter_scale
        # The hitch angle relaxes with time constant h2 / v1: RK4 needs sub-steps well below it.
        v_max = float(np.abs(self.z[:, 0]).max()) / max(abs(math.cos(pose[2] - pose[3])), JACKKNIFE_COS_MIN)
        # h v / h2 <= 1: accurate, well inside RK4 stability. Capped: a particle faster than the cap
        # allows is diverging (a long unseen prediction took one to 1e96 m/s, and the uncapped count
        # overflowed); under-stepped, it goes non-finite and loses its weight below.
        substeps = min(max(cfg.substeps, math.ceil(dt * v_max / p.h2)), MAX_SUBSTEPS)
        # unchecked: a particle that diverges or reaches the jack-knife becomes non-finite and loses its weight
        return m.propagate_poses(pose, jitter, self.z, drive, p.motor_damping, dt / substeps, substeps, compiled=cfg.compiled)

    def _step(self, t, pose, seen, voltage, measured):
        """Predict, gate the measured pose against the prediction, weight, resample. Returns which
        bodies' measured poses were used (leader, follower). The arithmetic over the particles is
        in numba's kernels (`_kernels`) or, with `compiled` false, in numpy (the reference)."""
        cfg = self.config
        n = len(self.z)
        dt = t - self._t
        # the step's normal draws in one call (the same stream as one call each, in this order): the
        # pose jitter (4, I), the process noise on z1, then on z2, the bias walk (I, 2)
        draws = self.rng.standard_normal(8 * n)
        if cfg.delay_rate > 0:  # this step's shares, drawn around the robot's one (_follow_delay)
            self._delay_draws = self._delay_centre + cfg.delay_spread * self.rng.standard_normal(n)
            self.delay_shares = np.clip(self._delay_draws, 0.0, 1.0)
        propagated = self._propagate(self._pose, voltage, dt, draws[: 4 * n].reshape(4, n))  # (I, 6): the pose, then z
        # process noise on (v1, w1), expressed on z at the predicted hitch angle
        q_v, q_w = np.sqrt(np.array([cfg.process_v, cfg.process_w]) ** 2 + self._extra_q).tolist()
        self.bias += cfg.bias_walk * draws[6 * n :].reshape(n, 2)
        if cfg.delay_walk > 0:
            self.delay_shares = np.clip(self.delay_shares + cfg.delay_walk * self.rng.standard_normal(n), 0.0, 1.0)
        self._previous_voltage = np.asarray(voltage, dtype=float)
        # particles that diverged or reached the jack-knife get no weight (and are resampled away)
        moments = _kernels().prior_moments if cfg.compiled else self._prior_moments_numpy
        c, good, count, predicted, spread = moments(
            propagated, draws[4 * n : 5 * n], draws[5 * n : 6 * n], q_v, q_w, self.weights, JACKKNIFE_COS_MIN
        )
        self.stats["particles lost"] += n - int(count)
        if count == 0:
            self.stats["recovered: every particle lost"] += 1
            if not seen.all():
                raise JackknifeError("every particle diverged")
            self._start_track(t, pose, measured)
            return seen
        seen = seen & ~self._repeated(pose, seen, predicted, spread)
        if not seen[0]:
            measured = None  # the leader's twist comes from the same tracker as its pose
        used = seen & self._gate(pose, seen, predicted, spread)
        accepted = np.array([used[0]] * 3 + [used[1]])  # per axis of the pose: measured and accepted
        new_pose = np.where(accepted, pose, predicted)
        if used[1] and abs(math.cos(new_pose[2] - new_pose[3])) < JACKKNIFE_COS_MIN:
            self.stats["gated: pose at jack-knife"] += 1  # a glitch, or a real fold that the ride-through limit will stop
            used[1], accepted[3], new_pose[3] = False, False, predicted[3]
        self._track(t, pose, seen, used, new_pose)
        if self._t == t:  # _track started a new track here
            return seen
        if measured is None and used[0] and self._seen_at[0] == self._t:
            d = new_pose - self._pose  # differentiate successive measured leader poses
            heading = 0.5 * (new_pose[2] + self._pose[2])
            measured = np.array([(d[0] * math.cos(heading) + d[1] * math.sin(heading)) / dt, d[2] / dt])
            self.stats["differentiated"] += 1
        if measured is not None and cfg.adapt_rate > 0:
            self._match_covariance(propagated[good, 4] / c[good], propagated[good, 5], self.weights[good], measured)
        if cfg.carry_pose:
            if cfg.whiteness_rate > 0 and accepted[2]:
                self._watch_whiteness(pose, predicted, spread)
            if cfg.adapt_rate > 0 and cfg.compiled:
                floor, a = cfg.walk_floor, cfg.adapt_rate
                _kernels().matched_walk(
                    pose, predicted, spread, accepted, self._pose_innovation_sq, self._walk_var, cfg.mocap_variance, floor, a
                )
            elif cfg.adapt_rate > 0:
                self._match_walk(pose, predicted, spread, accepted)
            # a carried pose plus its walk against the mocap's: Q + R on each axis
            sp, sh, sf = np.sqrt(self._walk_var[[0, 2, 3]] + self.config.mocap_variance[[0, 2, 3]]).tolist()
            use_pose, use_follower = bool(used[0]), bool(used[1])
        else:
            sp, sh = math.sqrt(2) * cfg.position_std, math.sqrt(2) * cfg.sigma_heading  # two noisy poses
            sf, use_pose, use_follower = sh, cfg.pose_likelihood and bool(used[0]), False
        if cfg.compiled:
            loglik = _kernels().log_likelihoods(
                propagated, c, good, new_pose, np.zeros(2) if measured is None else measured, measured is not None, use_pose,
                use_follower, cfg.sigma_v, cfg.sigma_w, sp, sh, sf,
            )  # fmt: skip
        else:
            with np.errstate(all="ignore"):  # lost particles are masked out
                v, w = propagated[:, 4] / np.where(good, c, 1.0), propagated[:, 5]
                logw = self._log_likelihood(propagated[:, :4], new_pose, v, w, measured, use_pose, use_follower, sp, sh, sf)
                loglik = np.where(good, logw, -np.inf)
        posterior = _kernels().posterior if cfg.compiled else self._posterior_numpy
        # each particle goes on at its own hitch angle when it carries its pose, else at the new pose's
        c_new = np.where(good, c, 1.0) if cfg.carry_pose else np.full(n, math.cos(new_pose[2] - new_pose[3]))
        weights, total, z, mean, cov, ess = posterior(loglik, self.weights, propagated, c, good, c_new)
        if ess < cfg.min_ess * n:  # the weights collapsed: tempered, and weighted again (the ESS is the posterior's)
            loglik = self._tempered(loglik, np.log(np.maximum(self.weights, 1e-300)))
            weights, total, z, mean, cov, ess = posterior(loglik, self.weights, propagated, c, good, c_new)
        for i in (0, 1):
            if used[i]:
                self._seen_at[i] = t
        self._t, self._pose = t, new_pose
        if not math.isfinite(total) or total <= 0:
            self.stats["recovered: weights collapsed"] += 1
            self._initialise(new_pose, measured)
            return used
        if cfg.carry_pose:  # each particle's pose goes on from the proposal
            normals = draws[: 4 * n].reshape(n, 4)
            if cfg.compiled:
                self.poses = _kernels().carried(propagated, good, new_pose, accepted, self._walk_var, cfg.mocap_variance, normals)
            else:
                self.poses = np.where(good[:, None], self._carry(propagated[:, :4], new_pose, accepted, normals), new_pose)
        self.z, self.weights, self._mean, self._cov = z, weights, mean, cov
        if cfg.delay_rate > 0:
            self._follow_delay()
        if ess < cfg.ess_threshold * n or cfg.ess_threshold >= 1.0:
            self._resample()
        return used

    @staticmethod
    def _prior_moments_numpy(propagated, noise_v, noise_w, q_v, q_w, weights, cos_min):
        """_prior_moments's numpy reference (the kernel's docstring says what)."""
        predicted_pose, z = propagated[:, :4], propagated[:, 4:]
        c = np.cos(predicted_pose[:, 2] - predicted_pose[:, 3])
        z[:, 0] += q_v * c * noise_v
        z[:, 1] += q_w * noise_w
        good = np.isfinite(propagated).all(axis=1) & (np.abs(c) > cos_min)
        count = int(good.sum())
        if count == 0:
            return c, good, count, np.zeros(4), np.zeros(4)
        prior = np.where(good, weights, 0.0)
        total = prior.sum()
        prior = prior / total if np.isfinite(total) and total > 0 else good / count  # weights lost: recovered later
        predicted = prior @ np.where(good[:, None], predicted_pose, 0.0)
        spread = prior @ (np.where(good[:, None], predicted_pose, predicted) - predicted) ** 2
        return c, good, count, predicted, spread

    def _posterior_numpy(self, loglik, weights, propagated, c, good, c_new):
        """_posterior's numpy reference (the kernel's docstring says what)."""
        logw = np.log(np.maximum(weights, 1e-300)) + loglik
        with np.errstate(invalid="ignore"):  # every log-weight -inf: NaN, the caller recovers
            logw -= logw.max()
        weights = np.exp(logw)
        total = float(weights.sum())
        if not np.isfinite(total) or total <= 0:
            return weights, total, None, None, None, 0.0
        weights /= weights.sum()
        # z is carried to the hitch angle each particle goes on with: the same (v1, w1)
        z = np.where(good[:, None], propagated[:, 4:], 0.0)
        z[:, 0] *= c_new / np.where(good, c, 1.0)
        mean, cov = _moments(z, weights, c_new)
        return weights, total, z, mean, cov, 1.0 / float(np.sum(weights**2))

    def _repeated(self, pose, seen, predicted, spread):
        """A body whose pose repeats the previous one to the bit while the prediction says, beyond
        its own spread, that it moved (by 3 std + 1 mm, 1 mrad) is a frozen tracker, not a
        measurement: mocap noise never repeats itself. Counted as unseen; a robot that really
        stands still (or a filter not yet sure that it moves) predicts no such motion."""
        # on floats: four numbers per body, where numpy's per-call cost was most of this check's time
        x, y, th1, th2 = pose.tolist()
        nan = math.nan
        previous, self._last_measured = self._last_measured, ((x, y, th1) if seen[0] else (nan,) * 3) + ((th2,) if seen[1] else (nan,))
        if previous is None:
            return np.zeros(2, dtype=bool)
        moved = [a - b for a, b in zip(predicted.tolist(), self._pose.tolist())]
        s0, s1, s2, s3 = spread.tolist()
        same = [abs(x - previous[0]) < 1e-12, abs(y - previous[1]) < 1e-12]
        same += [abs(wrap_angle(a - b)) < 1e-12 for a, b in ((th1, previous[2]), (th2, previous[3]))]  # headings come unwrapped
        stale = np.array(
            [
                seen[0]
                and all(same[:3])
                and (math.hypot(moved[0], moved[1]) > 1e-3 + 3 * math.sqrt(s0 + s1) or abs(moved[2]) > 1e-3 + 3 * math.sqrt(s2)),
                seen[1] and same[3] and abs(moved[3]) > 1e-3 + 3 * math.sqrt(s3),
            ]
        )
        for body, name in ((0, "leader"), (1, "follower")):
            if stale[body]:
                self.stats[f"stale: {name} pose repeated"] += 1
        return stale

    def _gate(self, pose, seen, predicted, spread):
        """The innovation gate: is each body's measured pose consistent with the prediction? Its
        innovation within `gate_sigmas` predicted std (the particles' spread and the mocap noise)
        plus a floor for what the model may miss over one period (`gate_position`,
        `gate_heading`). A marker swap (a jump, a heading flipped by pi) is far outside; the mocap
        noise and model error of an ordinary period are far inside."""
        cfg = self.config
        ok = np.ones(2, dtype=bool)
        if not cfg.innovation_gate:
            return ok
        # on floats, as _repeated
        d = [a - b for a, b in zip(pose.tolist(), predicted.tolist())]
        d = [*(d[:2] if seen[0] else (0.0, 0.0)), wrap_angle(d[2]) if seen[0] else 0.0, wrap_angle(d[3]) if seen[1] else 0.0]
        s0, s1, s2, s3 = spread.tolist()
        k, sp, sh = cfg.gate_sigmas, cfg.position_std, cfg.sigma_heading
        ok[0] = (
            math.hypot(d[0], d[1]) <= k * math.sqrt(s0 + s1 + 2 * sp**2) + cfg.gate_position
            and abs(d[2]) <= k * math.sqrt(s2 + sh**2) + cfg.gate_heading
        )
        ok[1] = abs(d[3]) <= k * math.sqrt(s3 + sh**2) + cfg.gate_heading
        for body, name in ((0, "leader"), (1, "follower")):
            if seen[body] and not ok[body]:
                self.stats[f"gated: {name}"] += 1
        return ok

    def _track(self, t, pose, seen, used, new_pose):
        """Lost or tracking. Poses rejected by the gate that agree with each other, frame after
        frame, are where the robots really are (moved by hand, pushed): from the second such frame
        the filter says it is lost (the controller stops), at `reacquire_frames` it starts a new
        track there. A body unseen beyond `ride_through` is lost too. Tracking resumes once both
        poses are accepted and the estimate has re-converged (checked in _finish)."""
        cfg = self.config
        rejected = seen & ~used
        if rejected.any():
            candidate = np.where(np.array([seen[0]] * 3 + [seen[1]]), pose, new_pose)
            previous = self._candidate
            agrees = previous is not None and (
                math.hypot(*(candidate[:2] - previous[:2])) <= cfg.gate_position
                and np.all(np.abs(wrap_angle(candidate[2:] - previous[2:])) <= cfg.gate_heading)
            )
            self._candidate, self._candidate_count = candidate, (self._candidate_count + 1 if agrees else 1)
            if self._candidate_count >= 2:
                self._lost = True
            if self._candidate_count >= cfg.reacquire_frames and seen.all():
                self.stats["reinitialised: new track"] += 1
                self._start_track(t, candidate, None)
                self._lost = True
        else:
            self._candidate, self._candidate_count = None, 0
        unseen = t - np.where(used, t, self._seen_at)
        if unseen.max() > cfg.ride_through + 1e-6:
            if not self._lost:
                self.stats["lost: unseen beyond ride_through"] += 1
            self._lost = True

    def _match_covariance(self, v, w, weights, measured):
        """Process noise from the innovations (covariance matching): the measured velocity minus
        the predicted mean has variance P_pred + R when the model is right. What its running mean
        square shows beyond that is model error (friction, delay, a deadband, a disturbance the
        model does not have), added as process noise from the next step on, so that the cloud,
        and the covariance the filter reports, are as wide as the filter's real error."""
        cfg = self.config
        weights = weights / weights.sum()
        predicted = np.column_stack([v, w])
        mean = weights @ predicted
        spread = weights @ (predicted - mean) ** 2
        a = cfg.adapt_rate
        self._innovation_sq = (1 - a) * self._innovation_sq + a * (np.asarray(measured) - mean) ** 2
        expected = np.array([cfg.sigma_v, cfg.sigma_w]) ** 2 + spread
        # the running mean of a squared Gaussian innovation scatters by sqrt(2) * expected *
        # sqrt(a / (2 - a)); only what lies beyond twice that is evidence of model error (else the
        # scatter alone, clipped at zero, would inflate the noise of a filter whose model is right)
        scatter = 2.0 * math.sqrt(2.0) * expected * math.sqrt(a / (2.0 - a))
        excess = self._innovation_sq - expected - scatter
        self._extra_q = np.clip((1 - a) * self._extra_q + a * excess, 0.0, None)

    # ------------------------------------------------------------------ carried poses (carry_pose)
    def _match_walk(self, pose, predicted, spread, accepted):
        """The carried poses' walk Q from the pose innovations (covariance matching, as
        _match_covariance for the velocities): where the model is right, the measured pose minus
        the predicted mean has variance spread + Q + R on each axis; what its running mean shows
        beyond spread + R is the walk the model needs (a disturbance, a gain spread), never below
        PFConfig.walk_floor. x and y share one walk (the innovation's mean square over both)."""
        a = self.config.adapt_rate
        d = pose - predicted
        d[2:] = wrap_angle(d[2:])
        square, spread = d**2, spread.copy()
        square[:2] = 0.5 * (square[0] + square[1])
        spread[:2] = 0.5 * (spread[0] + spread[1])
        self._pose_innovation_sq = np.where(accepted, (1 - a) * self._pose_innovation_sq + a * square, self._pose_innovation_sq)
        excess = self._pose_innovation_sq - spread - self.config.mocap_variance
        self._walk_var = np.maximum(self.config.walk_floor, (1 - a) * self._walk_var + a * excess)

    def _carry(self, predicted, pose, accepted, normals):
        """Each particle's pose for the next step, drawn from the locally optimal proposal of a
        pose that walks by Q over the period and is measured with noise R: given its predicted
        pose pi_i and the measured m, N(pi_i + K (m - pi_i), K R) with K = Q / (Q + R), per axis
        (the weight it gets for m is N(m; pi_i, Q + R): the likelihood's sp, sh, sf in _step).
        So the pose is filtered from step to step, where Algorithm 1 starts every step from the
        mocap pose and its noise again: on trial 1 (0.05 rad of heading noise) that noise is what
        bounded w. An axis not accepted this step (`accepted` (4,)) walks by Q alone. `normals` (I, 4)."""
        walk, noise = self._walk_var, self.config.mocap_variance
        gain = walk / (walk + noise)
        innovation = np.where(accepted, pose, predicted) - predicted
        innovation[:, 2:] = wrap_angle(innovation[:, 2:])
        std = np.where(accepted, np.sqrt(gain * noise), np.sqrt(walk))
        return predicted + np.where(accepted, gain, 0.0) * innovation + std * normals

    def _watch_whiteness(self, pose, predicted, spread):
        """One accepted leader heading's innovation into the running statistics of
        _covariance_scale (weight `whiteness_rate` each: about 10 s at 0.01 and 10 Hz), and the
        variance of its prior (the prediction's spread plus the walk) over the mocap's."""
        b = self.config.whiteness_rate
        d = float(wrap_angle(pose[2] - predicted[2]))
        self._heading_mean += b * (d - self._heading_mean)
        d -= self._heading_mean  # a slow bias of the heading is not the gain's doing
        if self._heading_previous is not None:
            self._heading_c0 += b * (d * d - self._heading_c0)
            self._heading_c1 += b * (d * self._heading_previous - self._heading_c1)
        self._heading_previous = d
        self._heading_u = float((spread[2] + self._walk_var[2]) / self.config.mocap_variance[2])

    def _covariance_scale(self) -> float:
        """The published (v1, w1) covariance over the particles': the leader heading's
        prior_variance_ratio, from its innovations' lag-1 autocorrelation and u = the variance of
        its prior over the mocap's, bounded to [1 / whiteness_bound, whiteness_bound]. The
        heading's prior is where a velocity's error shows first (th1 integrates w1), and the fixed
        walk floors (PFConfig.walk_floor) that widen a benign robot's cloud beyond its error are
        the heading's too. The particles, their weights and the estimate are not touched.
        Measured (`./dmr bench estimator --accuracy levers 12`, the README's table): without it
        the benign plants' ellipse held the truth 99.4-99.7 % of the time on trial 2 and the
        harder robot's 90.2 % on trial 3; with it 92.8-98.7 % on every plant and trial, the
        linked robot's trial 2 at 99.4 %. A bound of 2.5 left the harder robot's trial 2 at 99.2 %,
        3 the idealised trial 3 at 87.8 %."""
        bound = self.config.whiteness_bound
        rho = self._heading_c1 / self._heading_c0 if self._heading_c0 > 0 else 0.0
        return min(max(prior_variance_ratio(rho, self._heading_u), 1.0 / bound), bound)

    def _follow_delay(self):
        """`delay_rate`: the robot has one actuation delay, so one share of the period still under
        the previous command (`delay_share`), not one per particle. Each step draws the particles'
        shares around it (`delay_spread`), and it moves `delay_rate` of the way to their posterior
        mean: where the expected posterior mean is the share itself, the likelihood's slope there
        is zero (the share that explains the poses best). Per particle (`delay_walk`), the cloud
        collapses on a few shares at every resampling and then walks with them: three 40 s runs
        of the linked robot (75 ms, a share of 0.75) ended at 0.55, 0.91 and 0.45, having passed
        0.08-0.84 on the way, and its trial 1's w was 0.56x the measurement (worst of 12 seeds)
        against 0.43x with the share fixed at the truth and 0.46x with this (session 24; the
        README's "One delay for the robot"). The share waits until std(v1) is below
        `converged_std_v`: in the start's transient a velocity error and a delay explain the poses
        alike, and a share learnt there kept one run's v (the harder robot's trial 1, seed 18) at
        0.40x the measurement for 14 s, 0.14x with the wait."""
        if self._cov[0, 0] > self.config.converged_std_v**2:
            return
        spread = self.config.delay_spread
        posterior_mean = float(np.dot(self.weights, self._delay_draws))
        centre = self._delay_centre + self.config.delay_rate * (posterior_mean - self._delay_centre)
        self._delay_centre = min(max(centre, -spread), 1.0 + spread)

    @property
    def delay_share(self) -> float:
        """The share of a step still under the previous command, as `delay_rate` infers it."""
        return min(max(self._delay_centre, 0.0), 1.0)

    def _tempered(self, loglik, logprior):
        """loglik * beta, beta in (0, 1] the largest that keeps the effective sample size at
        `min_ess` * I or more. Where the model is wrong the likelihood is sharper than the
        prediction deserves and the weights collapse on a few particles, which then claim a
        certainty nobody has; tempering trusts the measurement only as far as the particle cloud
        can follow it (the tempering of sequential Monte Carlo samplers, one step of it)."""
        target = self.config.min_ess * len(loglik)
        if target <= 0 or not np.isfinite(loglik).any():
            return loglik
        finite = np.isfinite(loglik)
        centred = np.where(finite, loglik - loglik[finite].max(), -np.inf)

        def ess(beta):
            logw = logprior + beta * centred
            w = np.exp(logw - logw[finite].max())
            return w.sum() ** 2 / (w * w).sum()

        if ess(1.0) >= target:
            return loglik
        low, high = 0.0, 1.0
        for _ in range(20):  # bisection: ess falls as beta grows
            mid = 0.5 * (low + high)
            low, high = (mid, high) if ess(mid) >= target else (low, mid)
        self.stats["tempered"] += 1
        return np.where(finite, low * centred, -np.inf)

    def _log_likelihood(self, predicted_pose, pose, v, w, measured, use_pose, use_follower, sp, sh, sf):
        """_log_likelihoods's numpy reference (the kernel's docstring says what). Without
        carry_pose the leader's own pose only: x1' = v1 cos th1, y1' = v1 sin th1, th1' = w1 hold
        whatever the hitch parameters are, while th2 would carry the model's error in h1; a
        carried th2 needs its own measurement, or it drifts with that error unseen."""
        cfg = self.config
        logw = np.zeros(len(v))
        if measured is not None:
            logw = logw - 0.5 * (((measured[0] - v) / cfg.sigma_v) ** 2 + ((measured[1] - w) / cfg.sigma_w) ** 2)
        d = predicted_pose - pose
        if use_pose:
            logw = logw - 0.5 * ((d[:, 0] ** 2 + d[:, 1] ** 2) / sp**2 + wrap_angle(d[:, 2]) ** 2 / sh**2)
        if use_follower:
            logw = logw - 0.5 * wrap_angle(d[:, 3]) ** 2 / sf**2
        return logw

    def _estimate_now(self):
        """Step 4 over the particles as they are (at the latest pose's hitch angle)."""
        self._mean, self._cov = _moments(self.z, self.weights, math.cos(self._pose[2] - self._pose[3]))

    def _resample(self):
        cfg = self.config
        n = len(self.z)
        if cfg.compiled and cfg.resampler != "multinomial":
            # the same draws in the same order as below, the rest in one kernel
            offsets = self.rng.random(n) if cfg.resampler == "stratified" else np.full(n, self.rng.random())
            normals = self.rng.standard_normal(self.z.shape) if cfg.roughening > 0 else np.zeros(self.z.shape)
            self.z, self.bias, self.delay_shares, self.poses = _kernels().resampled(
                self.weights, offsets, np.ascontiguousarray(self.z), self.bias, self.delay_shares, self.poses, normals, cfg.roughening,
                n ** (-0.5),
            )  # fmt: skip
            self.weights = np.full(n, 1.0 / n)
            self.stats["resampled"] += 1
            return
        if cfg.resampler == "multinomial":
            idx = self.rng.choice(n, size=n, p=self.weights)
        else:
            idx = systematic_indices(self.weights, self.rng, stratified=cfg.resampler == "stratified")
        self.z = self.z[idx]
        self.bias = self.bias[idx]
        self.delay_shares = self.delay_shares[idx]
        self.poses = self.poses[idx]
        self.weights = np.full(n, 1.0 / n)
        self.stats["resampled"] += 1
        if cfg.roughening > 0:
            spread = self.z.max(axis=0) - self.z.min(axis=0)
            self.z += cfg.roughening * spread * n ** (-0.5) * self.rng.standard_normal(self.z.shape)

    def _finish(self, t, accepted, reason="", used=(True, True)):
        self.stats["steps"] += 1
        if self._mean is None:  # (re)initialised this step: the estimate is the particles' spread
            self._estimate_now()
        mean, cov = self._mean, self._cov
        if not all(map(math.isfinite, (*mean.tolist(), *cov.ravel().tolist()))):  # belt and braces: never emit NaN
            self.stats["recovered: non-finite estimate"] += 1
            self._initialise(self._pose, None)
            self._estimate_now()
            mean, cov = self._mean, self._cov
        if self._lost and all(used) and self._candidate is None and math.sqrt(max(cov[0, 0], 0.0)) <= self.config.converged_std_v:
            self._lost = False
            self.stats["resumed"] += 1
        pose = tuple(self._pose.tolist())
        used = tuple(bool(u) for u in used)
        if self.config.whiteness_rate > 0:
            self.covariance_scale = self._covariance_scale()
        published = cov * self.covariance_scale
        self.last = Estimate(float(t), float(mean[0]), float(mean[1]), published, accepted, reason, pose, used, not self._lost)
        self._mean = None
        return self.last
