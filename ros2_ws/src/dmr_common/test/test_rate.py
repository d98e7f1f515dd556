"""RateSchedule: downsampling a stamped stream on a schedule."""

import numpy as np
import pytest
from dmr_common.rate import RateSchedule


def _taken(stamps, rate_hz=10.0):
    schedule = RateSchedule(rate_hz)
    return np.array([t for t in stamps if schedule.take(t)])


def test_a_jittered_100_hz_stream_gives_10_hz():
    """Stamps on a 10 ms grid with +-2 ms of jitter (the simulator's truth in real time): 10 per
    second, each interval within a grid step of the period. Timing each period from the stamp
    taken gave 9.2 Hz here."""
    rng = np.random.default_rng(0)
    stamps = np.arange(0, 60, 0.01) + rng.uniform(-0.002, 0.002, 6000)
    taken = _taken(stamps)
    assert abs(len(taken) - 600) <= 1
    assert np.all(np.abs(np.diff(taken)[1:] - 0.1) <= 0.015)  # the first: up to a quarter period early
    last, old = -np.inf, 0
    for t in stamps:  # the rule it replaces, for the record of why
        if t - last >= 0.1 - 1e-6:
            last, old = t, old + 1
    assert old < 570


def test_a_10_hz_stream_with_jitter_is_taken_whole():
    """Poses at 10 Hz into a 10 Hz limit (the estimator's), their stamps the mocap's picks from a
    jittered 100 Hz truth, or stamps 15 ms early or late: every one."""
    rng = np.random.default_rng(1)
    truth = np.arange(0, 60, 0.01) + rng.uniform(-0.002, 0.002, 6000)
    poses = _taken(truth)
    assert len(_taken(poses)) == len(poses)
    stamps = np.arange(0, 20, 0.1) + rng.uniform(-0.015, 0.015, 200)
    assert len(_taken(stamps)) == 200


def test_lockstep_stamps_and_slower_streams_are_taken_whole():
    assert len(_taken([k * 0.1 for k in range(600)])) == 600
    assert len(_taken(np.arange(0, 10, 1 / 9))) == 90  # slower than the rate: all of it


def test_a_faster_stream_is_thinned_and_a_gap_restarts_the_schedule():
    taken = _taken(np.arange(0, 10, 0.02))  # 50 Hz
    assert abs(len(taken) - 100) <= 1 and np.all(np.diff(taken) >= 0.075)
    schedule = RateSchedule(10.0)
    assert schedule.take(0.0) and not schedule.take(0.05)
    assert schedule.take(5.0) and not schedule.take(5.05) and schedule.take(5.1)  # after a gap: from there
    assert schedule.take(1.0)  # time went back (a replay started over): again from there


def test_rate_must_be_positive():
    with pytest.raises(ValueError, match="rate_hz"):
        RateSchedule(0.0)
