"""The docked-mobile-robot (DMR) model of Section II of the paper.

Symbols follow Table I. Generalised coordinates q = [x2, y2, th2, th1] (follower centre of mass,
follower heading, leader heading), quasi-velocities z = [v1 cos(th1 - th2), w1] (7), wheel
torques tau = [tau_R, tau_L]. d1 = d2 = 0 as the paper assumes.

Two misprints of the paper are corrected here (../shared/paper/NOTES.md, tests prove both):

* B(q), eq. (6): rows 3 and 4 are swapped in print. The virtual work of the wheel forces
  (tau_R + tau_L)/r along the leader heading and the yaw moment b (tau_R - tau_L)/r gives
  B = (1/r) [[c1, c1], [s1, s1], [h2 s12, h2 s12], [b, -b]], so that
  B_bar = J^T B = (1/r) [[1/c12, 1/c12], [b, -b]].
* a44 = I1 + h1^2 (m1 + mo1), not I1 + h1 h2 (m1 + mo1) (kinetic energy of the leader).

The matrix methods (`M`, `V`, `B`, `A`, `J`, `J_dot`, `M_bar`, `V_bar`, `B_bar`) are the
paper's, literally. `zdot` evaluates (9) in closed form, in the frame that rotates with the
follower (the reduced dynamics are invariant under rotations of the world frame, so they depend
only on th1 - th2); `zdot_batch` is the same closed form over arrays. Both are checked against
the matrix form in the tests.
"""

from __future__ import annotations

import functools
import math
import types
from dataclasses import asdict, dataclass, fields, replace
from typing import NamedTuple

import numpy as np

# |cos(th1 - th2)| below this is treated as jack-knife (Assumption 1): M_bar is unbounded there.
JACKKNIFE_COS_MIN = 1e-3
# rad/s: Coulomb friction c sign(omega) is smoothed to c tanh(omega / this), so that RK4 stays well behaved
COULOMB_SMOOTHING = 0.1


class JackknifeError(ValueError):
    """The state is at (or numerically at) the jack-knife singularity |th1 - th2| = pi/2."""


def check_fields(cls, values: dict, what: str):
    """ValueError naming the keys of `values` that are not fields of the dataclass `cls`."""
    known = {f.name for f in fields(cls)}
    unknown = sorted(set(values) - known)
    if unknown:
        raise ValueError(f"{what}: {', '.join(unknown)}; known: {', '.join(sorted(known))}")


@dataclass(frozen=True)
class DMRParams:
    """Physical parameters (Table II defaults; r and the motor constants are not in the paper).

    Lengths in m, masses in kg, inertias in kg m^2. The motor of each wheel is the DC gear motor
    model tau = motor_gain * V - motor_damping * omega_wheel (NOTES.md: 6 V Pololu 75:1 micro
    metal gearmotor); voltages are limited to +-voltage_limit.
    """

    b: float = 0.085  # half the wheel separation of the leader
    r: float = 0.035  # wheel radius
    h1: float = 0.05  # joint to leader centre of mass (0 is allowed: the unmodeled-dynamics model)
    h2: float = 0.05  # joint to follower centre of mass
    m1: float = 0.65
    m2: float = 0.55
    mo1: float = 0.05  # docking link mass carried by the leader
    mo2: float = 0.05  # docking link mass carried by the follower
    I1: float = 0.0026
    I2: float = 0.0026
    motor_gain: float = 0.016  # a, N m / V (stall torque per volt)
    motor_damping: float = 0.002  # c, N m s / rad (stall torque / no-load speed)
    voltage_limit: float = 5.0  # V

    # Fields that may be zero: h1 = 0 is the paper's unmodeled-dynamics nominal model.
    _NON_NEGATIVE = ("h1", "mo1", "mo2", "motor_damping")

    def __post_init__(self):
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise TypeError(f"DMRParams.{f.name} must be a number, got {value!r}")
            if not math.isfinite(value):
                raise ValueError(f"DMRParams.{f.name} must be finite, got {value!r}")
            if f.name in self._NON_NEGATIVE:
                if value < 0:
                    raise ValueError(f"DMRParams.{f.name} must be >= 0, got {value!r}")
            elif value <= 0:
                raise ValueError(f"DMRParams.{f.name} must be > 0, got {value!r}")
            object.__setattr__(self, f.name, float(value))

    @classmethod
    def from_dict(cls, values: dict) -> DMRParams:
        """Build from a mapping (e.g. a YAML section); unknown keys are errors naming the key."""
        check_fields(cls, values, "unknown DMRParams field(s)")
        return cls(**values)

    def to_dict(self) -> dict:
        return asdict(self)

    def with_(self, **changes) -> DMRParams:
        return replace(self, **changes)

    @property
    def leader_mass(self) -> float:
        """m1 + mo1: the mass that moves with the leader's centre of mass."""
        return self.m1 + self.mo1

    @property
    def follower_mass(self) -> float:
        return self.m2 + self.mo2


# The three cases of Section V as (true plant, nominal model) parameter sets.
CASES = ("nominal", "measurement_noise", "unmodeled_dynamics", "parametric_uncertainty")


def case_params(case: str, base: DMRParams | None = None) -> tuple[DMRParams, DMRParams]:
    """Return (true, nominal) parameters for one of the paper's cases.

    measurement_noise: nominal = true. unmodeled_dynamics: the model ignores the leader's hitch
    offset (nominal h1 = 0, true h1 = 0.05 m). parametric_uncertainty: the true leader is 15 %
    heavier (m1 = 1.15 x nominal).
    """
    base = base or DMRParams()
    if case in ("nominal", "measurement_noise"):
        return base, base
    if case == "unmodeled_dynamics":
        return base, base.with_(h1=0.0)
    if case == "parametric_uncertainty":
        return base.with_(m1=1.15 * base.m1), base
    raise ValueError(f"unknown case {case!r}; expected one of {', '.join(CASES)}")


def jackknife_margin(q) -> float:
    """Margin to the jack-knife (Assumption 1): pi/2 - |th1 - th2| (wrapped), in rad."""
    phi = wrap_angle(q[3] - q[2])
    return math.pi / 2 - abs(phi)


def wrap_angle(angle):
    """Angle(s) to [-pi, pi): floats stay floats, arrays stay arrays."""
    return (angle + math.pi) % (2 * math.pi) - math.pi


class DMRModel:
    """Dynamics (5)-(9) of the docked robots for one parameter set."""

    def __init__(self, params: DMRParams | None = None):
        self.params = params or DMRParams()
        p = self.params
        # Constants of the closed form, computed once.
        self._mA = p.leader_mass
        self._mB = p.follower_mass
        self._h1, self._h2, self._b, self._r = p.h1, p.h2, p.b, p.r
        self._I1, self._I2 = p.I1, p.I2
        mA, mB = p.leader_mass, p.follower_mass
        g = p.I2 / p.h2**2
        self._k = _Constants(
            h1=p.h1,
            h2=p.h2,
            ih2=1.0 / p.h2,
            ir=1.0 / p.r,
            b=p.b,
            b_r=p.b / p.r,
            mA=mA,
            mB=mB,
            g=g,
            mB_g=mB - g,
            a11=mA + mB,
            a33=p.I2 + p.h2**2 * mA,
            mAh2=mA * p.h2,
            I1=p.I1,
        )

    # ----------------------------------------------------------------- matrices of the paper
    def M(self, q):
        """Inertia matrix M(q) of (5), with a44 corrected to I1 + h1^2 (m1 + mo1)."""
        _, _, th2, th1 = q
        p, mA = self.params, self._mA
        c1, s1, c2, s2 = math.cos(th1), math.sin(th1), math.cos(th2), math.sin(th2)
        c12 = math.cos(th1 - th2)
        a11 = mA + self._mB
        a13, a14 = -p.h2 * mA * s2, -p.h1 * mA * s1
        a23, a24 = p.h2 * mA * c2, p.h1 * mA * c1
        a33, a44 = p.I2 + p.h2**2 * mA, p.I1 + p.h1**2 * mA
        a34 = p.h1 * p.h2 * mA * c12
        return np.array(
            [
                [a11, 0.0, a13, a14],
                [0.0, a11, a23, a24],
                [a13, a23, a33, a34],
                [a14, a24, a34, a44],
            ]
        )

    def V(self, q, q_dot):
        """Centrifugal and Coriolis matrix V(q, q_dot) of (5), as printed."""
        _, _, th2, th1 = q
        th2d, th1d = q_dot[2], q_dot[3]
        p, mA = self.params, self._mA
        c1, s1, c2, s2 = math.cos(th1), math.sin(th1), math.cos(th2), math.sin(th2)
        s12 = math.sin(th1 - th2)
        k = p.h1 * p.h2 * mA
        return np.array(
            [
                [0.0, 0.0, -p.h2 * mA * c2 * th2d, -p.h1 * mA * c1 * th1d],
                [0.0, 0.0, -p.h2 * mA * s2 * th2d, -p.h1 * mA * s1 * th1d],
                [0.0, 0.0, 0.0, -k * s12 * th1d],
                [0.0, 0.0, k * s12 * th2d, 0.0],
            ]
        )

    def B(self, q):
        """Input matrix B(q) of (5) with the rows for th2 and th1 in the physically right order."""
        _, _, th2, th1 = q
        p = self.params
        c1, s1 = math.cos(th1), math.sin(th1)
        hs = p.h2 * math.sin(th1 - th2)
        return np.array([[c1, c1], [s1, s1], [hs, hs], [p.b, -p.b]]) / p.r

    def A(self, q):
        """Nonholonomic constraint matrix A(q) of (4)-(5): A(q) q_dot = 0."""
        _, _, th2, th1 = q
        p = self.params
        c1, s1, c2, s2 = math.cos(th1), math.sin(th1), math.cos(th2), math.sin(th2)
        return np.array(
            [
                [s1, -c1, -p.h2 * math.cos(th1 - th2), -p.h1],
                [s2, -c2, 0.0, 0.0],
            ]
        )

    def J(self, q):
        """J(q) of (8): q_dot = J(q) z (6). Raises JackknifeError where tan(th1 - th2) blows up."""
        _, _, th2, th1 = q
        p = self.params
        c12 = self._cos12(th1 - th2)
        s12 = math.sin(th1 - th2)
        c2, s2 = math.cos(th2), math.sin(th2)
        return np.array(
            [
                [c2, p.h1 * c2 * s12],
                [s2, p.h1 * s2 * s12],
                [s12 / c12 / p.h2, -p.h1 / p.h2 * c12],
                [0.0, 1.0],
            ]
        )

    def J_dot(self, q, q_dot):
        """Time derivative of J(q) along q_dot."""
        _, _, th2, th1 = q
        th2d, th1d = q_dot[2], q_dot[3]
        p = self.params
        c12 = self._cos12(th1 - th2)
        s12 = math.sin(th1 - th2)
        c2, s2 = math.cos(th2), math.sin(th2)
        phid = th1d - th2d
        return np.array(
            [
                [-s2 * th2d, p.h1 * (-s2 * th2d * s12 + c2 * c12 * phid)],
                [c2 * th2d, p.h1 * (c2 * th2d * s12 + s2 * c12 * phid)],
                [phid / (p.h2 * c12**2), p.h1 / p.h2 * s12 * phid],
                [0.0, 0.0],
            ]
        )

    def M_bar(self, q):
        """Reduced inertia J^T M J of (9)."""
        J = self.J(q)
        return J.T @ self.M(q) @ J

    def V_bar(self, q, q_dot):
        """Reduced Coriolis matrix J^T (M J_dot + V J) of (9)."""
        J = self.J(q)
        return J.T @ (self.M(q) @ self.J_dot(q, q_dot) + self.V(q, q_dot) @ J)

    def B_bar(self, q):
        """Reduced input matrix J^T B = (1/r) [[1/c12, 1/c12], [b, -b]]."""
        _, _, th2, th1 = q
        c12 = self._cos12(th1 - th2)
        p = self.params
        return np.array([[1.0 / c12, 1.0 / c12], [p.b, -p.b]]) / p.r

    # ----------------------------------------------------------------- kinematics
    def qdot(self, q, z):
        """q_dot = J(q) z, eq. (6)."""
        _, _, th2, th1 = q
        z1, z2 = z
        c12 = self._cos12(th1 - th2)
        s12 = math.sin(th1 - th2)
        v2 = z1 + self._h1 * s12 * z2  # follower speed, (3)
        return np.array(
            [
                v2 * math.cos(th2),
                v2 * math.sin(th2),
                (z1 * s12 / c12 - self._h1 * c12 * z2) / self._h2,
                z2,
            ]
        )

    def leader_pose(self, q):
        """(x1, y1, th1) from (1)-(2); q four floats, or four arrays of N states."""
        x2, y2, th2, th1 = q
        return (ARRAY if isinstance(th1, np.ndarray) else SCALAR).leader_pose(x2, y2, th2, th1, self._k)

    def q_from_leader_pose(self, x1, y1, th1, th2):
        """q = (x2, y2, th2, th1) from the leader's pose and the follower's heading, (1)-(2);
        floats, or arrays of N states."""
        return (ARRAY if isinstance(th1, np.ndarray) else SCALAR).q_from_leader_pose(x1, y1, th1, th2, self._k)

    def leader_velocity(self, q, z):
        """(v1, w1) from z: v1 = z1 / cos(th1 - th2), w1 = z2."""
        return z[0] / self._cos12(q[3] - q[2]), z[1]

    def z_from_velocity(self, q, v1, w1):
        """z = [v1 cos(th1 - th2), w1], eq. (7)."""
        return np.array([v1 * math.cos(q[3] - q[2]), w1])

    def wheel_speeds(self, q, z):
        """Wheel angular speeds (omega_R, omega_L) in rad/s of the state (q, z)."""
        return self.wheel_speeds_of(*self.leader_velocity(q, z))

    def wheel_speeds_of(self, v1, w1):
        """Wheel angular speeds (omega_R, omega_L) in rad/s from the leader's v1, w1."""
        return (v1 + self._b * w1) / self._r, (v1 - self._b * w1) / self._r

    def torque_limits(self, v1: float, w1: float):
        """((min, max) for tau_R, (min, max) for tau_L) that +-voltage_limit can give at this speed,
        from the DC motor model tau = a V - c omega_wheel."""
        p = self.params
        out = []
        for omega in self.wheel_speeds_of(v1, w1):
            back = p.motor_damping * omega
            out.append((-p.motor_gain * p.voltage_limit - back, p.motor_gain * p.voltage_limit - back))
        return tuple(out)

    def to_state(self, q, z):
        """x = [x1, y1, th1, th2, x1_dot, y1_dot, th1_dot, th2_dot] (Section IV) from (q, z)."""
        x1, y1, th1 = self.leader_pose(q)
        v1, w1 = self.leader_velocity(q, z)
        th2d = self.qdot(q, z)[2]
        return np.array([x1, y1, th1, q[2], v1 * math.cos(th1), v1 * math.sin(th1), w1, th2d])

    def from_state(self, x):
        """(q, z) from x. The leader velocity is projected on its heading (no lateral slip)."""
        x1, y1, th1, th2, x1d, y1d, th1d, _ = x
        q = np.array(self.q_from_leader_pose(x1, y1, th1, th2))
        v1 = x1d * math.cos(th1) + y1d * math.sin(th1)
        return q, np.array([v1 * math.cos(th1 - th2), th1d])

    # ----------------------------------------------------------------- dynamics (9)
    def zdot(self, q, z, tau):
        """z_dot = M_bar^-1 (-V_bar z + B_bar tau), eq. (9), in closed form.

        Evaluated in the follower frame (th2 = 0, th1 = th1 - th2): J, J_dot, M and V J z there
        reduce to a few scalars. Equal to the matrix form to rounding (see the tests).
        """
        return self._zdot_closed(q[3] - q[2], z[0], z[1], tau[0], tau[1], math, check=True)

    def zdot_batch(self, q, z, tau):
        """Vectorised (9) for N states: q (N, 4), z (N, 2), tau (N, 2) or (2,); returns (N, 2)."""
        q = np.asarray(q, dtype=float)
        z = np.asarray(z, dtype=float)
        tau = np.asarray(tau, dtype=float)
        if tau.ndim == 1:
            tR, tL = tau[0], tau[1]
        else:
            tR, tL = tau[:, 0], tau[:, 1]
        out = np.empty_like(z)
        out[:, 0], out[:, 1] = self._zdot_closed(q[:, 3] - q[:, 2], z[:, 0], z[:, 1], tR, tL, np, check=True)
        return out

    def motor_dynamics(self, x, drive, damping: float, coulomb: float = 0.0, check: bool = True):
        """d/dt of x = (x2, y2, th2, th1, z1, z2): q_dot = J(q) z (6) and z_dot = (9), with the
        wheel torques of the DC motor law tau_i = drive_i - damping omega_i - coulomb
        tanh(omega_i / COULOMB_SMOOTHING) at the wheel speeds omega = (v1 +- b w1) / r.

        `drive` is what does not depend on the speed (a V, plus any disturbance): a pair of
        floats, or a pair of arrays for a batch. x is six floats (the plant's hot loop: plain
        floats, math) or six arrays of N states (the particle filter's reference path: numpy);
        returns the same kind. `damping` is c plus any viscous friction. check=False leaves a
        state at the jack-knife to produce inf/NaN (the filter weights such particles out)
        instead of raising.
        """
        _, _, th2, th1, z1, z2 = x
        closed = SCALAR if isinstance(z1, float) else ARRAY
        if check:
            self._check_cos(closed.xp.cos(th1 - th2), th1 - th2)
        return closed.motor_rates(th2, th1, z1, z2, drive[0], drive[1], damping, coulomb, self._k)

    def integrate(self, x, drive, damping: float, h: float, substeps: int):
        """`substeps` RK4 steps of h of motor_dynamics (coulomb 0, unchecked) for N states at once,
        in numpy over the batch: x (6, N), drive (2, N); returns the new (6, N). The reference of
        propagate_poses's kernel."""
        with np.errstate(all="ignore"):  # a state that diverges becomes non-finite (the caller weights it out)
            for _ in range(substeps):
                x = x + np.stack(ARRAY.rk4_once(x[2], x[3], x[4], x[5], drive[0], drive[1], damping, 0.0, h, self._k)[:6])
        return x

    def propagate_poses(self, pose, offsets, z, drive, damping: float, h: float, substeps: int, compiled: bool = True):
        """N states from the leader pose `pose` (x1, y1, th1, th2) plus `offsets` (4, N) with
        z (N, 2), through `substeps` RK4 steps of h (as `integrate`, drive (2, N)), back to the
        leader's pose: (N, 6) rows (x1, y1, th1, th2, z1, z2). The particle filter's propagation;
        compiled: one kernel from the pose to the pose (`_propagate_columns`), else
        q_from_leader_pose, `integrate` and leader_pose in numpy (the reference; equal to
        rounding, see the tests)."""
        if compiled:
            dR, dL = (np.ascontiguousarray(d, dtype=float) for d in np.broadcast_arrays(drive[0], drive[1], offsets[0])[:2])
            return numba_kernels().propagate_columns(
                np.asarray(pose, dtype=float), np.ascontiguousarray(offsets, dtype=float), np.ascontiguousarray(z, dtype=float),
                dR, dL, float(damping), float(h), int(substeps), self._k,
            )  # fmt: skip
        x1, y1, th1, th2 = np.asarray(pose, dtype=float)[:, None] + offsets
        state = self.integrate(np.stack([*self.q_from_leader_pose(x1, y1, th1, th2), z[:, 0], z[:, 1]]), drive, damping, h, substeps)
        with np.errstate(all="ignore"):
            x1, y1, th1 = self.leader_pose(state[:4])
        return np.column_stack([x1, y1, th1, state[2], state[4], state[5]])

    def integrate_path(self, x, drive_right, drive_left, damping: float, coulomb: float, h: float, compiled: bool = True):
        """len(drive_right) RK4 steps of h of motor_dynamics (checked) from one state x (six
        floats), step i under the drive (drive_right[i], drive_left[i]): the plant's sub-steps.
        Returns the new state as a list; raises JackknifeError where a stage reaches the
        jack-knife or a step crosses it. compiled: numba's kernel, else plain floats (math)."""
        if compiled:
            kernel = numba_kernels().rk4_path
            drive_right, drive_left = np.asarray(drive_right, dtype=float), np.asarray(drive_left, dtype=float)
        else:
            kernel = SCALAR.rk4_path
        *out, stopped, phi = kernel(*(float(v) for v in x), drive_right, drive_left, float(damping), float(coulomb), float(h), self._k)
        if stopped == 1:
            self._check_cos(math.cos(phi), phi)  # raises, with the model's own message
        if stopped:
            raise JackknifeError(f"jack-knife (Assumption 1): th1 - th2 crossed pi/2 within a sub-step, now {phi:.4f} rad")
        return out

    def _zdot_closed(self, phi, z1, z2, tR, tL, xp, check):
        """Closed form of (9) for floats (xp=math) or arrays (xp=numpy)."""
        if check:
            self._check_cos(xp.cos(phi), phi)
        return (SCALAR if xp is math else ARRAY).zdot_closed(phi, z1, z2, tR, tL, self._k)

    def reduced_terms(self, q, z):
        """(M_bar as a 2x2 array, V_bar z) at one state, from the closed form (the controllers' (19))."""
        phi = q[3] - q[2]
        self._check_cos(math.cos(phi), phi)
        m11, m12, m22, vz1, vz2, _ = SCALAR.terms(phi, z[0], z[1], self._k)
        return np.array([[m11, m12], [m12, m22]]), np.array([vz1, vz2])

    def torque_for(self, q, f):
        """tau with B_bar tau = f, i.e. B_bar^-1 f in closed form (B_bar of (9))."""
        c = self._cos12(q[3] - q[2])
        p = self.params
        total = p.r * c * f[0]  # tau_R + tau_L
        diff = p.r * f[1] / p.b  # tau_R - tau_L
        return np.array([0.5 * (total + diff), 0.5 * (total - diff)])

    def kinetic_energy(self, q, z):
        """0.5 q_dot^T M q_dot, with q_dot = J z."""
        qd = self.qdot(q, z)
        return 0.5 * qd @ self.M(q) @ qd

    def jackknife_report(self, q):
        """Margin to jack-knife in rad (pi/2 - |th1 - th2|) and the condition number of M_bar."""
        margin = jackknife_margin(q)
        if abs(math.cos(q[3] - q[2])) < JACKKNIFE_COS_MIN:
            return {"margin": margin, "M_bar_condition": math.inf}
        return {"margin": margin, "M_bar_condition": float(np.linalg.cond(self.M_bar(q)))}

    # ----------------------------------------------------------------- guards
    @staticmethod
    def _cos12(phi):
        c = math.cos(phi)
        DMRModel._check_cos(c, phi)
        return c

    @staticmethod
    def _check_cos(c, phi):
        if isinstance(c, float):
            if abs(c) >= JACKKNIFE_COS_MIN:  # fast path for scalars (NaN fails the comparison)
                return
            if math.isnan(c):
                raise ValueError(f"non-finite state: th1 - th2 = {phi!r}")
            raise JackknifeError(
                f"jack-knife (Assumption 1): |th1 - th2| = {abs(phi):.4f} rad is at pi/2 (|cos| < {JACKKNIFE_COS_MIN}); M_bar is singular"
            )
        if np.abs(c).min() >= JACKKNIFE_COS_MIN:  # one pass; NaN fails the comparison
            return
        if np.any(np.isnan(c)):
            raise ValueError(f"non-finite state: th1 - th2 is NaN for {int(np.isnan(c).sum())} of {np.size(c)} states")
        bad = np.abs(c) < JACKKNIFE_COS_MIN
        if np.any(bad):
            where = np.flatnonzero(np.atleast_1d(bad))
            angle = float(np.atleast_1d(phi)[where[0]])
            raise JackknifeError(
                f"jack-knife (Assumption 1): |th1 - th2| = {abs(angle):.4f} rad is at pi/2 "
                f"(|cos| < {JACKKNIFE_COS_MIN}) for {where.size} of {np.size(c)} states; M_bar is singular"
            )


# ----------------------------------------------------------------- the closed form, written once
# (9) and (6) in closed form over `xp`, a module with cos / sin / tanh, bound by _bind to math
# (floats: dmr_sim's plant), to numpy (arrays: the particle filter's reference path) and, compiled
# by numba, to math again (the filter's and the library plant's kernels, `numba_kernels()`). Nothing
# in here raises (a compiled kernel cannot raise ours): _rk4_path reports where it met the
# jack-knife and DMRModel.integrate_path raises; the filter's particles just go non-finite.


class _Constants(NamedTuple):
    """Constants of the closed form, computed once per DMRModel (a NamedTuple: numba takes it)."""

    h1: float
    h2: float
    ih2: float
    ir: float
    b: float
    b_r: float
    mA: float
    mB: float
    g: float
    mB_g: float
    a11: float
    a33: float
    mAh2: float
    I1: float


def _terms(phi, z1, z2, k):
    """M_bar (m11, m12, m22), V_bar z and 1/cos(th1 - th2), in the follower frame (th2 = 0).

    There q_dot = [v2, 0, w2, w1] with follower speed v2 and yaw rates w2, w1 = z2. Written
    to keep the number of array operations small: it is the particle filter's hot path.
    """
    c = xp.cos(phi)  # noqa: F821 (bound by _bind)
    s = xp.sin(phi)  # noqa: F821
    ic = 1.0 / c
    t = s * ic
    hs = k.h1 * s
    hc = k.h1 * c
    hsz2 = hs * z2
    v2 = z1 + hsz2
    w2 = (z1 * t - hc * z2) * k.ih2
    phid = z2 - w2
    w1sq = z2 * z2
    w2sq = w2 * w2
    # J_dot z, rows x2, y2, th2 (the th1 row is zero)
    r1 = hc * phid * z2
    r2 = w2 * v2
    r3 = phid * (z1 * ic * ic + hsz2) * k.ih2
    # n = M J_dot z + V q_dot, rows x2, th2, th1 (the y2 row meets a zero row of J)
    n1 = k.a11 * r1 - k.mAh2 * w2sq - k.mA * hc * w1sq
    n3 = k.mAh2 * r2 + k.a33 * r3 - k.mAh2 * hs * w1sq
    n4 = k.mA * (hc * (r2 + k.h2 * r3) + hs * (k.h2 * w2sq - r1))
    # V_bar z = J^T n; M_bar from the kinetic energy written in z (T = z^T M_bar z / 2)
    vz1 = n1 + t * k.ih2 * n3
    vz2 = hs * n1 - hc * k.ih2 * n3 + n4
    m11 = k.mB + k.mA * ic * ic + k.g * t * t
    m12 = hs * k.mB_g
    m22 = k.mB * hs * hs + k.g * hc * hc + k.I1
    return m11, m12, m22, vz1, vz2, ic


def _zdot_closed(phi, z1, z2, tR, tL, k):
    """z_dot of (9) from the wheel torques."""
    m11, m12, m22, vz1, vz2, ic = _terms(phi, z1, z2, k)
    f1 = (tR + tL) * k.ir * ic - vz1  # B_bar tau - V_bar z
    f2 = k.b_r * (tR - tL) - vz2
    idet = 1.0 / (m11 * m22 - m12 * m12)
    return (m22 * f1 - m12 * f2) * idet, (m11 * f2 - m12 * f1) * idet


def _motor_rates(th2, th1, z1, z2, dR, dL, damping, coulomb, k):
    """DMRModel.motor_dynamics without its check: (x2_dot, y2_dot, th2_dot, th1_dot, z1_dot, z2_dot)."""
    phi = th1 - th2
    c, s = xp.cos(phi), xp.sin(phi)  # noqa: F821
    v1 = z1 / c
    wR, wL = (v1 + k.b * z2) * k.ir, (v1 - k.b * z2) * k.ir
    tR, tL = dR - damping * wR, dL - damping * wL
    if coulomb != 0.0:
        tR = tR - coulomb * xp.tanh(wR / COULOMB_SMOOTHING)  # noqa: F821
        tL = tL - coulomb * xp.tanh(wL / COULOMB_SMOOTHING)  # noqa: F821
    d1, d2 = _zdot_closed(phi, z1, z2, tR, tL, k)
    v2 = z1 + k.h1 * s * z2  # follower speed, (3)
    return v2 * xp.cos(th2), v2 * xp.sin(th2), (z1 * s / c - k.h1 * c * z2) * k.ih2, z2, d1, d2  # noqa: F821


def _rk4_once(x2, x3, x4, x5, r, l, damping, coulomb, h, k):  # noqa: E741
    """One RK4 step of h of _motor_rates under the drive (r, l): the increments of the six states,
    then th1 - th2 at each of the four stages (for a caller that watches the jack-knife)."""
    a0, a1, a2, a3, a4, a5 = _motor_rates(x2, x3, x4, x5, r, l, damping, coulomb, k)
    s2, s3 = x2 + 0.5 * h * a2, x3 + 0.5 * h * a3  # th2, th1 at the second stage
    b0, b1, b2, b3, b4, b5 = _motor_rates(s2, s3, x4 + 0.5 * h * a4, x5 + 0.5 * h * a5, r, l, damping, coulomb, k)
    t2, t3 = x2 + 0.5 * h * b2, x3 + 0.5 * h * b3  # the third
    c0, c1, c2, c3, c4, c5 = _motor_rates(t2, t3, x4 + 0.5 * h * b4, x5 + 0.5 * h * b5, r, l, damping, coulomb, k)
    u2, u3 = x2 + h * c2, x3 + h * c3  # the fourth
    d0, d1, d2, d3, d4, d5 = _motor_rates(u2, u3, x4 + h * c4, x5 + h * c5, r, l, damping, coulomb, k)
    return (
        h / 6.0 * (a0 + 2.0 * b0 + 2.0 * c0 + d0),
        h / 6.0 * (a1 + 2.0 * b1 + 2.0 * c1 + d1),
        h / 6.0 * (a2 + 2.0 * b2 + 2.0 * c2 + d2),
        h / 6.0 * (a3 + 2.0 * b3 + 2.0 * c3 + d3),
        h / 6.0 * (a4 + 2.0 * b4 + 2.0 * c4 + d4),
        h / 6.0 * (a5 + 2.0 * b5 + 2.0 * c5 + d5),
        x3 - x2,
        s3 - s2,
        t3 - t2,
        u3 - u2,
    )


def _q_from_leader_pose(x1, y1, th1, th2, k):
    """q = (x2, y2, th2, th1) from the leader's pose and the follower's heading, (1)-(2)."""
    return x1 - k.h2 * xp.cos(th2) - k.h1 * xp.cos(th1), y1 - k.h2 * xp.sin(th2) - k.h1 * xp.sin(th1), th2, th1  # noqa: F821


def _leader_pose(x2, y2, th2, th1, k):
    """(x1, y1, th1) from q, (1)-(2)."""
    return x2 + k.h2 * xp.cos(th2) + k.h1 * xp.cos(th1), y2 + k.h2 * xp.sin(th2) + k.h1 * xp.sin(th1), th1  # noqa: F821


def _propagate_columns(pose, offsets, z, dR, dL, damping, h, substeps, k):
    """DMRModel.propagate_poses's kernel, meant compiled (a loop per state): state i from the
    leader pose + offsets[:, i] and z[i], `substeps` RK4 steps of h under (dR[i], dL[i]), back to
    the leader's pose; (N, 6)."""
    n = offsets.shape[1]
    out = np.empty((n, 6))
    for i in range(n):
        x0, x1, x2, x3 = _q_from_leader_pose(
            pose[0] + offsets[0, i], pose[1] + offsets[1, i], pose[2] + offsets[2, i], pose[3] + offsets[3, i], k
        )
        x4, x5 = z[i, 0], z[i, 1]
        for _ in range(substeps):
            i0, i1, i2, i3, i4, i5, _, _, _, _ = _rk4_once(x2, x3, x4, x5, dR[i], dL[i], damping, 0.0, h, k)
            x0, x1, x2, x3, x4, x5 = x0 + i0, x1 + i1, x2 + i2, x3 + i3, x4 + i4, x5 + i5
        out[i, 0], out[i, 1], out[i, 2] = _leader_pose(x0, x1, x2, x3, k)
        out[i, 3], out[i, 4], out[i, 5] = x2, x4, x5
    return out


def _rk4_path(x0, x1, x2, x3, x4, x5, dR, dL, damping, coulomb, h, k):
    """One state through len(dR) RK4 steps of h of _motor_rates, step i under the drive (dR[i],
    dL[i]): DMRModel.integrate_path's kernel (the plant's hot loop; math on floats, or compiled).
    Stops before a step with a stage whose |cos(th1 - th2)| is below JACKKNIFE_COS_MIN (or NaN),
    or after a step over which cos(th1 - th2) changed sign (a fold that stepped over pi/2 between
    stages). Returns the state reached, then why it stopped (0: it did not, 1: a stage at the
    jack-knife, 2: a sign change) and that th1 - th2."""
    before = xp.cos(x3 - x2)  # noqa: F821 (bound by _bind)
    for i in range(len(dR)):
        i0, i1, i2, i3, i4, i5, p1, p2, p3, p4 = _rk4_once(x2, x3, x4, x5, dR[i], dL[i], damping, coulomb, h, k)
        for phi in (p1, p2, p3, p4):
            if not abs(xp.cos(phi)) >= JACKKNIFE_COS_MIN:  # noqa: F821
                return x0, x1, x2, x3, x4, x5, 1, phi
        x0, x1, x2, x3, x4, x5 = x0 + i0, x1 + i1, x2 + i2, x3 + i3, x4 + i4, x5 + i5
        after = xp.cos(x3 - x2)  # noqa: F821
        if after * before < 0.0:
            return x0, x1, x2, x3, x4, x5, 2, x3 - x2
        before = after
    return x0, x1, x2, x3, x4, x5, 0, x3 - x2


def _bind(xp, jit=None) -> types.SimpleNamespace:
    """The closed form's functions with `xp` bound (and each compiled by `jit`, if given)."""
    scope = {**globals(), "xp": xp}
    bound = types.SimpleNamespace(xp=xp)
    for name in (
        "_terms",
        "_zdot_closed",
        "_motor_rates",
        "_rk4_once",
        "_rk4_path",
        "_q_from_leader_pose",
        "_leader_pose",
        "_propagate_columns",
    ):
        fn = types.FunctionType(globals()[name].__code__, scope, name)
        scope[name] = jit(fn) if jit else fn  # later functions call the bound earlier ones
        setattr(bound, name[1:], scope[name])
    return bound


SCALAR, ARRAY = _bind(math), _bind(np)


@functools.cache
def numba_kernels() -> types.SimpleNamespace:
    """The closed form compiled by numba, float64 without fast-math (equal to the numpy path to
    rounding); error_model numpy: a division by zero gives inf, as in numpy, not an exception.
    cache=True keeps the machine code beside this file: `./dmr` compiles it at install (`warm`).
    The helpers are inlined into the kernels that call them (numba's inline="always"): called, the
    one RK4 step shared by both kernels made the filter's step 0.4-0.7 ms slower at 200 particles."""
    import numba

    def jit(fn):
        inline = "never" if fn.__name__ in ("_rk4_path", "_propagate_columns") else "always"
        return numba.njit(cache=True, error_model="numpy", inline=inline)(fn)

    return _bind(math, jit)


def warm():
    """Compile (or load from numba's cache) the kernels for the types the filter and the plant call them with."""
    model = DMRModel()
    model.propagate_poses((0.0, 0.0, 0.0, 0.0), np.zeros((4, 2)), np.full((2, 2), 0.1), np.ones((2, 2)), 0.01, 0.01, 1)
    model.integrate_path([0.0, 0.0, 0.0, 0.0, 0.1, 0.0], [0.01, 0.01], [0.01, 0.01], 0.002, 0.006, 0.01, compiled=True)
