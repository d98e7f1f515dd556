"""The plant: motor model, zero-order hold, and each unmodelled effect doing what it says."""

import math

import numpy as np
import pytest

from dmr_dynamics.model import DMRParams, JackknifeError
from dmr_dynamics.plant import Plant, PlantEffects


def run(plant, voltage, seconds, dt=0.1):
    for _ in range(round(seconds / dt)):
        plant.step(dt, voltage)
    return plant.model.leader_velocity(plant.q, plant.z)


def test_straight_line_steady_speed_matches_motor_model():
    p = DMRParams()
    v1, w1 = run(Plant(p), (3.0, 3.0), 8.0)
    # at constant speed on a line no force is needed: a V = c omega, so v1 = r a V / c
    assert v1 == pytest.approx(p.r * p.motor_gain * 3.0 / p.motor_damping, rel=1e-6)
    assert abs(w1) < 1e-9


def test_turning_and_voltage_limit():
    p = DMRParams()
    plant = Plant(p)
    v1, w1 = run(plant, (4.0, 2.0), 3.0)
    assert w1 > 0.1  # right wheel faster: turns left (REP-103, z up)
    limited = Plant(p)
    assert run(limited, (50.0, 50.0), 8.0)[0] == pytest.approx(p.r * p.motor_gain * p.voltage_limit / p.motor_damping)


def test_substep_convergence():
    a, b = Plant(substep=0.002), Plant(substep=0.0005)
    for k in range(50):
        volts = (3 + 1.5 * math.sin(0.3 * k), 3.0)
        a.step(0.1, volts)
        b.step(0.1, volts)
    np.testing.assert_allclose(a.q, b.q, atol=1e-7)


def test_deadband_blocks_small_commands():
    plant = Plant(effects=PlantEffects(motor_deadband=1.0))
    assert run(plant, (0.8, 0.8), 1.0) == (0.0, 0.0)
    v_db = run(plant, (3.0, 3.0), 8.0)[0]
    p = plant.params
    assert v_db == pytest.approx(p.r * p.motor_gain * 2.0 / p.motor_damping, rel=1e-6)


def test_actuation_delay():
    plant = Plant(effects=PlantEffects(actuation_delay=0.25))
    plant.step(0.1, (3.0, 3.0))
    plant.step(0.1)
    assert plant.z[0] == 0.0 and plant.applied_voltage.tolist() == [0.0, 0.0]
    plant.step(0.1)
    assert plant.z[0] > 0.0 and plant.applied_voltage.tolist() == [3.0, 3.0]


def test_friction_slows_the_robot():
    free = run(Plant(), (3.0, 3.0), 6.0)[0]
    viscous = run(Plant(effects=PlantEffects(viscous_friction=0.002)), (3.0, 3.0), 6.0)[0]
    coulomb = run(Plant(effects=PlantEffects(coulomb_friction=0.01)), (3.0, 3.0), 6.0)[0]
    assert viscous == pytest.approx(free / 2, rel=1e-3)
    assert coulomb < free - 0.1


def test_disturbance_and_gain_spread():
    clean, disturbed = Plant(), Plant(effects=PlantEffects(tau_d=0.01))
    run(clean, (2.0, 2.0), 2.0)
    run(disturbed, (2.0, 2.0), 2.0)
    assert np.abs(disturbed.q - clean.q).max() > 1e-3
    spread = Plant(effects=PlantEffects(motor_gain_spread=0.1))
    assert run(spread, (3.0, 3.0), 2.0)[1] > 0.05  # stronger right motor turns it left


def test_bad_input_and_jackknife():
    with pytest.raises(ValueError, match="voltage"):
        Plant().command((float("nan"), 0.0))
    with pytest.raises(ValueError, match="plant.coulomb_friction"):
        PlantEffects(coulomb_friction=-1)
    with pytest.raises(ValueError, match="unknown plant effect.*friction"):
        PlantEffects.from_dict({"friction": 1})
    plant = Plant(q0=(0, 0, 0, math.pi / 2))
    with pytest.raises(JackknifeError):
        plant.step(0.1, (1, 1))
