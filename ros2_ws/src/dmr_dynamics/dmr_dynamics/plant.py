"""The simulated robot: (6) and (9) integrated by fixed-step RK4 under a zero-order-hold input.

The plant runs on the *true* parameters; controllers and the estimator use nominal ones. Real
robots differ from the model in ways the paper does not model; each is a named effect here so a
scenario can switch it on (all off by default):

* ``tau_d``: bounded input disturbance, N m per wheel: tau_d sin(2 pi f t + phase_wheel).
* ``viscous_friction`` (N m s/rad) and ``coulomb_friction`` (N m) on each wheel's speed; the
  Coulomb term is smoothed by tanh(omega / 0.1 rad/s) so that RK4 stays well behaved.
* ``motor_deadband`` (V): |V| below it gives no torque, above it the excess drives the motor.
* ``actuation_delay`` (s): a command takes effect that long after it is given.
* ``motor_gain_spread``: right/left motor gains a (1 +- spread / 2), e.g. 0.1 for 10 %.

Wheel torque from voltage is the DC motor model tau = a V - c omega_wheel (NOTES.md).

Faults of the robot (scenario `faults:`, PLANT_FAULTS), for `duration` s from `at`:

* `wheel_slip` {wheel, slip}: the wheel passes on only (1 - slip) of its motor's torque.
* `stall` {wheel}: the motor gives no torque (a dead motor; the wheel still turns freely).
* `battery_sag` {to}: both motor gains fall linearly to `to` times nominal over `duration`,
  and stay there.
* `push` {dv, dw}: an impulse at `at`: v1 and w1 jump by dv (m/s) and dw (rad/s).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import asdict, dataclass, fields

import numpy as np

from .faults import Fault
from .model import COULOMB_SMOOTHING, DMRModel, DMRParams, check_fields

WHEEL_CHOICES = ("right", "left", "both")


@dataclass(frozen=True)
class _OnWheel(Fault):
    wheel: str = "right"  # right | left | both

    def __post_init__(self):
        super().__post_init__()
        self._choice("wheel", WHEEL_CHOICES)

    def gain(self, t, wheel):
        hit = self.active(t) and self.wheel in ("both", ("right", "left")[wheel])
        return 1.0 - self.loss if hit else 1.0

    @property
    def loss(self) -> float:
        """Share of the motor's torque lost while active (a stall: all of it)."""
        return 1.0


@dataclass(frozen=True)
class WheelSlip(_OnWheel):
    slip: float = 0.5
    TYPE = "wheel_slip"

    def __post_init__(self):
        super().__post_init__()
        self._at_most("slip", 1.0)

    @property
    def loss(self) -> float:
        return self.slip


@dataclass(frozen=True)
class Stall(_OnWheel):
    TYPE = "stall"


@dataclass(frozen=True)
class BatterySag(Fault):
    to: float = 0.6  # of the nominal motor gain
    TYPE = "battery_sag"

    def __post_init__(self):
        super().__post_init__()
        self._at_most("to", 1.0)

    def gain(self, t, wheel):
        if t < self.at:
            return 1.0
        share = 1.0 if self.duration <= 0 else min((t - self.at) / self.duration, 1.0)
        return 1.0 - share * (1.0 - self.to)


@dataclass(frozen=True)
class Push(Fault):
    dv: float = 0.2  # m/s
    dw: float = 0.0  # rad/s
    TYPE = "push"

    def __post_init__(self):  # dv, dw may be negative
        if not all(isinstance(v, (int, float)) and math.isfinite(v) for v in (self.at, self.duration, self.dv, self.dw)):
            raise ValueError(f"fault 'push': at, duration, dv, dw must be finite numbers, got {self!r}")
        if self.at < 0:
            raise ValueError(f"fault 'push': 'at' must be >= 0, got {self.at!r}")


PLANT_FAULTS = {c.TYPE: c for c in (WheelSlip, Stall, BatterySag, Push)}


@dataclass(frozen=True)
class PlantEffects:
    """Unmodelled effects of the true plant (all SI; zero means absent)."""

    tau_d: float = 0.0
    tau_d_frequency: float = 0.5  # Hz
    viscous_friction: float = 0.0
    coulomb_friction: float = 0.0
    motor_deadband: float = 0.0
    actuation_delay: float = 0.0
    motor_gain_spread: float = 0.0

    def __post_init__(self):
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ValueError(f"plant.{f.name} must be a finite number, got {value!r}")
            if value < 0:
                raise ValueError(f"plant.{f.name} must be >= 0, got {value!r}")
            object.__setattr__(self, f.name, float(value))
        if self.motor_gain_spread >= 2:
            raise ValueError(f"plant.motor_gain_spread must be < 2, got {self.motor_gain_spread!r}")

    @classmethod
    def from_dict(cls, values: dict) -> PlantEffects:
        check_fields(cls, values, "unknown plant effect(s)")
        return cls(**values)

    def to_dict(self) -> dict:
        return asdict(self)


def rk4_step(model: DMRModel, q, z, tau, dt):
    """One RK4 step of q_dot = J(q) z (6), z_dot = (9).

    tau is a constant torque pair, or a function tau(q, z) evaluated at every stage (state-
    dependent torques such as back-EMF and friction).
    """
    torque = tau if callable(tau) else (lambda _q, _z: tau)

    def f(q_, z_):
        return model.qdot(q_, z_), np.asarray(model.zdot(q_, z_, torque(q_, z_)))

    k1q, k1z = f(q, z)
    k2q, k2z = f(q + 0.5 * dt * k1q, z + 0.5 * dt * k1z)
    k3q, k3z = f(q + 0.5 * dt * k2q, z + 0.5 * dt * k2z)
    k4q, k4z = f(q + dt * k3q, z + dt * k3z)
    return (
        q + dt / 6.0 * (k1q + 2 * k2q + 2 * k3q + k4q),
        z + dt / 6.0 * (k1z + 2 * k2z + 2 * k3z + k4z),
    )


class Plant:
    """True robot: voltages in, state out. Voltages are held constant over each call of step()."""

    def __init__(
        self,
        params: DMRParams | None = None,
        effects: PlantEffects | None = None,
        q0=(0.0, 0.0, 0.0, 0.0),
        z0=(0.0, 0.0),
        substep: float = 0.002,
        disturbance_phase=(0.0, math.pi / 2),
        faults=(),
        compiled: bool = True,
    ):
        if not (substep > 0 and math.isfinite(substep)):
            raise ValueError(f"substep must be a positive number of seconds, got {substep!r}")
        self.params = params or DMRParams()
        self.effects = effects or PlantEffects()
        self.model = DMRModel(self.params)
        self.substep = float(substep)
        self.compiled = compiled  # numba's kernel for the sub-steps (DMRModel.integrate_path), else floats
        self.q = np.array(q0, dtype=float)
        self.z = np.array(z0, dtype=float)
        self.t = 0.0
        p, e = self.params, self.effects
        self._gain = (p.motor_gain * (1 + e.motor_gain_spread / 2), p.motor_gain * (1 - e.motor_gain_spread / 2))
        self._phase = disturbance_phase
        # Commands waiting for the actuation delay: (time given, (V_R, V_L)).
        self._pending: deque = deque()
        self._applied = np.zeros(2)
        self._damping = p.motor_damping + e.viscous_friction  # speed-proportional torque loss per wheel
        self._coulomb = e.coulomb_friction
        self.faults = tuple(faults)
        self._gain_faults = [f for f in self.faults if hasattr(f, "gain")]
        self._pushes = sorted((f for f in self.faults if isinstance(f, Push)), key=lambda f: f.at)

    @property
    def applied_voltage(self) -> np.ndarray:
        """Voltages acting on the motors now (after delay, before deadband)."""
        return self._applied.copy()

    def wheel_torque(self, q, z, voltage, t):
        """Torque (tau_R, tau_L) on the wheels from the motors, friction and disturbance."""
        return self._wheel_torque(self.model.wheel_speeds(q, z), voltage, t)

    def _wheel_torque(self, wheel_speed, voltage, t):
        p, e = self.params, self.effects
        out = []
        for i in (0, 1):
            V = max(-p.voltage_limit, min(p.voltage_limit, float(voltage[i])))
            w = wheel_speed[i]
            if e.motor_deadband:
                V = math.copysign(max(abs(V) - e.motor_deadband, 0.0), V)
            gain = self._gain[i]
            for f in self._gain_faults:
                gain *= f.gain(t, i)
            tau = gain * V - p.motor_damping * w
            if e.viscous_friction or e.coulomb_friction:
                tau -= e.viscous_friction * w + e.coulomb_friction * math.tanh(w / COULOMB_SMOOTHING)
            if e.tau_d:
                tau += e.tau_d * math.sin(2 * math.pi * e.tau_d_frequency * t + self._phase[i])
            out.append(tau)
        return out

    def command(self, voltage):
        """Give a new voltage command (V_R, V_L) at the current time."""
        v = np.asarray(voltage, dtype=float)
        if v.shape != (2,) or not np.all(np.isfinite(v)):
            raise ValueError(f"voltage must be two finite numbers, got {voltage!r}")
        self._pending.append((self.t, v))

    def _update_applied(self):
        due = self.t - self.effects.actuation_delay + 1e-12
        while self._pending and self._pending[0][0] <= due:
            self._applied = self._pending.popleft()[1]

    def step(self, dt: float, voltage=None):
        """Advance by dt seconds (in sub-steps of at most `substep`), optionally commanding first."""
        if voltage is not None:
            self.command(voltage)
        n = max(1, math.ceil(dt / self.substep - 1e-9))
        h = dt / n
        while self._pushes and self._pushes[0].at < self.t + dt - 1e-9:
            self._push(self._pushes.pop(0))
        # Everything but the speed terms is constant over a sub-step: the motor drive a V (after
        # delay, clamp and deadband) and the disturbance, taken at the sub-step's middle.
        drive_right, drive_left = [], []
        for _ in range(n):
            self._update_applied()
            right, left = self._wheel_torque((0.0, 0.0), self._applied, self.t + 0.5 * h)
            drive_right.append(right)
            drive_left.append(left)
            self.t += h
        # the model's guard sees |cos(th1 - th2)| near 0 only where a stage lands there; a fast
        # fold steps over pi/2 between stages (a 1 s stall did), so the path watches its sign too
        x = self.model.integrate_path(
            (*self.q.tolist(), *self.z.tolist()), drive_right, drive_left, self._damping, self._coulomb, h, self.compiled
        )
        self.q = np.array(x[:4])
        self.z = np.array(x[4:])
        self._update_applied()
        return self.q, self.z

    def _push(self, push: Push):
        """An impulse: (v1, w1) jump by (dv, dw); z = [v1 cos(th1 - th2), w1] (7) follows."""
        c = math.cos(self.q[3] - self.q[2])
        self.z = self.z + np.array([push.dv * c, push.dw])

    def state(self) -> np.ndarray:
        """x = [x1, y1, th1, th2, x1_dot, y1_dot, th1_dot, th2_dot] of the true robot."""
        return self.model.to_state(self.q, self.z)
