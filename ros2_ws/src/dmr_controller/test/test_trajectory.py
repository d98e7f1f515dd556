"""Reference trajectories: derivatives agree with finite differences, (3) holds, plans are checked."""

import math

import numpy as np
import pytest

from dmr_controller.trajectory import Arc, LaneChange, Lemniscate, Line, PlanError, Sinusoid, Waypoints, make_trajectory

ORIGIN = (-2.0, 0.0)
FAMILIES = [
    Line(20, speed=0.2, heading=0.3, polar_origin=ORIGIN),
    Arc(20, radius=2.0, speed=0.2, center=(0.0, 2.0), polar_origin=(0.0, -3.0)),
    Sinusoid(40, polar_origin=ORIGIN),
    Lemniscate(60, polar_origin=(-3.0, 0.0)),
    LaneChange(30, polar_origin=ORIGIN),
    Waypoints(30, [[0, 0, 0], [10, 1.5, 0.5], [20, 3, 0.2], [30, 4.5, 0.8]], polar_origin=ORIGIN),
]


@pytest.mark.parametrize("traj", FAMILIES, ids=lambda t: type(t).__name__)
def test_derivatives_match_finite_differences(traj):
    h = 1e-4
    for t in np.linspace(1.0, traj.duration - 1.0, 7):
        a, b, m = traj.sample(t - h), traj.sample(t + h), traj.sample(t)
        assert m.v1 == pytest.approx(math.hypot(b.x - a.x, b.y - a.y) / (2 * h), rel=1e-5)
        assert m.w1 == pytest.approx(math.remainder(b.th1 - a.th1, 2 * math.pi) / (2 * h), abs=1e-6)
        assert m.v1_dot == pytest.approx((b.v1 - a.v1) / (2 * h), abs=1e-6)
        assert m.w1_dot == pytest.approx((b.w1 - a.w1) / (2 * h), abs=1e-5)
        assert m.rho_dot == pytest.approx((b.rho - a.rho) / (2 * h), abs=1e-6)
        assert m.rho_ddot == pytest.approx((b.rho_dot - a.rho_dot) / (2 * h), abs=1e-5)
        assert m.phi_dot == pytest.approx((b.phi - a.phi) / (2 * h), abs=1e-6)
        assert m.phi_ddot == pytest.approx((b.phi_dot - a.phi_dot) / (2 * h), abs=1e-5)
        # the follower heading integrates the hitch kinematics (3)
        assert m.w2 == pytest.approx(math.remainder(b.th2 - a.th2, 2 * math.pi) / (2 * h), abs=1e-5)
        assert m.z_dot[0] == pytest.approx((b.z[0] - a.z[0]) / (2 * h), abs=1e-5)
        assert m.z[0] == pytest.approx(m.v1 * math.cos(m.th1 - m.th2))


def test_shipped_kinds_pass_and_report_margins():
    report = FAMILIES[2].check_plan()
    assert report["max_hitch_angle"] < 0.5 and report["min_radial_cos"] > 0.5


@pytest.mark.parametrize(
    "traj,message",
    [
        (Lemniscate(60, polar_origin=(-3.0, 0.0)), "Assumption 2 violated at t = .* |cos\\(phi1 - th1\\)|"),
        (Arc(20, polar_origin=(0.0, 1.0)), "Assumption 2 violated at t = 0.00 s"),
        (Line(20, speed=0.2, polar_origin=(2.0, 0.0)), "passes 0.00. m from the polar origin"),
        (Line(20, speed=0.0), "forward-motion assumption violated"),
        (Sinusoid(20, speed=0.05, amplitude=0.5, frequency=0.2, polar_origin=(-2.0, 0.0)), "Assumption 1 \\(no jack-knife\\)"),
    ],
)
def test_violating_plans_are_refused(traj, message):
    with pytest.raises(PlanError, match=message):
        traj.check_plan()


def test_the_follower_headings_interpolant_is_scipys_cubic_hermite():
    """trajectory.Hermite against scipy's CubicHermiteSpline on uneven knots: at the knots, between
    them and beyond the ends (the end pieces extended), for an array of times and one at a time."""
    from scipy.interpolate import CubicHermiteSpline

    from dmr_controller.trajectory import Hermite

    rng = np.random.default_rng(4)
    t = np.cumsum(rng.uniform(0.005, 0.02, 60))
    y, dy = rng.normal(size=60), rng.normal(scale=5.0, size=60)
    ours, scipys = Hermite(t, y, dy), CubicHermiteSpline(t, y, dy)
    x = np.concatenate([t, rng.uniform(t[0] - 0.03, t[-1] + 0.03, 400)])
    np.testing.assert_allclose(ours(x), scipys(x), rtol=0, atol=1e-12)
    np.testing.assert_allclose([ours(float(v)) for v in x], scipys(x), rtol=0, atol=1e-12)
    assert ours(t[7]) == y[7]  # through its knots


def test_make_trajectory_validates_keys():
    traj = make_trajectory({"type": "line", "speed": 0.3, "polar_origin": [-1, -1]}, 10, 0.05, 0.05)
    assert traj.sample(1.0).v1 == pytest.approx(0.3) and traj.origin == (-1.0, -1.0)
    with pytest.raises(ValueError, match="amplitud"):
        make_trajectory({"type": "sinusoid", "amplitud": 0.3}, 10, 0.05, 0.05)
    with pytest.raises(ValueError, match="trajectory.type"):
        make_trajectory({"type": "spiral"}, 10, 0.05, 0.05)
    with pytest.raises(ValueError, match="strictly increasing"):
        make_trajectory({"type": "waypoints", "points": [[0, 0, 0], [0, 1, 0], [10, 2, 0]]}, 10, 0.05, 0.05)


def test_a_plan_is_built_once_per_arguments():
    """make_trajectory is memoised: the same mapping (in any key order, tuples or lists) and
    numbers give the plan already built; another duration or hitch another plan; changing the
    caller's mapping afterwards changes nothing; a bad mapping fails every time."""
    spec = {"type": "sinusoid", "speed": 0.15, "polar_origin": (-2.0, 0.0)}
    plan = make_trajectory(spec, 20, 0.05, 0.07)
    assert make_trajectory({"polar_origin": [-2.0, 0.0], "speed": 0.15, "type": "sinusoid"}, 20.0, 0.05, 0.07) is plan
    assert make_trajectory(spec, 21, 0.05, 0.07) is not plan and make_trajectory(spec, 20, 0.05, 0.08) is not plan
    numpy_spec = {"type": "sinusoid", "speed": np.float32(0.15), "polar_origin": np.array([-2.0, 0.0])}  # an API caller's
    assert make_trajectory(numpy_spec, 20, 0.05, 0.07).sample(1.0).x == pytest.approx(plan.sample(1.0).x)
    before = plan.sample(1.0)
    spec["speed"] = 0.3
    faster = make_trajectory(spec, 20, 0.05, 0.07)
    assert faster is not plan and faster.sample(1.0).v1 > 1.5 * before.v1
    assert plan.sample(1.0) == before
    for _ in range(2):
        with pytest.raises(ValueError, match="amplitud"):
            make_trajectory({"type": "sinusoid", "amplitud": 0.3}, 10, 0.05, 0.05)


def test_reference_survives_the_message_round_trip():
    from dmr_controller.messages import from_point, to_point

    traj = FAMILIES[5]
    for t in (0.0, 3.3, 17.2):
        ref = traj.sample(t)
        back = from_point(to_point(ref, 0.05, 0.05), traj.origin)
        for a, b in zip(ref.__dict__.values(), back.__dict__.values()):
            np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("traj", FAMILIES, ids=lambda t: type(t).__name__)
def test_a_sample_carried_over_a_period_is_the_plan_there(traj):
    """What the controller does with a reference of an older (or newer) stamp than its pose: the
    sample carried by its own rates lands on the plan's own sample, where the sample left as it
    is misses it by the distance travelled in between."""
    from dmr_controller.trajectory import carried

    for t in np.linspace(1.0, traj.duration - 1.0, 9):
        for dt in (0.1, 0.033, -0.06):
            ref, there = traj.sample(t), traj.sample(t + dt)
            moved = carried(ref, dt, traj.h1, traj.h2, traj.origin)
            assert math.hypot(there.x - ref.x, there.y - ref.y) > 0.9 * ref.v1 * abs(dt)  # the stale sample's miss
            assert math.hypot(moved.x - there.x, moved.y - there.y) < 2e-5
            for k in ("th1", "th2"):
                assert abs(math.remainder(getattr(moved, k) - getattr(there, k), 2 * math.pi)) < 1e-4, k
            for k in ("t", "rho", "phi"):
                assert getattr(moved, k) == pytest.approx(getattr(there, k), abs=1e-4), k
            # rates (carried linearly): within 1 mm/s, 1 mrad/s (the estimate's own error is 50-100x that)
            for k in ("v1", "w1", "w2", "rho_dot", "phi_dot"):
                assert getattr(moved, k) == pytest.approx(getattr(there, k), abs=1e-3), k
    assert carried(ref, 0.0, traj.h1, traj.h2, traj.origin) is ref  # lockstep: the sample itself
