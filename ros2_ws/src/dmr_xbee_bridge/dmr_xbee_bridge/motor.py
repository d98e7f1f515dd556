"""Wheel torque to wheel voltage: the inverse of the plant's DC motor model.

Per wheel the motor gives tau = a V - c omega_wheel (dmr_dynamics.model.motor_dynamics), so the voltage that
produces a wanted torque is V = (tau + c omega_wheel) / a, with omega_wheel = (v1 +- b w1) / r
the wheel speeds the torque was computed at (back-EMF compensation; switchable). The result is
clamped to +-voltage_limit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from dmr_dynamics.model import DMRParams


@dataclass(frozen=True)
class MotorMap:
    motor_gain: float  # a, N m / V
    motor_damping: float  # c, N m s / rad
    wheel_radius: float  # r, m
    half_track: float  # b, m
    voltage_limit: float  # V
    back_emf_compensation: bool = True

    @classmethod
    def from_params(cls, params: DMRParams, back_emf_compensation: bool = True) -> MotorMap:
        """The map of a robot's motor constants (DMRParams holds them once)."""
        return cls(params.motor_gain, params.motor_damping, params.r, params.b, params.voltage_limit, back_emf_compensation)

    def __post_init__(self):
        for name in ("motor_gain", "wheel_radius", "half_track", "voltage_limit"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive finite number, got {value!r}")
        if not (math.isfinite(self.motor_damping) and self.motor_damping >= 0):
            raise ValueError(f"motor_damping must be a finite number >= 0, got {self.motor_damping!r}")

    def wheel_speeds(self, v1: float, w1: float) -> tuple[float, float]:
        """(omega_R, omega_L), rad/s, of the leader's (v1, w1)."""
        return (v1 + self.half_track * w1) / self.wheel_radius, (v1 - self.half_track * w1) / self.wheel_radius

    def voltages(self, tau_right: float, tau_left: float, v1: float = 0.0, w1: float = 0.0):
        """(V_R, V_L, clamped) for the torques at the leader's (v1, w1); see voltages_at."""
        return self.voltages_at(tau_right, tau_left, *self.wheel_speeds(v1, w1))

    def voltages_at(self, tau_right: float, tau_left: float, omega_right: float = 0.0, omega_left: float = 0.0):
        """(V_R, V_L, clamped): the voltages for the torques at these wheel speeds; clamped is True
        if either hit the limit.

        Finite input is assumed; the bridge rejects NaN or infinite commands before calling this.
        """
        vr, vl = tau_right / self.motor_gain, tau_left / self.motor_gain
        if self.back_emf_compensation:
            k = self.motor_damping / self.motor_gain
            vr += k * omega_right
            vl += k * omega_left
        lim = self.voltage_limit
        clamped = abs(vr) > lim or abs(vl) > lim
        return max(-lim, min(lim, vr)), max(-lim, min(lim, vl)), clamped
