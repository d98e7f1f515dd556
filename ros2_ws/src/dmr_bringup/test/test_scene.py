import math

import numpy as np
import pytest
from dmr_common.conversions import pose_msg, pose_tuple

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


def test_the_viewer_reads_the_tracked_poses_from_their_cdr_as_rclpy_does():
    """The viewer reads the estimator's PoseArray from its CDR bytes itself: the stamp and each
    (x, y, yaw) as rclpy's deserialization and pose_tuple give them, for frame ids of every length
    modulo the 8-byte alignment of the poses after them and for 0, 1 or 2 poses (an estimator not
    tracking publishes none); a big-endian message is refused."""
    from geometry_msgs.msg import PoseArray
    from rclpy.serialization import deserialize_message, serialize_message

    from dmr_bringup.viewer_node import _pose_array

    rng = np.random.default_rng(3)
    for length in range(12):
        msg = PoseArray()
        msg.header.frame_id = "w" * length
        msg.header.stamp.sec, msg.header.stamp.nanosec = int(rng.integers(0, 2**31)), int(rng.integers(0, 10**9))
        msg.poses = [pose_msg(*rng.normal(size=2), rng.uniform(-math.pi, math.pi)) for _ in range(length % 3)]
        for pose in msg.poses:
            pose.position.z = float(rng.normal())
        data = serialize_message(msg)
        ours, theirs = _pose_array(data), deserialize_message(data, PoseArray)
        assert ours.stamp == theirs.header.stamp
        assert ours.poses == tuple(pose_tuple(pose) for pose in theirs.poses)
    with pytest.raises(ValueError, match="little endian"):
        _pose_array(b"\x00\x00" + data[2:])


def test_the_viewers_tracking_error_cdr_is_what_rclpy_reads():
    """/dmr/tracking_error is written as CDR by the viewer itself: rclpy reads back the stamp, the
    frame id and the three numbers, for frame ids of every length modulo the 8-byte alignment."""
    from builtin_interfaces.msg import Time
    from geometry_msgs.msg import Vector3Stamped
    from rclpy.serialization import deserialize_message

    from dmr_bringup.viewer_node import _vector3_stamped_cdr

    for length in range(10):
        stamp = Time(sec=7 + length, nanosec=123_456_789 - length)
        values = (0.01 * length, -0.2, math.pi - length)
        msg = deserialize_message(_vector3_stamped_cdr(stamp, "w" * length, *values), Vector3Stamped)
        assert (msg.header.stamp, msg.header.frame_id) == (stamp, "w" * length)
        assert (msg.vector.x, msg.vector.y, msg.vector.z) == values


def test_the_viewer_reads_a_reference_from_its_cdr_as_rclpy_does():
    """The viewer reads /dmr/reference's stamp and first point from the CDR bytes itself: the
    controller's reference sample from it (from_point) is the one from rclpy's deserialization, for
    frame ids and joint names of every length modulo the alignment; a message without points
    gives no point."""
    from rclpy.serialization import deserialize_message, serialize_message
    from trajectory_msgs.msg import MultiDOFJointTrajectory

    from dmr_bringup.viewer_node import _reference_cdr
    from dmr_controller.messages import from_point, to_point
    from dmr_controller.trajectory import make_trajectory

    traj = make_trajectory({"type": "sinusoid", "speed": 0.15, "polar_origin": [-2.0, 0.0]}, 20.0, 0.05, 0.07)
    for k in range(9):
        msg = MultiDOFJointTrajectory()
        msg.header.frame_id = "w" * k
        msg.header.stamp.sec, msg.header.stamp.nanosec = 100 + k, 1000 * k
        msg.joint_names = ["j" * (k + j) for j in range(k % 3)]
        msg.points = [to_point(traj.sample(0.7 * k + 0.01 * j), 0.05, 0.07) for j in range(1 + k % 2)]
        data = serialize_message(msg)
        ours, theirs = _reference_cdr(data), deserialize_message(data, MultiDOFJointTrajectory)
        assert ours.stamp == theirs.header.stamp
        assert from_point(ours.point, (-2.0, 0.0)) == from_point(theirs.points[0], (-2.0, 0.0))
    msg.points = []
    assert _reference_cdr(serialize_message(msg)).point is None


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
