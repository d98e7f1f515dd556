"""The motor map inverts the plant's motor model."""

import pytest

from dmr_dynamics.model import DMRParams
from dmr_dynamics.plant import Plant
from dmr_xbee_bridge.motor import MotorMap


def test_inverts_the_plant_motor_model():
    p = DMRParams()
    plant = Plant(p, z0=(0.3, 0.4))
    motor = MotorMap.from_params(p)
    v1, w1 = plant.model.leader_velocity(plant.q, plant.z)
    for tau in [(0.01, -0.02), (0.0, 0.0), (0.03, 0.03)]:
        vr, vl, clamped = motor.voltages(*tau, v1, w1)
        assert not clamped
        assert plant.wheel_torque(plant.q, plant.z, (vr, vl), 0.0) == pytest.approx(tau, abs=1e-12)


def test_without_back_emf_and_clamping():
    motor = MotorMap.from_params(DMRParams(), back_emf_compensation=False)
    assert motor.voltages(0.016, -0.008, v1=1.0)[:2] == pytest.approx((1.0, -0.5))
    vr, vl, clamped = motor.voltages(1.0, -1.0)
    assert (vr, vl, clamped) == (5.0, -5.0, True)


def test_validation_names_the_parameter():
    with pytest.raises(ValueError, match="motor_gain"):
        MotorMap(0.0, 0.002, 0.035, 0.085, 5.0)
    with pytest.raises(ValueError, match="motor_damping"):
        MotorMap(0.016, float("nan"), 0.035, 0.085, 5.0)
