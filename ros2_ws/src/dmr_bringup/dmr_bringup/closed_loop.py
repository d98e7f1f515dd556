"""The whole loop without ROS: plant + mocap + velocity source + controller + motor map at 10 Hz.

`simulate(scenario)` is deterministic for a seed. Each control period T:

1. the mocap measures both poses (true pose + Gaussian noise) and the leader's velocity
   (true v1, w1 + the paper's noise delta_k);
2. the velocity source gives (v1, w1): `ideal` (truth), `measured` (the noisy measurement), or
   `particle_filter` (Algorithm 1 on the nominal model, fed the voltages applied over the last
   period);
3. the controller computes wheel torques from the poses (with the particle filter: those its
   innovation gate accepted, or its prediction, as /dmr/tracked_poses carries them in the graph;
   none while it is not tracking: zero torque), that velocity and the reference sample, with
   the nominal model; after a stop the torque ramps back in (base.ResumeRamp);
4. the torques become voltages by the inverse motor model (back-EMF from the same velocity),
   clamped to +-5 V (a zero torque is the stop: 0 V, as the bridge does), and are held for T
   while the true plant integrates (zero-order hold).

Metrics (tracking errors are of the *true* leader pose against the reference):

* e_rms {x, y, theta}: RMS over the whole run; e_rms_steady: after `transient` seconds.
* e_ss {x, y, theta}: "percentage maximum tracking error during steady state" (Tables III-IV),
  defined here as 100 * max over t >= transient of |e| divided by a scale: for x and y the
  diagonal of the bounding box of the desired leader path, for theta pi rad. The paper does not
  state its denominator.
* voltage_std {right, left}: standard deviation of each wheel's voltage (control effort).
* saturation_fraction: share of periods in which a wheel voltage is at the limit.
* estimation_rmse / measurement_rmse {v, w}: the velocity source's and the raw measurement's
  RMSE against the true v1, w1 after the transient (when the source is not `ideal`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from dmr_controller.base import Observation, ResumeRamp
from dmr_dynamics.mocap import MOCAP_FAULTS, Mocap
from dmr_dynamics.model import DMRParams
from dmr_dynamics.plant import PLANT_FAULTS, Plant
from dmr_estimator.particle_filter import ParticleFilter

from .scenario import GRAPH_ONLY_FAULTS, RunSetup, Scenario, run_setup

UNSEEN = (math.nan,) * 3  # a body the mocap did not report this period

PLANT_SUBSTEP = 0.01  # s; RK4: within 1e-5 m of a 1 ms sub-step over a scenario, Coulomb friction included (test)


# Recorded per control period (SI units): truth, reference, measurement, estimate, commands.
SERIES = (
    "t",
    "x",
    "y",
    "th1",
    "th2",
    "x2",
    "y2",
    "v1",
    "w1",
    "x_d",
    "y_d",
    "th1_d",
    "th2_d",
    "v_meas",
    "w_meas",
    "v_est",
    "w_est",
    "cov_vv",
    "cov_vw",
    "cov_ww",
    "tau_r",
    "tau_l",
    "u_r",
    "u_l",
    "unseen",  # bodies the mocap did not report this period (faults): 0, 1 or 2
)


@dataclass
class SimResult:
    scenario: Scenario
    series: dict  # name -> np.ndarray, one row per control period
    metrics: dict

    def to_json(self) -> dict:
        return {
            "scenario": self.scenario.name,
            "controller": self.scenario.controller,
            "estimator": self.scenario.estimator,
            "case": self.scenario.case,
            "seed": self.scenario.seed,
            **self.metrics,
        }


class MeasuredVelocity:
    """Velocity source `measured`: the noisy measurement as it is."""

    covariance = None

    def update(self, t, obs, measured, applied_voltage):
        return measured or (math.nan, math.nan)

    def tracked(self, obs):
        """The measured poses as they are, when they are there (no filter, no gate)."""
        return obs if all(math.isfinite(x) for x in (*obs.leader, *obs.follower)) else None


class FilteredVelocity:
    """Velocity source `particle_filter`: Algorithm 1 on the nominal model."""

    def __init__(self, setup: RunSetup):
        self.filter = ParticleFilter(setup.nominal, setup.pf, seed=setup.filter_seed)
        self.covariance = np.zeros((2, 2))

    def update(self, t, obs, measured, applied_voltage):
        pose = (*obs.leader, obs.follower[2])
        self.estimate = self.filter.update(t, pose, applied_voltage, measured)
        self.covariance = self.estimate.covariance
        return self.estimate.v, self.estimate.w

    def tracked(self, obs):
        """The poses the controller acts on (None: not tracking)."""
        poses = self.filter.tracked_poses(self.estimate, obs.leader, obs.follower)
        return None if poses is None else Observation(*poses)


def make_velocity_source(setup: RunSetup):
    if setup.scenario.estimator == "particle_filter":
        return FilteredVelocity(setup)
    return MeasuredVelocity()


def simulate(scenario: Scenario, plant_substep: float = PLANT_SUBSTEP) -> SimResult:
    graph_only = sorted({f["type"] for f in scenario.faults if f["type"] in GRAPH_ONLY_FAULTS})
    if graph_only:
        raise ValueError(f"fault(s) {', '.join(graph_only)} happen between processes: run the graph (./dmr launch sim --fast)")
    setup = run_setup(scenario)
    traj = setup.trajectory
    controller = setup.controller()
    motor = setup.motor
    plant = Plant(setup.true, setup.effects, q0=setup.q0, z0=(0.0, 0.0), substep=plant_substep, faults=scenario.faults_of(PLANT_FAULTS))
    mocap = Mocap(scenario.noise, setup.mocap_seed, scenario.faults_of(MOCAP_FAULTS))
    source = make_velocity_source(setup)
    ramp = ResumeRamp()
    T = 1.0 / scenario.rate_hz
    n = int(round(scenario.duration * scenario.rate_hz))
    rec = {k: np.zeros(n) for k in SERIES}
    voltage = (0.0, 0.0)
    for k in range(n):
        t = k * T
        q, z = plant.q, plant.z
        x1, y1, th1 = plant.model.leader_pose(q)
        v1, w1 = plant.model.leader_velocity(q, z)
        leader, follower, measured = mocap.measure((x1, y1, th1), (q[0], q[1], q[2]), (v1, w1), t)
        obs = Observation(leader=leader or UNSEEN, follower=follower or UNSEEN)
        velocity = (v1, w1) if scenario.estimator == "ideal" else source.update(t, obs, measured, voltage)
        ref = traj.sample(t)
        tracked = source.tracked(obs)
        tau = (
            controller.step(tracked, velocity, ramp.reference(t, ref, tracked.leader, controller.origin), T)[0]
            if tracked is not None
            else (0.0, 0.0)
        )
        tau = ramp(t, tau, active=tracked is not None)
        vr, vl, _ = motor.voltages(tau[0], tau[1], velocity[0], velocity[1]) if tuple(tau) != (0.0, 0.0) else (0.0, 0.0, False)
        voltage = (vr, vl)
        cov = source.covariance if source.covariance is not None else np.zeros((2, 2))
        row = (
            t,
            x1,
            y1,
            th1,
            q[2],
            q[0],
            q[1],
            v1,
            w1,
            ref.x,
            ref.y,
            ref.th1,
            ref.th2,
            *(measured or (math.nan, math.nan)),
            *velocity,
            cov[0, 0],
            cov[0, 1],
            cov[1, 1],
            tau[0],
            tau[1],
            vr,
            vl,
            (leader is None) + (follower is None),
        )
        for key, value in zip(SERIES, row):
            rec[key][k] = value
        plant.step(T, voltage)
    return SimResult(scenario, rec, compute_metrics(rec, scenario.transient, scenario.estimator))


def saturation_fraction(u_r, u_l, voltage_limit: float) -> float:
    """Share of periods in which a wheel voltage is at the limit: clamped by the motor map, or
    commanded there by a controller that saturates its torque (half a millivolt, the link's
    resolution, counts as there)."""
    at = (np.abs(u_r) >= voltage_limit - 5e-4) | (np.abs(u_l) >= voltage_limit - 5e-4)
    return float(np.mean(at)) if len(at) else 0.0


def nees_series(rec: dict, mask):
    """Each period's normalised estimation error squared of (v1, w1), e^T P^-1 e, over the periods
    in `mask` that have an estimate, its covariance and the truth."""
    e = np.stack([rec["v_est"] - rec["v1"], rec["w_est"] - rec["w1"]], axis=-1)
    P = np.stack([np.stack([rec["cov_vv"], rec["cov_vw"]], -1), np.stack([rec["cov_vw"], rec["cov_ww"]], -1)], -2)
    mask = mask & np.isfinite(e).all(-1) & np.isfinite(P).all((-1, -2))
    e, P = e[mask], P[mask]
    return np.einsum("ni,nij,nj->n", e, np.linalg.inv(P + 1e-12 * np.eye(2)), e)


def consistency(rec: dict, mask) -> dict:
    """How honest the reported (v1, w1) covariance is: the share of periods whose true velocity lies
    in the 95 % ellipse (about 0.95 for an honest filter, less when it is overconfident) and the
    mean NEES (2 for an honest 2-D estimate), over nees_series's periods."""
    nees = nees_series(rec, mask)
    if not len(nees):
        return {"coverage_95": float("nan"), "nees": float("nan")}
    return {"coverage_95": float(np.mean(nees <= 5.991)), "nees": float(np.mean(nees))}  # chi2(2) 95 %: 5.991


def _rms(a) -> float:
    """RMS over the periods that have a value (a fault may leave a measurement out)."""
    a = np.asarray(a)[np.isfinite(a)]
    return float(np.sqrt(np.mean(np.square(a)))) if len(a) else float("nan")


def compute_metrics(rec: dict, transient: float, estimator: str = "measured", voltage_limit: float = DMRParams.voltage_limit) -> dict:
    """The paper's metrics from recorded series (also used by the bag reports)."""
    ex, ey = rec["x"] - rec["x_d"], rec["y"] - rec["y_d"]
    eth = (rec["th1"] - rec["th1_d"] + np.pi) % (2 * np.pi) - np.pi
    steady = rec["t"] >= transient
    scale = math.hypot(np.ptp(rec["x_d"]), np.ptp(rec["y_d"])) or 1.0
    metrics = {
        "e_rms": {"x": _rms(ex), "y": _rms(ey), "theta": _rms(eth)},
        "e_rms_steady": {"x": _rms(ex[steady]), "y": _rms(ey[steady]), "theta": _rms(eth[steady])},
        "e_ss": {
            "x": float(100 * np.max(np.abs(ex[steady]), initial=0.0) / scale),
            "y": float(100 * np.max(np.abs(ey[steady]), initial=0.0) / scale),
            "theta": float(100 * np.max(np.abs(eth[steady]), initial=0.0) / math.pi),
        },
        "voltage_std": {"right": float(np.std(rec["u_r"])), "left": float(np.std(rec["u_l"]))},
        "saturation_fraction": saturation_fraction(rec["u_r"], rec["u_l"], voltage_limit),
    }
    metrics["e_ss"]["mean"] = float(np.mean(list(metrics["e_ss"].values())))
    if estimator != "ideal" and "v_est" in rec:
        metrics["estimation_rmse"] = {"v": _rms((rec["v_est"] - rec["v1"])[steady]), "w": _rms((rec["w_est"] - rec["w1"])[steady])}
        metrics["measurement_rmse"] = {"v": _rms((rec["v_meas"] - rec["v1"])[steady]), "w": _rms((rec["w_meas"] - rec["w1"])[steady])}
        if estimator == "particle_filter" and "cov_vv" in rec:
            metrics["estimate_consistency"] = consistency(rec, steady)
    return metrics
