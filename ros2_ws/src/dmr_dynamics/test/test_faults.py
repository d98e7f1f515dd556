"""Faults as data, applied where they happen: the mocap and the robot."""

import math

import numpy as np
import pytest

from dmr_dynamics.faults import parse_fault
from dmr_dynamics.mocap import MOCAP_FAULTS, Mocap, MocapNoise
from dmr_dynamics.plant import PLANT_FAULTS, Plant

NOISE = MocapNoise(0.001, 0.005, 0.1, 0.3)


def frames(faults, n=20, seed=4):
    """What the mocap reports of a robot driving along x at 0.2 m/s, one frame per 0.1 s."""
    mocap = Mocap(NOISE, seed, [parse_fault(f, MOCAP_FAULTS) for f in faults])
    out = []
    for k in range(n):
        t = 0.1 * k
        x = 0.2 * t
        out.append(mocap.measure((x, 0.0, 0.0), (x - 0.3, 0.0, 0.0), (0.2, 0.0), t))
    return out


def test_faults_keep_the_noise_of_the_run_without_them():
    clean, faulty = frames([]), frames([{"type": "occlusion", "at": 0.5, "duration": 0.3}])
    assert [f[0] for f in faulty[:5]] == [f[0] for f in clean[:5]]
    assert [f[0] for f in faulty[8:]] == [f[0] for f in clean[8:]]  # the same draws after it too


def test_occlusion_hides_one_body_and_its_twist():
    out = frames([{"type": "occlusion", "at": 0.5, "duration": 0.3, "body": "leader"}])
    assert [f[0] is None for f in out[4:9]] == [False, True, True, True, False]
    assert all(f[2] is None for f in out[5:8]) and all(f[1] is not None for f in out)


def test_outlier_is_one_frame_off_with_its_heading_flipped():
    clean, out = frames([]), frames([{"type": "outlier", "at": 0.5, "offset": 0.3, "direction": math.pi / 2}])
    for k in range(20):
        if k == 5:
            assert out[k][0][1] == pytest.approx(clean[k][0][1] + 0.3, abs=1e-4)  # along the measured heading
            assert abs(math.remainder(out[k][0][2] - clean[k][0][2] - math.pi, 2 * math.pi)) < 1e-9
        else:
            assert out[k][0] == clean[k][0]


def test_freeze_repeats_the_last_pose_and_latency_reports_old_truth():
    out = frames([{"type": "freeze", "at": 0.5, "duration": 0.3}])
    assert out[5][0] == out[4][0] == out[7][0] != out[8][0] and out[6][2] == out[4][2]
    late = frames([{"type": "latency", "at": 0.5, "duration": 1.0, "delay": 0.3}])
    clean = frames([])
    assert late[10][0][0] == pytest.approx(clean[10][0][0] - 0.2 * 0.3, abs=0.005)


def test_rate_drop_keeps_one_frame_in_n():
    out = frames([{"type": "rate_drop", "at": 0.5, "duration": 0.9, "keep_every": 3}])
    assert [f[0] is not None for f in out[5:15]] == [True, False, False, True, False, False, True, False, False, True]


@pytest.mark.parametrize(
    "spec, message",
    [
        ({"type": "occlusion", "at": 1.0, "body": "wheel"}, "'body' must be one of leader, follower, both"),
        ({"type": "outlier", "at": 1.0, "frames": 0}, "'frames' must be an integer >= 1"),
        ({"type": "latency", "at": -1.0}, "'at' must be >= 0"),
        ({"type": "stall", "at": 1.0, "wheel": "front"}, "'wheel' must be one of right, left, both"),
        ({"type": "battery_sag", "at": 1.0, "to": 1.5}, "'to' must be <= 1.0"),
        ({"type": "wheel_slip", "at": 1.0, "slip": "half"}, "'slip' must be a number"),
    ],
)
def test_bad_faults_are_refused_by_name(spec, message):
    types = {**MOCAP_FAULTS, **PLANT_FAULTS}
    with pytest.raises(ValueError, match=message):
        parse_fault(spec, types)


def drive(faults, seconds=4.0, voltage=(2.0, 2.0)):
    plant = Plant(faults=[parse_fault(f, PLANT_FAULTS) for f in faults])
    for _ in range(int(seconds / 0.1)):
        plant.step(0.1, voltage)
    return plant


def test_robot_faults_change_the_motion_as_they_should():
    clean = drive([])
    v_clean = clean.model.leader_velocity(clean.q, clean.z)
    stalled = drive([{"type": "stall", "at": 1.0, "duration": 3.0, "wheel": "right"}])
    assert stalled.model.leader_velocity(stalled.q, stalled.z)[1] < -0.5  # one wheel dead: it turns
    sag = drive([{"type": "battery_sag", "at": 0.0, "duration": 1.0, "to": 0.5}])
    assert sag.model.leader_velocity(sag.q, sag.z)[0] == pytest.approx(0.5 * v_clean[0], rel=0.05)
    slip = drive([{"type": "wheel_slip", "at": 0.0, "duration": 10.0, "wheel": "both", "slip": 0.5}])
    assert slip.model.leader_velocity(slip.q, slip.z)[0] == pytest.approx(0.5 * v_clean[0], rel=0.05)
    pushed = Plant(faults=[parse_fault({"type": "push", "at": 0.0, "dv": 0.2, "dw": -0.5}, PLANT_FAULTS)])
    pushed.step(1e-3, (0.0, 0.0))
    v, w = pushed.model.leader_velocity(pushed.q, pushed.z)
    assert v == pytest.approx(0.2, abs=1e-3) and w == pytest.approx(-0.5, abs=1e-2)
    assert np.isfinite(pushed.q).all()
