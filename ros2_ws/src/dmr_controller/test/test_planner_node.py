"""The planner node as its own process, in lockstep, over real topics."""

from dmr_common.conversions import seconds_to_stamp, stamp_seconds
from dmr_common.topics import CLOCK, REFERENCE, START
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Empty
from trajectory_msgs.msg import MultiDOFJointTrajectory


def test_in_lockstep_the_first_reference_waits_for_the_start(spawn, ros, wait_for):
    """dmr_sim publishes /clock(0) at its own start, while the graph may still be discovering
    itself; the planner answers it only at /dmr/start (after the start handshake), once, and then
    each new tick. Answered at once, its reference reached the readers matched so far (the
    recorder) and not a controller matched a moment later: period 0 waited dmr_sim's frame_timeout
    and ran at 0 V."""
    proc = spawn("dmr_controller.planner_node", "--ros-args", "-p", "lockstep:=true", "-p", "duration:=5.0")
    clock = ros.create_publisher(Clock, CLOCK.name, CLOCK.qos(writer=True))
    start = ros.create_publisher(Empty, START.name, START.qos(writer=True))
    references = []
    ros.create_subscription(MultiDOFJointTrajectory, REFERENCE.name, references.append, REFERENCE.qos())
    matched = lambda: clock.get_subscription_count() > 0 and start.get_subscription_count() > 0 and ros.count_publishers(REFERENCE.name) > 0  # noqa: E731
    assert wait_for(matched, 30, spin=ros), proc.output()

    def tick(t):
        clock.publish(Clock(clock=seconds_to_stamp(t)))

    tick(0.0)  # dmr_sim at its start
    wait_for(lambda: bool(references), 1.0, spin=ros)
    assert references == [], "a reference before /dmr/start"
    start.publish(Empty())
    assert wait_for(lambda: bool(references), 10, spin=ros), proc.output()
    tick(0.0)  # dmr_sim's period 0: the same tick, answered already
    tick(0.1)
    assert wait_for(lambda: len(references) >= 2, 10, spin=ros), proc.output()
    wait_for(lambda: len(references) > 2, 0.5, spin=ros)
    assert [round(stamp_seconds(r.header.stamp), 6) for r in references] == [0.0, 0.1]
    assert references[0].points[0].time_from_start.sec == 0 and references[0].points[0].time_from_start.nanosec == 0
