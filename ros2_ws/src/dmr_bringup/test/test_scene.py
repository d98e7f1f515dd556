import math

import pytest

from dmr_bringup.scene import Scene, hitch_point
from dmr_dynamics.model import DMRParams


def _scene(**kw):
    return Scene(DMRParams(h1=0.05, h2=0.07), polar_origin=(-1.0, 0.5), **kw)


def test_the_links_go_from_the_leader_through_the_hitch_to_the_follower():
    scene = _scene()
    th1, th2 = 0.3, -0.4
    x1, y1 = 1.0, 2.0
    hx, hy = hitch_point(x1, y1, th1, 0.05)
    follower = (hx - 0.07 * math.cos(th2), hy - 0.07 * math.sin(th2), th2)
    scene.set_poses((x1, y1, th1), follower)
    links = next(s for s in scene.shapes() if s.ns == "hitch" and s.kind == "line")
    (a, b, c) = links.points
    assert a == (x1, y1) and c == pytest.approx(follower[:2])
    assert math.dist(a, b) == pytest.approx(0.05) and math.dist(b, c) == pytest.approx(0.07)
    # the hitch frame sits h1 behind the leader, in the leader's frame
    assert ("leader", "hitch", -0.05, 0.0, 0.0) in scene.frames()


def test_the_wheels_sit_b_either_side_of_the_leader():
    scene = _scene()
    scene.set_poses((0.0, 0.0, math.pi / 2), None)  # heading +y: the wheels are at x = -+b
    wheels = [s for s in scene.shapes() if s.ns == "leader" and s.kind == "cube" and s.size[0] == pytest.approx(2 * 0.035)]
    assert sorted(round(w.x, 6) for w in wheels) == [-0.085, 0.085]
    assert all(abs(w.y) < 1e-12 for w in wheels)


def test_an_unseen_pose_keeps_the_last_and_does_not_enter_the_trail():
    scene = _scene(trail_length=3)
    for k in range(5):
        scene.set_poses((0.1 * k, 0.0, 0.0), (0.1 * k - 0.12, 0.0, 0.0))
    scene.set_poses((math.nan, math.nan, math.nan), None)
    assert scene.leader == pytest.approx((0.4, 0.0, 0.0))
    assert [x for x, _ in scene.trails["leader"]] == pytest.approx([0.2, 0.3, 0.4])  # the last 3 only


def test_tracking_error_is_measured_minus_desired_with_the_heading_wrapped():
    scene = _scene()
    assert scene.tracking_error() is None  # nothing to compare yet
    scene.set_poses((1.0, 2.0, math.pi - 0.1), None)
    scene.set_reference((0.9, 2.2, -math.pi + 0.1))
    ex, ey, eth = scene.tracking_error()
    assert (ex, ey) == pytest.approx((0.1, -0.2)) and eth == pytest.approx(-0.2)


def test_before_any_pose_the_scene_is_the_origin_and_the_plan():
    scene = _scene()
    scene.set_plan([(0, 0), (1, 0), (2, 1)])
    assert {s.ns for s in scene.shapes()} == {"polar_origin", "plan"}
    assert scene.frames() == []


def test_a_long_plan_is_drawn_with_at_most_plan_points_from_start_to_end():
    from dmr_bringup.scene import PLAN_POINTS

    scene = _scene()
    plan = [(0.01 * i, math.sin(0.01 * i)) for i in range(601)]
    scene.set_plan(plan)
    assert len(scene.plan) <= PLAN_POINTS + 1 and scene.plan[0] == plan[0] and scene.plan[-1] == plan[-1]
    assert set(scene.plan) <= set(plan)


def test_the_viewer_writes_the_markers_as_rclpy_would_serialize_them():
    """The viewer publishes /dmr/markers as CDR it writes itself (rclpy's conversion was most of
    its cost): what rclpy reads back from it is what it reads back from its own serialization of
    the MarkerArray, in as many bytes as rclpy's own
    serialization, for a scene with trails and the reference and for one before any pose. (Not
    byte for byte: rclpy leaves its alignment padding unset, it differs from call to call; ours
    is zeros.)"""
    from builtin_interfaces.msg import Time
    from rclpy.serialization import deserialize_message, serialize_message
    from visualization_msgs.msg import MarkerArray

    from dmr_bringup.viewer_node import _marker_array, _marker_array_cdr

    def check(shapes):
        ours, theirs = _marker_array_cdr(shapes, stamp), serialize_message(_marker_array(shapes, stamp))
        assert deserialize_message(ours, MarkerArray) == deserialize_message(theirs, MarkerArray)  # float32 colours as read
        assert len(ours) == len(theirs)

    scene = _scene(trail_length=20)
    stamp = Time(sec=12, nanosec=300_000_000)
    check(scene.shapes())
    for k in range(30):
        t = 0.1 * k
        scene.set_poses((t, 0.2 * math.sin(t), 0.3 - 0.01 * k), (t - 0.12, 0.0, 0.1 * math.cos(t)))
        scene.set_reference((t + 0.01, 0.2 * math.sin(t), 0.3))
        check(scene.shapes())
    assert any(len(s.points) == 20 for s in scene.shapes())  # the trails are full


def test_the_reference_is_drawn_at_the_poses_stamp_even_on_the_polar_origin():
    """A reference point a period older than the poses is carried to their stamp (what the
    controller tracks); one on the polar origin, where its polar rates divide by zero, or one
    without rates, is drawn as it is instead of failing the viewer's callback."""
    from dmr_controller.messages import to_point
    from dmr_controller.trajectory import make_trajectory

    traj = make_trajectory({"type": "line", "speed": 0.15, "polar_origin": [-1.0, 0.5]}, 10, 0.05, 0.07)
    scene = _scene()
    scene.set_reference_point(to_point(traj.sample(2.0), 0.05, 0.07), 0.1)
    there = traj.sample(2.1)
    assert scene.reference == pytest.approx((there.x, there.y, there.th1), abs=1e-6)
    on_origin = Scene(DMRParams(h1=0.05, h2=0.07), polar_origin=(0.0, 0.0))  # the line starts there
    start = traj.sample(0.0)
    on_origin.set_reference_point(to_point(start, 0.05, 0.07), 0.1)
    assert on_origin.reference == pytest.approx((start.x, start.y, start.th1))
    bare = to_point(traj.sample(3.0), 0.05, 0.07)
    bare.velocities = []
    scene.set_reference_point(bare, 0.1)
    assert scene.reference[0] == pytest.approx(traj.sample(3.0).x)
