"""Sliding-mode control (17)-(22) with the computed torque (19), plus robust saturation (38)-(42).

tau = tau_SMC + Delta tau (14).

Sliding surfaces (17), in the polar coordinates of the leader about the polar origin::

    s1 = e_rho' + lambda1 e_rho + lambda2 int e_rho
    s2 = e_th1' + lambda3 e_th1 + lambda4 int e_th1 + coupling

and u from (21)-(22), so that on the nominal model s' = -kappa s - zeta sgn(s) (Theorem 1).

Two corrections to the printed design (../shared/paper/NOTES.md; tests and the benchmark show
what the printed forms do, and the ``paper`` preset keeps them selectable):

1. **Coupling in s2.** Printed: gamma sgn(e_th1) |e_phi|. It carries no sign of e_phi, so a
   sideways error is never corrected. Here: gamma * sigma * rho_d * e_phi, the signed lateral
   error (sigma = sign cos(phi_d - th_d): +1 while moving away from the origin). On s2 = 0 this
   gives th1 turning against the lateral error: with d the lateral offset, d' = v e_th1 and
   e_th1' = -lambda3 e_th1 - gamma d, a stable second-order system for gamma, lambda3 > 0.

2. **Robust term.** Printed (38): Delta tau = a nu / |a|^2 with a = (eps^T L M0^-1 B)^T,
   eps = z - z_d and nu = -eps^T L u - |eps| |L M0^-1| rho_hat. The -eps^T L u part cancels the
   SMC's own action u along eps, and the proof of Theorem 2 reuses V1' < 0 from Theorem 1, which
   assumed z' = z_d' + u; with Delta tau acting that no longer holds. In simulation it diverged.

   Corrected (Lyapunov redesign on the sliding surfaces). The uncertainty enters as
   z' = z_d' + u + M0^-1 (B Delta tau + h), hence

       s' = -kappa s - zeta sgn(s) + D M0^-1 (B Delta tau + h),   D = diag(cos(phi1 - th1) / cos(th1 - th2), 1)

   from (26)-(27). Write the uncertainty as an acceleration a_h = M0^-1 h = a_slow + a_fast and
   let Delta tau = Delta tau_1 + Delta tau_2:

   * Delta tau_1 = -B^-1 M0 h_hat compensates the slowly varying part (friction, load, a
     deadband, model error) with h_hat' = K_h D L s. With V = s^T L s / 2 +
     (a_slow - h_hat)^T K_h^-1 (a_slow - h_hat) / 2 and a_slow constant, the cross terms cancel:
     V' = -s^T L kappa s - zeta s^T L sgn(s) + (D L s)^T a_fast <= 0 up to the fast part.
   * Delta tau_2 is the paper's robust saturation on the rest, against the bound (34):
     with w = M0^-T D L s, a = B^T w, rho_hat = beta_hat0 + beta_hat1 |q| + beta_hat2 |z| |J'| +
     beta_hat3 |z|^2, Delta tau_2 = -(a / |a|) (|w| / |a|) rho_hat and beta_hat_j' = k_j |w| phi_j
     (phi = 1, |q|, |z||J'|, |z|^2), so that w^T B Delta tau_2 = -|w| rho_hat and, with
     V3 = sum_j (beta_j - beta_hat_j)^2 / (2 k_j), the fast part is dominated while
     |h_fast| <= sum_j beta_j phi_j (Lemma 1).

   u is left intact: the robust terms act only on what the nominal model misses. At 10 Hz the
   unit vector a/|a| chatters, so Delta tau_2 is scaled by sat(|s| / layer) (uniform ultimate
   boundedness, as Theorem 2 claims); the layer is at least robust_boundary_layer and wide enough
   that the linear gain inside it, about |M0^-1| rho_hat / layer, times the period T stays below
   1/LAYER_FACTOR: a sampled loop with a larger gain amplifies the velocity noise or diverges.
   Pure adaptation only grows under noise, so both adaptations have a dead zone on |s|, leakage
   (sigma-modification) and caps (beta_max, h_max).

|J'| is the Frobenius norm of J_dot (a bound on the induced 2-norm).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields, replace

import numpy as np

from .base import Controller, clip_torque, computed_torque, polar_state, switch, u_from_polar_accel

LAYER_FACTOR = 10.0  # layer >= LAYER_FACTOR |M0^-1| rho_hat T: the gain inside it times T stays <= 1/10
ROBUST_MODES = ("none", "corrected", "paper")
COUPLINGS = ("signed", "paper")


@dataclass(frozen=True)
class SMCConfig:
    # tuned for 10 Hz and +-5 V by `./dmr tune` (differential evolution, idealised and realistic
    # plants, shipped trials; cost 0.78 cm against 0.99 cm for the hand-tuned (2, 2, 6, 5, 30)), rounded;
    # then kappa2 5.5 -> 3.0 by hand: the tune's plants had 50 ms of actuation delay, the real-time
    # graph adds its 20-30 ms of pose-to-frame latency, and at 75 ms the tuned yaw channel fell into
    # a ~2 Hz limit cycle even fed the true velocities (w std 1.26 rad/s; 0.31 with 3.0). On the
    # plants of the tune e_rms is within 0.1 cm of before (README, "The controller")
    lambdas: tuple = (3.5, 0.2, 6.0, 0.2)  # lambda1..lambda4
    kappa: tuple = (3.3, 3.0)
    zeta: tuple = (0.05, 0.1)
    gamma: float = 34.0  # rad/(s m) with the signed coupling; Table II's 400 with the printed one
    coupling: str = "signed"
    boundary_layer: tuple = (0.1, 0.2)  # of sat(s / phi); 0 means sgn
    integral_limit: tuple = (0.5, 0.5)  # |int e_rho| in m s, |int e_th1| in rad s (anti-windup)
    robust: str = "corrected"
    L: tuple = (1.0, 1.0)  # l1, l2
    k: tuple = (0.02, 0.0, 0.005, 0.005)  # adaptation gains k0..k3
    beta_init: tuple = (0.0, 0.0, 0.0, 0.0)
    beta_max: float = 0.3  # cap on each beta_hat (N, N m: of the order of the load uncertainty)
    leakage: float = 0.1  # sigma of beta_hat' = k |w| phi - sigma beta_hat, 1/s
    dead_zone: float = 0.02  # no adaptation while |s| is below this
    robust_boundary_layer: float = 0.1
    k_h: tuple = (0.5, 1.0)  # adaptation gains of the uncertainty estimate h_hat (acceleration units)
    h_max: tuple = (1.0, 5.0)  # caps on |h_hat|: m/s^2 (z1 channel), rad/s^2 (z2 channel)

    def __post_init__(self):
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, (list, tuple)):
                object.__setattr__(self, f.name, tuple(float(v) for v in value))
        sizes = {
            "lambdas": 4,
            "kappa": 2,
            "zeta": 2,
            "boundary_layer": 2,
            "integral_limit": 2,
            "L": 2,
            "k": 4,
            "beta_init": 4,
            "k_h": 2,
            "h_max": 2,
        }
        for name, n in sizes.items():
            value = getattr(self, name)
            if len(value) != n or not all(v >= 0 for v in value):  # NaN fails too; inf means "no limit"
                raise ValueError(f"controller.{name} must be {n} numbers >= 0, got {value!r}")
        for name in ("gamma", "beta_max", "leakage", "dead_zone", "robust_boundary_layer"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and value >= 0 and not math.isnan(value)):
                raise ValueError(f"controller.{name} must be a number >= 0, got {value!r}")
        if self.coupling not in COUPLINGS:
            raise ValueError(f"controller.coupling must be one of {', '.join(COUPLINGS)}, got {self.coupling!r}")
        if self.robust not in ROBUST_MODES:
            raise ValueError(f"controller.robust must be one of {', '.join(ROBUST_MODES)}, got {self.robust!r}")

    def with_(self, **changes) -> SMCConfig:
        return replace(self, **changes)

    def to_dict(self) -> dict:
        return asdict(self)


# Table II, with the printed coupling, sgn, and the printed (38)-(42).
TABLE_II = SMCConfig(
    lambdas=(400.0,) * 4,
    kappa=(25.0, 15.0),
    zeta=(25.0, 15.0),
    gamma=400.0,
    coupling="paper",
    boundary_layer=(0.0, 0.0),
    integral_limit=(math.inf, math.inf),
    robust="paper",
    L=(10.0, 5.0),
    k=(12.0,) * 4,
    beta_max=math.inf,
    leakage=0.0,
    dead_zone=0.0,
    k_h=(0.0, 0.0),
)

PRESETS = {
    "robust": SMCConfig(),
    "smc": SMCConfig(robust="none"),
    "paper": TABLE_II,
    "paper_smc": TABLE_II.with_(robust="none"),
}


@dataclass
class _Memory:
    int_rho: float = 0.0
    int_th: float = 0.0
    beta: np.ndarray = field(default_factory=lambda: np.zeros(4))
    h_hat: np.ndarray = field(default_factory=lambda: np.zeros(2))  # M0^-1 h estimate


class SlidingModeController(Controller):
    """`smc`, `robust` and the `paper` presets: one class, the robust term chosen by config."""

    def __init__(self, model, origin=(-1.0, 0.0), config: SMCConfig | None = None, name: str = "robust"):
        super().__init__(model, origin)
        self.config = config or PRESETS["robust"]
        self.name = name
        self.reset()

    def reset(self):
        self._mem = _Memory(beta=np.array(self.config.beta_init, dtype=float))

    def step(self, obs, velocity, ref, dt):
        cfg, mem = self.config, self._mem
        st = polar_state(self.model, obs, velocity, ref, self.origin)
        l1, l2, l3, l4 = cfg.lambdas
        if cfg.coupling == "signed":
            coupling, d_coupling = cfg.gamma * st.lateral, cfg.gamma * st.d_lateral
        else:  # printed (17)-(18): gamma sgn(e_th1) |e_phi|
            sgn_th = math.copysign(1.0, st.e_th) if st.e_th else 0.0
            sgn_phi = math.copysign(1.0, st.e_phi) if st.e_phi else 0.0
            coupling, d_coupling = cfg.gamma * sgn_th * abs(st.e_phi), cfg.gamma * sgn_th * sgn_phi * st.de_phi
        s1 = st.de_rho + l1 * st.e_rho + l2 * mem.int_rho
        s2 = st.de_th + l3 * st.e_th + l4 * mem.int_th + coupling
        sw1, sw2 = switch(s1, cfg.boundary_layer[0]), switch(s2, cfg.boundary_layer[1])
        rho_acc = -cfg.kappa[0] * s1 - cfg.zeta[0] * sw1 - l1 * st.de_rho - l2 * st.e_rho
        u2 = -cfg.kappa[1] * s2 - cfg.zeta[1] * sw2 - l3 * st.de_th - l4 * st.e_th - d_coupling  # (22)
        u = u_from_polar_accel(st, ref, rho_acc, u2)  # (21)
        z_dot_cmd = np.asarray(ref.z_dot) + u
        tau_smc = computed_torque(self.model, st, z_dot_cmd)  # (19)
        s = np.array([s1, s2])
        delta, rho_hat = np.zeros(2), 0.0
        if cfg.robust != "none":
            delta, rho_hat = self._robust(st, s, u, ref, dt)
        tau, saturated = clip_torque(self.model, tau_smc + delta, st.v1, st.w1)
        if not saturated:  # conditional integration: no wind-up while the motors are at their limit
            lim = cfg.integral_limit
            mem.int_rho = min(max(mem.int_rho + st.e_rho * dt, -lim[0]), lim[0])
            mem.int_th = min(max(mem.int_th + st.e_th * dt, -lim[1]), lim[1])
        info = {
            "s1": s1,
            "s2": s2,
            "e_rho": st.e_rho,
            "e_phi": st.e_phi,
            "e_th": st.e_th,
            "tau_smc": tau_smc,
            "delta_tau": delta,
            "rho_hat": rho_hat,
            "beta_hat": mem.beta.copy(),
            "h_hat": mem.h_hat.copy(),
            "saturated": saturated,
        }
        return tau, info

    def _regressors(self, st, ref):
        """phi_j of (34): 1, |q|, |z| |J_dot|, |z|^2."""
        q_dot = self.model.qdot(st.q, st.z)
        # Euclidean (Frobenius) norms as math.hypot: np.linalg.norm's per-call cost was a tenth of the step
        jdot = math.hypot(*self.model.J_dot(st.q, q_dot).ravel().tolist())
        zn = math.hypot(*st.z.tolist())
        return np.array([1.0, math.hypot(*st.q.tolist()), zn * jdot, zn * zn])

    def _robust(self, st, s, u, ref, dt):
        cfg, mem = self.config, self._mem
        M_bar, _ = self.model.reduced_terms(st.q, st.z)
        (m11, m12), (_, m22) = M_bar
        det = m11 * m22 - m12 * m12
        M_inv = np.array([[m22, -m12], [-m12, m11]]) / det  # symmetric
        B_bar = self.model.B_bar(st.q)
        L = np.asarray(cfg.L)
        phi = self._regressors(st, ref)
        rho_hat = float(mem.beta @ phi)
        if cfg.robust == "paper":
            eps = st.z - np.asarray(ref.z)  # grad V2 = eps (45)
            n_eps = math.hypot(eps[0], eps[1])
            gain = n_eps * float(np.linalg.norm(L[:, None] * M_inv, 2))
            a = B_bar.T @ (M_inv @ (L * eps))
            na2 = float(a @ a)
            delta = np.zeros(2)
            if n_eps > 0 and na2 > 0:
                nu = -float((L * eps) @ u) - gain * rho_hat
                delta = a * nu / na2  # (38)
            rate = np.asarray(cfg.k) * gain * phi  # (39)-(42), as derivatives
        else:
            DLs = np.array([st.ca / st.c12, 1.0]) * L * s
            w = M_inv @ DLs
            a = B_bar.T @ w
            nw, na = math.hypot(w[0], w[1]), math.hypot(a[0], a[1])
            delta = np.zeros(2)
            ns = math.hypot(s[0], s[1])
            if na > 0:
                # Inside the layer the term is a linear gain of about |M0^-1| rho_hat / layer on s;
                # the layer widens so that gain times the period stays small (stable at 10 Hz).
                layer = max(cfg.robust_boundary_layer, LAYER_FACTOR * math.hypot(*M_inv.ravel().tolist()) * rho_hat * dt)
                scale = min(1.0, ns / layer) if layer > 0 else 1.0
                delta = -(a / na) * (nw / na) * rho_hat * scale
            adapt = ns > cfg.dead_zone
            rate = np.asarray(cfg.k) * (nw * phi if adapt else 0.0) - cfg.leakage * mem.beta
            # the slowly varying part of the uncertainty, as an acceleration: h_hat ~ M0^-1 h
            delta = delta - self.model.torque_for(st.q, M_bar @ mem.h_hat)
            dh = np.asarray(cfg.k_h) * (DLs if adapt else 0.0) - cfg.leakage * mem.h_hat
            mem.h_hat = np.clip(mem.h_hat + dt * dh, -np.asarray(cfg.h_max), np.asarray(cfg.h_max))
        mem.beta = np.clip(mem.beta + dt * rate, 0.0, cfg.beta_max)
        return delta, rho_hat
