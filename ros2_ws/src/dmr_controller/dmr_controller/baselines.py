"""Baseline controllers of Table IV: PID and PD on the SMC's errors, and a Lyapunov-based
kinematic law (Kanayama et al.) with computed torque (Fierro and Lewis), standing for [33].

PID/PD command the same error accelerations the SMC shapes (e_rho'' and e_th1'', with the signed
lateral coupling on e_th1) and go through the same torque computation (19).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields

import numpy as np

from .base import Controller, clip_torque, computed_torque, polar_state, u_from_polar_accel, wrap


def _validated(obj, prefix):
    for f in fields(obj):
        value = getattr(obj, f.name)
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
            raise ValueError(f"{prefix}.{f.name} must be a finite number >= 0, got {value!r}")


@dataclass(frozen=True)
class PIDConfig:
    kp_rho: float = 1.5
    kd_rho: float = 2.0
    ki_rho: float = 0.1
    kp_th: float = 4.0
    kd_th: float = 3.0
    ki_th: float = 0.1
    k_lateral: float = 6.0  # 1/(m s^2) on the signed lateral error
    integral_limit: float = 0.5

    def __post_init__(self):
        _validated(self, "controller")

    def to_dict(self):
        return asdict(self)


class PIDController(Controller):
    def __init__(self, model, origin=(-1.0, 0.0), config: PIDConfig | None = None, derivative_only=False):
        super().__init__(model, origin)
        self.config = config or PIDConfig()
        self.integral = not derivative_only
        self.name = "pd" if derivative_only else "pid"
        self.reset()

    def reset(self):
        self._int_rho = self._int_th = 0.0

    def step(self, obs, velocity, ref, dt):
        c = self.config
        st = polar_state(self.model, obs, velocity, ref, self.origin)
        rho_acc = -c.kp_rho * st.e_rho - c.kd_rho * st.de_rho
        th_acc = -c.kp_th * st.e_th - c.kd_th * st.de_th - c.k_lateral * st.lateral
        if self.integral:
            rho_acc -= c.ki_rho * self._int_rho
            th_acc -= c.ki_th * self._int_th
        u = u_from_polar_accel(st, ref, rho_acc, th_acc)
        tau, saturated = clip_torque(self.model, computed_torque(self.model, st, np.asarray(ref.z_dot) + u), st.v1, st.w1)
        if self.integral and not saturated:
            lim = c.integral_limit
            self._int_rho = min(max(self._int_rho + st.e_rho * dt, -lim), lim)
            self._int_th = min(max(self._int_th + st.e_th * dt, -lim), lim)
        return tau, {"e_rho": st.e_rho, "e_th": st.e_th, "saturated": saturated}


@dataclass(frozen=True)
class LyapunovConfig:
    k_x: float = 1.0  # 1/s
    k_y: float = 8.0  # 1/m^2
    k_th: float = 3.0  # 1/m
    k_v: float = 4.0  # 1/s: velocity-loop gain of the computed torque

    def __post_init__(self):
        _validated(self, "controller")

    def to_dict(self):
        return asdict(self)


class LyapunovController(Controller):
    """v_c = v_r cos e_th + K_x e_x, w_c = w_r + v_r (K_y e_y + K_th sin e_th), errors in the
    leader's frame; then tau = B_bar^-1 [V_bar z + M_bar (z_c' + K_v (z_c - z))]."""

    name = "lyapunov"

    def __init__(self, model, origin=(-1.0, 0.0), config: LyapunovConfig | None = None):
        super().__init__(model, origin)
        self.config = config or LyapunovConfig()
        self.reset()

    def reset(self):
        self._last_zc = None

    def step(self, obs, velocity, ref, dt):
        c = self.config
        st = polar_state(self.model, obs, velocity, ref, self.origin)
        x1, y1, th1 = obs.leader
        dx, dy = ref.x - x1, ref.y - y1
        e_x = math.cos(th1) * dx + math.sin(th1) * dy
        e_y = -math.sin(th1) * dx + math.cos(th1) * dy
        e_th = wrap(ref.th1 - th1)
        v_c = ref.v1 * math.cos(e_th) + c.k_x * e_x
        w_c = ref.w1 + ref.v1 * (c.k_y * e_y + c.k_th * math.sin(e_th))
        z_c = np.array([v_c * st.c12, w_c])
        z_c_dot = np.asarray(ref.z_dot) if self._last_zc is None else (z_c - self._last_zc) / dt
        self._last_zc = z_c
        z_dot_cmd = z_c_dot + c.k_v * (z_c - st.z)
        tau, saturated = clip_torque(self.model, computed_torque(self.model, st, z_dot_cmd), st.v1, st.w1)
        return tau, {"e_x": e_x, "e_y": e_y, "e_th": e_th, "saturated": saturated}
