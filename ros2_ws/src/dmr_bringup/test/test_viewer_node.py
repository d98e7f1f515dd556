"""The viewer node as its own process, fed over real topics with chosen stamps."""

import signal

import pytest
from dmr_common.conversions import pose_msg, seconds_to_stamp, stamp_seconds
from dmr_common.topics import REFERENCE, TRACKED_POSES, TRACKING_ERROR
from geometry_msgs.msg import PoseArray, Vector3Stamped
from trajectory_msgs.msg import MultiDOFJointTrajectory

from dmr_controller.messages import JOINTS, to_point
from dmr_controller.trajectory import make_trajectory


def _fed_viewer(spawn, ros, wait_for, poll_period):
    """A viewer process taking its inputs every `poll_period`, matched to publishers of ours and
    drawing: send(t, k, dx) publishes the k-th reference of a line and a tracked pose dx ahead of
    it, both at stamp t; drawn(since): the /dmr/tracking_error messages of the poses stamped
    `since` or later, in the order they came."""
    proc = spawn("dmr_bringup.viewer_node", "--ros-args", "-p", f"poll_period:={poll_period}", "-p", "port:=0")
    pubs = {t.name: ros.create_publisher(t.msg_class, t.name, t.qos()) for t in (REFERENCE, TRACKED_POSES)}
    errors = []
    ros.create_subscription(Vector3Stamped, TRACKING_ERROR.name, errors.append, TRACKING_ERROR.qos())

    def matched():
        return all(p.get_subscription_count() > 0 for p in pubs.values()) and ros.count_publishers(TRACKING_ERROR.name) > 0

    assert wait_for(matched, 30, spin=ros), proc.output()
    traj = make_trajectory({"type": "line", "speed": 0.15, "polar_origin": [-2.0, 0.0]}, 20, 0.05, 0.05)

    def send(t, k, dx):
        ref = traj.sample(0.1 * k)
        plan = MultiDOFJointTrajectory(joint_names=list(JOINTS), points=[to_point(ref, 0.05, 0.05)])
        plan.header.stamp = seconds_to_stamp(t)
        pubs[REFERENCE.name].publish(plan)
        wait_for(lambda: False, 0.01, spin=ros)
        follower = plan.points[0].transforms[1].translation
        poses = PoseArray(poses=[pose_msg(ref.x + dx, ref.y, ref.th1), pose_msg(follower.x, follower.y, ref.th2)])
        poses.header.stamp = seconds_to_stamp(t)
        pubs[TRACKED_POSES.name].publish(poses)
        wait_for(lambda: False, 0.03, spin=ros)

    # matched here may be before the viewer has matched us (a volatile sample then is lost): a
    # pose before the run's, again until it is drawn
    assert wait_for(lambda: send(50.0, 0, 0.0) or errors, 10 + poll_period, spin=ros), proc.output()

    def drawn(since):
        return [e for e in errors if stamp_seconds(e.header.stamp) >= since]

    return proc, send, drawn


@pytest.mark.parametrize("poll_period", [0.0, 0.05])
def test_each_tracked_pose_is_drawn_against_its_reference_in_order(spawn, ros, wait_for, poll_period):
    """The scene's periodic inputs taken in batches every poll_period (the default) or one wake a
    message (0): either way every tracked pose is drawn, in order, against the reference of its
    stamp, which /dmr/tracking_error (one per drawn pose) shows."""
    proc, send, drawn = _fed_viewer(spawn, ros, wait_for, poll_period)
    stamps = [100.0 + 0.1 * k for k in range(20)]
    offsets = [0.005 * (k + 1) for k in range(20)]  # the leader this far ahead of its reference, in x
    for k, (t, dx) in enumerate(zip(stamps, offsets)):
        send(t, k, dx)
    assert wait_for(lambda: len(drawn(stamps[0])) >= len(stamps), 10, spin=ros), (len(drawn(stamps[0])), proc.output()[-2000:])
    errors = drawn(stamps[0])
    assert [stamp_seconds(e.header.stamp) for e in errors] == pytest.approx(stamps)
    assert [e.vector.x for e in errors] == pytest.approx(offsets, abs=1e-9)
    assert max(abs(e.vector.y) + abs(e.vector.z) for e in errors) < 1e-9


def test_what_came_in_before_a_stop_is_drawn(spawn, ros, wait_for):
    """Stopped (Ctrl-C, as the launcher stops it), the viewer draws what came in since its last
    batch before it goes: the last poses of a lockstep run come in after it."""
    proc, send, drawn = _fed_viewer(spawn, ros, wait_for, 3.0)  # just after a batch: the next is 3 s away
    stamps = [200.0 + 0.1 * k for k in range(5)]
    for k, t in enumerate(stamps):
        send(t, k, 0.01)
    proc.stop(signal.SIGINT)
    assert proc.popen.returncode == 0, proc.output()[-2000:]
    wait_for(lambda: len(drawn(stamps[0])) >= len(stamps), 5, spin=ros)
    assert [stamp_seconds(e.header.stamp) for e in drawn(stamps[0])] == pytest.approx(stamps), proc.output()[-2000:]
