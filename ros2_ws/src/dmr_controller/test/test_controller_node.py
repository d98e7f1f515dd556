"""The controller node as its own process, fed over real topics with chosen stamps."""

from dmr_common.conversions import pose_msg, seconds_to_stamp
from dmr_common.topics import REFERENCE, TRACKED_POSES, VELOCITY_ESTIMATE, WHEEL_TORQUE, WHEEL_VOLTAGE
from geometry_msgs.msg import PoseArray, TwistWithCovarianceStamped
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import MultiDOFJointTrajectory

from dmr_controller.messages import JOINTS, to_point
from dmr_controller.trajectory import make_trajectory


def test_an_old_voltage_after_a_newer_one_is_no_link_down(spawn, ros, wait_for):
    """The bridge's voltage messages say the link is alive; a bridge working off a backlog
    publishes an old command's voltage after a newer one. The freshness is the newest stamp: with
    the last message's stamp instead, the step 0.1 s after the newer voltage saw none for 0.7 s
    and gave zero torque ("link down?"), as the real-time graph did at its start under load."""
    proc = spawn("dmr_controller.controller_node")
    pubs = {
        t.name: ros.create_publisher(t.msg_class, t.name, t.qos()) for t in (REFERENCE, TRACKED_POSES, VELOCITY_ESTIMATE, WHEEL_VOLTAGE)
    }
    torques = []
    ros.create_subscription(JointState, WHEEL_TORQUE.name, torques.append, WHEEL_TORQUE.qos())
    matched = lambda: all(p.get_subscription_count() > 0 for p in pubs.values()) and ros.count_publishers(WHEEL_TORQUE.name) > 0  # noqa: E731
    assert wait_for(matched, 30, spin=ros), proc.output()

    def voltage(stamp):
        msg = JointState(name=list(JOINTS), effort=[1.0, 1.0])
        msg.header.stamp = seconds_to_stamp(stamp)
        pubs[WHEEL_VOLTAGE.name].publish(msg)

    traj = make_trajectory({"type": "line", "speed": 0.15, "polar_origin": [-2.0, 0.0]}, 20, 0.05, 0.05)
    ref = traj.sample(5.0)
    t = 100.0
    voltage(t - 0.1)
    voltage(t - 0.7)  # the backlog's: older, and last
    plan = MultiDOFJointTrajectory(joint_names=list(JOINTS), points=[to_point(ref, 0.05, 0.05)])
    plan.header.stamp = seconds_to_stamp(t - 0.05)
    pubs[REFERENCE.name].publish(plan)
    follower = plan.points[0].transforms[1].translation
    poses = PoseArray(poses=[pose_msg(ref.x - 0.05, ref.y, ref.th1), pose_msg(follower.x - 0.05, follower.y, ref.th2)])
    poses.header.stamp = seconds_to_stamp(t)
    pubs[TRACKED_POSES.name].publish(poses)
    wait_for(lambda: False, 0.3, spin=ros)  # the inputs before the step's trigger
    estimate = TwistWithCovarianceStamped()
    estimate.header.stamp = seconds_to_stamp(t)
    estimate.twist.twist.linear.x = ref.v1
    pubs[VELOCITY_ESTIMATE.name].publish(estimate)
    step = lambda: [m for m in torques if m.header.stamp.sec == int(t)]  # noqa: E731
    assert wait_for(lambda: step(), 10, spin=ros), proc.output()
    assert any(abs(e) > 1e-3 for e in step()[0].effort), (list(step()[0].effort), proc.output()[-2000:])
