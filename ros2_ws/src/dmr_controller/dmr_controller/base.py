"""What every controller shares: the observation, the polar tracking errors of Section III-A,
the computed-torque law (19), and the wheel-torque limits that +-5 V allows.

Controllers never see ground truth: they get the mocap poses of both robots (the leader's
position from its own pose, not from (1)-(2) with nominal parameters), the velocity estimate
(v1, w1), a reference sample and the control period.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from dmr_dynamics.model import DMRModel
from dmr_dynamics.model import wrap_angle as wrap

from .trajectory import RefSample, reference_sample


@dataclass(frozen=True)
class Observation:
    """Measured poses: leader (x1, y1, th1) and follower (x2, y2, th2), world frame."""

    leader: tuple
    follower: tuple


RESUME_RAMP = 1.0  # s over which the torque is brought back in after a stop
CATCH_UP = 0.1  # m: after a stop the law sees the reference at most this far from the leader


class ResumeRamp:
    """Control after a stop (beyond the paper, which never stops). While control is off (the
    estimator lost the robots, an input was stale) the torque is zero; a gap of more than
    `max_gap` s between calls (no inputs came: the estimator died) is a stop too. When control
    resumes, two things keep the error that grew meanwhile from coming back as a violent
    command:

    - the torque is scaled from 0 to 1 over `duration` s (no command jump);
    - the reference the law tracks is drawn towards the leader, to at most `catch_up` m from it
      (its velocities and headings untouched), until the leader is within `catch_up` of the real
      reference. The laws are tuned for errors of centimetres: after a 5 s stop on the shipped
      sinusoid the error is 0.7 m, and the law on it saturates both wheels and then swings the
      leader's heading 0.7 rad past the reference with +-5 V reversals, which in the graph (poses
      late by a period) made the estimator's gate lose the robots again. Drawn in, the leader
      closes the gap at the pace of a 0.1 m error.

    The first start is neither ramped nor drawn in (the run starts with the robots on the
    reference)."""

    def __init__(self, duration: float = RESUME_RAMP, max_gap: float = math.inf, catch_up: float = CATCH_UP):
        self.duration, self.max_gap, self.catch_up = duration, max_gap, catch_up
        self._controlled = False  # has it ever controlled
        self._stopped = False
        self._catching_up = False
        self._resumed_at = None
        self._last = None

    @property
    def catching_up(self) -> bool:
        return self._catching_up

    def _note(self, t: float):
        if self._last is not None and t - self._last > self.max_gap and self._controlled:
            self._stopped, self._resumed_at = True, None
        self._last = t

    def reference(self, t: float, ref: RefSample, leader, origin) -> RefSample:
        """The reference for the law at time t, given the leader's measured (x1, y1, th1)."""
        self._note(t)
        if not (self._stopped or self._catching_up):
            return ref
        ex, ey = ref.x - leader[0], ref.y - leader[1]
        error = math.hypot(ex, ey)
        self._catching_up = error > self.catch_up
        if not self._catching_up:
            return ref
        k = self.catch_up / error
        return reference_sample(
            ref.t, leader[0] + k * ex, leader[1] + k * ey, ref.th1, ref.v1, ref.w1, ref.v1_dot, ref.w1_dot, ref.th2, ref.w2, origin
        )

    def __call__(self, t: float, tau, active: bool) -> tuple:
        self._note(t)
        if not active:
            self._stopped = self._controlled
            self._resumed_at = None
            return 0.0, 0.0
        self._controlled = True
        if self._stopped:
            self._stopped, self._resumed_at = False, t
        if self._resumed_at is None:
            return tuple(tau)
        share = (t - self._resumed_at) / self.duration
        if share >= 1.0:
            self._resumed_at = None
            return tuple(tau)
        return tuple(share * float(x) for x in tau)


@dataclass(frozen=True)
class PolarState:
    """Polar tracking state of the leader about the polar origin (16)-(17) and the kinematics."""

    q: np.ndarray  # [x2, y2, th2, th1]
    z: np.ndarray  # [v1 cos(th1 - th2), w1]
    v1: float
    w1: float
    w2: float
    c12: float
    s12: float
    rho: float
    ca: float  # cos(phi1 - th1)
    sa: float  # sin(phi1 - th1)
    e_rho: float
    de_rho: float
    e_phi: float
    de_phi: float
    e_th: float
    de_th: float
    lateral: float  # sign(cos(phi_d - th_d)) rho_d e_phi: signed sideways error, m
    d_lateral: float


def polar_state(model: DMRModel, obs: Observation, velocity, ref: RefSample, origin) -> PolarState:
    x1, y1, th1 = obs.leader
    x2, y2, th2 = obs.follower
    v1, w1 = float(velocity[0]), float(velocity[1])
    p = model.params
    d = wrap(th1 - th2)
    c12, s12 = math.cos(d), math.sin(d)
    w2 = (v1 * s12 - p.h1 * w1 * c12) / p.h2
    ex, ey = x1 - origin[0], y1 - origin[1]
    rho = math.hypot(ex, ey)
    phi = math.atan2(ey, ex)
    a = phi - th1
    ca, sa = math.cos(a), math.sin(a)
    rho_dot = v1 * ca
    phi_dot = -v1 / rho * sa
    e_phi = wrap(phi - ref.phi)
    de_phi = phi_dot - ref.phi_dot
    sigma = 1.0 if math.cos(ref.phi - ref.th1) >= 0 else -1.0
    return PolarState(
        q=np.array([x2, y2, th1 - d, th1]),
        z=np.array([v1 * c12, w1]),
        v1=v1,
        w1=w1,
        w2=w2,
        c12=c12,
        s12=s12,
        rho=rho,
        ca=ca,
        sa=sa,
        e_rho=rho - ref.rho,
        de_rho=rho_dot - ref.rho_dot,
        e_phi=e_phi,
        de_phi=de_phi,
        e_th=wrap(th1 - ref.th1),
        de_th=w1 - ref.w1,
        lateral=sigma * ref.rho * e_phi,
        d_lateral=sigma * (ref.rho_dot * e_phi + ref.rho * de_phi),
    )


def u_from_polar_accel(st: PolarState, ref: RefSample, rho_ddot_err_cmd: float, th_ddot_err_cmd: float):
    """Auxiliary input u = z_dot - z_d_dot (25) that gives the commanded error accelerations.

    From (26)-(27): e_rho'' = v1' cos(phi1 - th1) + (v1^2 / rho1) sin^2 + v1 w1 sin - rho_d'' and
    z1' = v1' cos(th1 - th2) - v1 (w1 - w2) sin(th1 - th2); e_th1'' = z2' - z_d2'. With
    rho_ddot_err_cmd = -kappa1 s1 - zeta1 sgn(s1) - lambda1 e_rho' - lambda2 e_rho this is (21);
    th_ddot_err_cmd is u2 itself (22).
    """
    v1_dot = (rho_ddot_err_cmd + ref.rho_ddot - st.v1**2 / st.rho * st.sa**2 - st.v1 * st.w1 * st.sa) / st.ca
    u1 = st.c12 * v1_dot - st.v1 * (st.w1 - st.w2) * st.s12 - ref.z_dot[0]
    return np.array([u1, th_ddot_err_cmd])


def computed_torque(model: DMRModel, st: PolarState, z_dot_cmd) -> np.ndarray:
    """(19): tau = B_bar^-1 [V_bar0 z + M_bar0 z_dot_cmd] on the nominal model."""
    M_bar, Vz = model.reduced_terms(st.q, st.z)
    return model.torque_for(st.q, Vz + M_bar @ z_dot_cmd)


def clip_torque(model: DMRModel, tau, v1: float, w1: float):
    """Clip each wheel torque to what +-voltage_limit gives at this speed; (tau, saturated)."""
    (lo_r, hi_r), (lo_l, hi_l) = model.torque_limits(v1, w1)
    clipped = np.array([min(max(tau[0], lo_r), hi_r), min(max(tau[1], lo_l), hi_l)])
    return clipped, bool(clipped[0] != tau[0] or clipped[1] != tau[1])


def switch(s: float, boundary_layer: float) -> float:
    """sgn(s), or sat(s / boundary_layer) when boundary_layer > 0."""
    if boundary_layer > 0:
        return max(-1.0, min(1.0, s / boundary_layer))
    return math.copysign(1.0, s) if s != 0 else 0.0


class Controller:
    """Interface: step(obs, velocity, ref, dt) -> (tau [tau_R, tau_L] in N m, info dict)."""

    name = "controller"

    def __init__(self, model: DMRModel, origin=(-1.0, 0.0)):
        self.model = model
        self.origin = (float(origin[0]), float(origin[1]))

    def reset(self):
        pass

    def step(self, obs: Observation, velocity, ref: RefSample, dt: float):
        raise NotImplementedError
