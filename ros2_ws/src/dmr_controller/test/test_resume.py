"""After a stop: the torque ramps back in and the law is shown a reference drawn towards the leader
(base.ResumeRamp)."""

import math

import pytest

from dmr_controller.base import ResumeRamp
from dmr_controller.trajectory import Sinusoid

ORIGIN = (-2.0, 0.0)
REF = Sinusoid(40, polar_origin=ORIGIN).sample(10.0)
TAU = (0.02, -0.01)


def behind(distance):
    """The leader `distance` m behind the reference, on its heading."""
    return (REF.x - distance * math.cos(REF.th1), REF.y - distance * math.sin(REF.th1), REF.th1)


def test_first_start_is_neither_ramped_nor_drawn_in():
    ramp = ResumeRamp(duration=1.0, catch_up=0.1)
    assert ramp.reference(0.0, REF, behind(0.5), ORIGIN) is REF
    assert ramp(0.0, TAU, active=True) == TAU


def test_after_a_stop_the_torque_ramps_in_over_its_duration():
    ramp = ResumeRamp(duration=1.0)
    ramp(0.0, TAU, active=True)
    assert ramp(0.1, TAU, active=False) == (0.0, 0.0)
    shares = [ramp(t, TAU, active=True)[0] / TAU[0] for t in (0.2, 0.7, 1.2, 1.3)]
    assert shares == pytest.approx([0.0, 0.5, 1.0, 1.0])


def test_a_gap_in_the_calls_is_a_stop():
    ramp = ResumeRamp(duration=1.0, max_gap=0.3)
    ramp(0.0, TAU, active=True)
    assert ramp(0.2, TAU, active=True) == TAU  # within max_gap: no stop
    assert ramp(5.0, TAU, active=True) == (0.0, 0.0)  # the inputs stopped for 4.8 s: ramp from 0


def test_after_a_stop_the_law_sees_the_reference_at_most_catch_up_from_the_leader():
    ramp = ResumeRamp(duration=1.0, catch_up=0.1)
    ramp(0.0, TAU, active=True)
    ramp(0.1, TAU, active=False)
    leader = behind(0.7)
    drawn = ramp.reference(5.0, REF, leader, ORIGIN)
    assert math.hypot(drawn.x - leader[0], drawn.y - leader[1]) == pytest.approx(0.1)
    # on the line from the leader to the reference; velocities, headings, time untouched
    assert math.hypot(REF.x - drawn.x, REF.y - drawn.y) == pytest.approx(0.6)
    assert (drawn.t, drawn.th1, drawn.v1, drawn.w1, drawn.th2, drawn.w2, drawn.z) == (
        REF.t,
        REF.th1,
        REF.v1,
        REF.w1,
        REF.th2,
        REF.w2,
        REF.z,
    )
    assert math.hypot(drawn.x - ORIGIN[0], drawn.y - ORIGIN[1]) == pytest.approx(drawn.rho)  # its polar form is its own
    ramp(5.0, TAU, active=True)
    assert ramp.reference(5.1, REF, behind(0.3), ORIGIN) is not REF and ramp.catching_up  # still catching up
    assert ramp.reference(5.2, REF, behind(0.08), ORIGIN) is REF and not ramp.catching_up  # caught up ...
    assert ramp.reference(5.3, REF, behind(0.5), ORIGIN) is REF  # ... and the real reference from then on
