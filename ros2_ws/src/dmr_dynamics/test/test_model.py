"""Properties of the DMR model that follow from first principles (NOTES.md, issue 2)."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dmr_dynamics.model import CASES, DMRModel, DMRParams, JackknifeError, case_params, jackknife_margin
from dmr_dynamics.plant import Plant, rk4_step

PARAM_SETS = [case_params(c)[i] for c in CASES for i in (0, 1)] + [DMRParams(h1=0.03, h2=0.07)]

angles = st.floats(-math.pi, math.pi)
hitch = st.floats(-1.3, 1.3)  # th1 - th2, away from jack-knife
speeds = st.floats(-1.0, 1.0)


def state(x2, y2, th2, phi, z1, z2):
    return np.array([x2, y2, th2, th2 + phi]), np.array([z1, z2])


@given(st.floats(-5, 5), st.floats(-5, 5), angles, hitch)
def test_J_annihilates_constraints(x2, y2, th2, phi):
    for params in PARAM_SETS:
        m = DMRModel(params)
        q, _ = state(x2, y2, th2, phi, 0, 0)
        np.testing.assert_allclose(m.J(q).T @ m.A(q).T, 0.0, atol=1e-14)


@settings(max_examples=200)
@given(angles, hitch, speeds, speeds, st.floats(-0.1, 0.1), st.floats(-0.1, 0.1))
def test_closed_form_equals_matrix_form(th2, phi, z1, z2, tR, tL):
    for params in PARAM_SETS:
        m = DMRModel(params)
        q, z = state(0.3, -0.2, th2, phi, z1, z2)
        tau = np.array([tR, tL])
        q_dot = m.J(q) @ z
        expected = np.linalg.solve(m.M_bar(q), -m.V_bar(q, q_dot) @ z + m.B_bar(q) @ tau)
        got = np.array(m.zdot(q, z, tau))
        np.testing.assert_allclose(got, expected, rtol=1e-9, atol=1e-9 * (1 + np.abs(expected).max()))
        np.testing.assert_allclose(m.qdot(q, z), q_dot, rtol=1e-12, atol=1e-14)


@given(angles, hitch)
def test_B_bar_closed_form(th2, phi):
    p = DMRParams()
    m = DMRModel(p)
    q, _ = state(0, 0, th2, phi, 0, 0)
    c12 = math.cos(phi)
    expected = np.array([[1 / c12, 1 / c12], [p.b, -p.b]]) / p.r
    np.testing.assert_allclose(m.J(q).T @ m.B(q), expected, rtol=1e-12)
    np.testing.assert_allclose(m.B_bar(q), expected, rtol=1e-12)


def test_batch_equals_scalar():
    rng = np.random.default_rng(1)
    n = 500
    th2 = rng.uniform(-np.pi, np.pi, n)
    q = np.column_stack([rng.normal(size=n), rng.normal(size=n), th2, th2 + rng.uniform(-1.3, 1.3, n)])
    z = rng.normal(scale=0.5, size=(n, 2))
    tau = rng.normal(scale=0.05, size=(n, 2))
    for params in PARAM_SETS:
        m = DMRModel(params)
        batch = m.zdot_batch(q, z, tau)
        scalar = np.array([m.zdot(q[i], z[i], tau[i]) for i in range(n)])
        np.testing.assert_allclose(batch, scalar, rtol=1e-12, atol=1e-12)
        # a single torque broadcasts over the batch
        np.testing.assert_allclose(
            m.zdot_batch(q, z, tau[0]), np.array([m.zdot(q[i], z[i], tau[0]) for i in range(n)]), rtol=1e-12, atol=1e-12
        )


def test_numbas_kernel_propagates_as_the_numpy_reference_does():
    """DMRModel.propagate_poses compiled (numba, one loop per state from the pose to the pose)
    and not (q_from_leader_pose, numpy per RK4 stage, leader_pose): the same arithmetic in the
    same order, so equal to rounding; a non-finite state stays so in both (the filter weights it
    out), a state at the jack-knife ends the same in both."""
    rng = np.random.default_rng(3)
    n = 300
    pose = (0.4, -0.2, 0.3, 0.1)
    offsets = np.stack([*rng.normal(scale=0.2, size=(2, n)), rng.uniform(-1.3, 1.3, n), rng.uniform(-np.pi, np.pi, n)])
    offsets[2] = offsets[3] + pose[3] - pose[2] + rng.uniform(-1.3, 1.3, n)  # th1 - th2 within +-1.3 rad
    offsets[2, 0] = offsets[3, 0] + pose[3] - pose[2] + np.pi / 2  # cos(th1 - th2) = 6e-17: at the jack-knife
    z = rng.normal(scale=0.4, size=(n, 2))
    z[1, 0] = np.nan
    drive = rng.normal(scale=0.05, size=(2, n))
    for params in PARAM_SETS:
        m = DMRModel(params)
        for h, substeps in ((0.1, 1), (0.02, 5)):
            reference = m.propagate_poses(pose, offsets, z, drive, params.motor_damping, h, substeps, compiled=False)
            kernel = m.propagate_poses(pose, offsets, z, drive, params.motor_damping, h, substeps, compiled=True)
            assert kernel.shape == reference.shape == (n, 6)
            np.testing.assert_allclose(kernel, reference, rtol=1e-12, atol=1e-12)  # NaN where NaN
            assert np.all(np.isnan(kernel[1, :]))
            assert np.isfinite(kernel[2:]).all(axis=1).mean() > 0.9 and not np.array_equal(kernel[2:, 4:], z[2:])
    # the pose conversions inside the kernel are (1)-(2): no time, no motion, the drawn poses back
    still = m.propagate_poses(pose, offsets[:, 2:], np.zeros((n - 2, 2)), np.zeros((2, n - 2)), 0.0, 0.1, 1)
    np.testing.assert_allclose(still[:, :4], np.asarray(pose) + offsets[:, 2:].T, atol=1e-12)
    # one drive for every state broadcasts, as in the numpy path
    np.testing.assert_allclose(
        m.propagate_poses(pose, offsets[:, 2:], z[2:], (0.02, -0.01), 0.01, 0.05, 2),
        m.propagate_poses(pose, offsets[:, 2:], z[2:], (0.02, -0.01), 0.01, 0.05, 2, compiled=False),
        rtol=1e-12,
    )


def wheel_power(params, model, q, z, tau):
    v1, w1 = model.leader_velocity(q, z)
    return (tau[0] * (v1 + params.b * w1) + tau[1] * (v1 - params.b * w1)) / params.r


@pytest.mark.parametrize("params", PARAM_SETS[:4])
def test_power_balance(params):
    """d/dt of 0.5 q_dot^T M q_dot equals the wheel power along (9)."""
    m = DMRModel(params)
    rng = np.random.default_rng(2)
    for _ in range(20):
        q, z = state(0, 0, rng.uniform(-3, 3), rng.uniform(-1.0, 1.0), rng.uniform(-0.5, 0.5), rng.uniform(-1, 1))
        tau = rng.normal(scale=0.05, size=2)
        h = 1e-5
        qp, zp = rk4_step(m, q, z, tau, h)
        qm, zm = rk4_step(m, q, z, tau, -h)
        dT = (m.kinetic_energy(qp, zp) - m.kinetic_energy(qm, zm)) / (2 * h)
        P = wheel_power(params, m, q, z, tau)
        assert dT == pytest.approx(P, rel=1e-6, abs=1e-9)


def test_printed_B_violates_power_balance():
    """The paper's B (rows 3, 4 swapped) gives q_dot^T B tau != wheel power: the erratum is real."""
    p = DMRParams()
    m = DMRModel(p)
    q, z = state(0, 0, 0.4, 0.6, 0.3, 0.8)
    tau = np.array([0.05, -0.02])
    q_dot = m.qdot(q, z)
    right = m.B(q)
    printed = right[[0, 1, 3, 2]]
    assert q_dot @ right @ tau == pytest.approx(wheel_power(p, m, q, z, tau), rel=1e-12)
    assert abs(q_dot @ printed @ tau - wheel_power(p, m, q, z, tau)) > 1e-3


@pytest.mark.parametrize("params", PARAM_SETS[:4])
def test_energy_conserved_without_input(params):
    m = DMRModel(params)
    q, z = state(0, 0, 0.0, 0.05, 0.3, 0.1)
    T0 = m.kinetic_energy(q, z)
    worst = 0.0
    for _ in range(3000):  # 3 s
        q, z = rk4_step(m, q, z, (0.0, 0.0), 1e-3)
        assert jackknife_margin(q) > 0.2
        worst = max(worst, abs(m.kinetic_energy(q, z) - T0))
    assert worst < 1e-8 * T0
    assert abs(z[1] - 0.1) > 0.1  # the motion really changed: the test is not trivial


def test_constraints_hold_along_trajectory():
    """A(q) q_dot = 0 along a driven run, and the leader point of (1)-(2) moves along its heading
    with speed v1 (checked by a central difference of the integrated motion)."""
    plant = Plant(DMRParams(h1=0.04, h2=0.06))
    m = plant.model
    q, z = state(0.1, 0.2, 0.0, 0.2, 0.2, 0.5)
    dt, h = 1e-3, 1e-6
    for k in range(3000):
        voltage = (3 + 2 * math.sin(k * dt * 2), 3 + 2 * math.cos(k * dt * 3))

        def tau(q_, z_, voltage=voltage):  # the DC motor model: damped, so the run stays bounded
            return plant.wheel_torque(q_, z_, voltage, 0.0)

        np.testing.assert_allclose(m.A(q) @ m.qdot(q, z), 0.0, atol=1e-12)
        if k % 100 == 0:
            ahead, behind = rk4_step(m, q, z, tau, h)[0], rk4_step(m, q, z, tau, -h)[0]
            velocity = (np.array(m.leader_pose(ahead)[:2]) - np.array(m.leader_pose(behind)[:2])) / (2 * h)
            v1, _ = m.leader_velocity(q, z)
            np.testing.assert_allclose(velocity, v1 * np.array([math.cos(q[3]), math.sin(q[3])]), atol=1e-7)
        q, z = rk4_step(m, q, z, tau, dt)
    assert np.hypot(q[0] - 0.1, q[1] - 0.2) > 0.3  # it did move


def test_state_conversion_round_trip():
    rng = np.random.default_rng(3)
    for params in PARAM_SETS:
        m = DMRModel(params)
        for _ in range(50):
            q, z = state(*rng.normal(size=2), rng.uniform(-3, 3), rng.uniform(-1.3, 1.3), *rng.normal(size=2))
            x = m.to_state(q, z)
            q2, z2 = m.from_state(x)
            np.testing.assert_allclose(q2, q, atol=1e-12)
            np.testing.assert_allclose(z2, z, atol=1e-12)
            v1, w1 = m.leader_velocity(q, z)
            assert math.hypot(x[4], x[5]) == pytest.approx(abs(v1))
            assert x[6] == w1 and x[7] == pytest.approx(m.qdot(q, z)[2])
            np.testing.assert_allclose(m.z_from_velocity(q, v1, w1), z, atol=1e-12)


def test_jackknife_guard():
    m = DMRModel()
    q = np.array([0, 0, 0.0, math.pi / 2])
    for call in (lambda: m.zdot(q, (0.1, 0.1), (0, 0)), lambda: m.J(q), lambda: m.M_bar(q)):
        with pytest.raises(JackknifeError, match="jack-knife"):
            call()
    qs = np.array([[0, 0, 0, 0.1], [0, 0, 0.2, 0.2 - math.pi / 2]])
    with pytest.raises(JackknifeError, match="1 of 2 states"):
        m.zdot_batch(qs, np.zeros((2, 2)), (0, 0))
    with pytest.raises(ValueError, match="non-finite"):
        m.zdot(np.array([0, 0, 0, np.nan]), (0, 0), (0, 0))
    report = m.jackknife_report(np.array([0, 0, 0, 1.2]))
    assert report["margin"] == pytest.approx(math.pi / 2 - 1.2)
    near = m.jackknife_report(np.array([0, 0, 0, 1.55]))
    assert near["M_bar_condition"] > report["M_bar_condition"] > 1
    assert m.jackknife_report(q)["M_bar_condition"] == math.inf


@pytest.mark.parametrize(
    "field,value,message",
    [
        ("b", -1.0, "b must be > 0"),
        ("m1", float("nan"), "m1 must be finite"),
        ("h1", -0.01, "h1 must be >= 0"),
        ("r", "0.03", "r must be a number"),
        ("I2", 0.0, "I2 must be > 0"),
    ],
)
def test_params_validation_names_field(field, value, message):
    with pytest.raises((ValueError, TypeError), match=message):
        DMRParams(**{field: value})


def test_params_from_dict_rejects_unknown():
    assert DMRParams.from_dict({"m1": 0.7}).m1 == 0.7
    with pytest.raises(ValueError, match="mass1"):
        DMRParams.from_dict({"mass1": 0.7})


def test_cases():
    true, nominal = case_params("unmodeled_dynamics")
    assert nominal.h1 == 0.0 and true.h1 == 0.05
    true, nominal = case_params("parametric_uncertainty")
    assert true.m1 == pytest.approx(1.15 * nominal.m1)
    with pytest.raises(ValueError, match="unknown case"):
        case_params("windy")


def test_reduced_terms_and_torque_inverse():
    rng = np.random.default_rng(5)
    for params in PARAM_SETS:
        m = DMRModel(params)
        for _ in range(20):
            q, z = state(0.1, 0.2, rng.uniform(-3, 3), rng.uniform(-1.2, 1.2), *rng.normal(size=2))
            M_bar, Vz = m.reduced_terms(q, z)
            np.testing.assert_allclose(M_bar, m.M_bar(q), rtol=1e-10, atol=1e-12)
            np.testing.assert_allclose(Vz, m.V_bar(q, m.qdot(q, z)) @ z, rtol=1e-9, atol=1e-10)
            f = rng.normal(size=2)
            np.testing.assert_allclose(m.B_bar(q) @ m.torque_for(q, f), f, rtol=1e-12, atol=1e-12)


def test_the_plant_sees_a_fold_that_steps_over_pi_2():
    """0.01 rad short of the jack-knife, yawing at 8 rad/s: one 2 ms sub-step crosses pi/2 with
    |cos(th1 - th2)| never near 0 at an RK4 stage (a 1 s motor stall in ./dmr bench faults folded
    the robots this way unnoticed); the plant refuses to go on, on floats and compiled alike."""
    for compiled in (False, True):
        plant = Plant(q0=(0.0, 0.0, 0.0, math.pi / 2 - 0.01), z0=(0.0, 8.0), compiled=compiled)
        with pytest.raises(JackknifeError, match="crossed pi/2"):
            plant.step(0.002, (0.0, 0.0))
        plant = Plant(q0=(0.0, 0.0, 0.0, math.pi / 2 - 0.05), z0=(0.0, 8.0), compiled=compiled)
        plant.step(0.002, (0.0, 0.0))  # short of it: goes on
        plant = Plant(q0=(0.0, 0.0, 0.0, math.pi / 2), compiled=compiled)  # on it: M_bar is singular
        with pytest.raises(JackknifeError, match="M_bar is singular"):
            plant.step(0.002, (0.0, 0.0))


def test_the_plants_compiled_sub_steps_are_its_float_ones():
    """Plant(compiled=True), the library's default (numba's kernel, DMRModel.integrate_path),
    against the floats dmr_sim uses: a realistic robot (Coulomb friction, deadband, delay, a
    disturbance torque, motors 10 % apart) under random voltages for 60 s ends in the same state."""
    from dmr_dynamics.plant import PlantEffects

    effects = PlantEffects(coulomb_friction=0.006, motor_deadband=0.5, actuation_delay=0.05, tau_d=0.002, motor_gain_spread=0.1)
    ends = []
    for compiled in (False, True):
        plant, rng = Plant(effects=effects, z0=(0.1, 0.0), substep=0.01, compiled=compiled), np.random.default_rng(0)
        for _ in range(600):
            plant.step(0.1, (2.0 + rng.normal(), 1.5 + rng.normal()))
        ends.append(np.concatenate([plant.q, plant.z, [plant.t]]))
    assert np.abs(ends[0][:2]).max() > 0.5  # it went somewhere
    np.testing.assert_allclose(ends[1], ends[0], rtol=1e-12, atol=1e-12)
