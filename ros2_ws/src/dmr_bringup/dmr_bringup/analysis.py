"""From a recorded bag to the series and metrics of the closed-loop simulation.

The reference of each control period (/dmr/reference, stamped t_k) is matched with the ground
truth, estimate, measurement and voltage of the same period: the same stamp in lockstep runs,
the nearest earlier message in real time. Without ground truth (hardware) the mocap pose stands
in for the truth, so tracking and effort are still reported.
"""

from __future__ import annotations

import bisect
import math

import numpy as np
from dmr_common import topics as T
from dmr_common.conversions import pose_msg, quaternion_to_yaw, seconds_to_stamp, stamp_seconds, twist_covariance
from dmr_common.topics import message_class
from rclpy.serialization import deserialize_message

from .bag import read_messages
from .closed_loop import compute_metrics


def _stamp(msg):
    return stamp_seconds(msg.header.stamp)


def load(path, topics=None):
    """{topic: [(stamp seconds, message), ...]} sorted by stamp; `topics`: only those."""
    out = {}
    for topic, type_name, data, _ in read_messages(path, topics):
        msg = deserialize_message(data, message_class(type_name))
        if hasattr(msg, "header"):
            out.setdefault(topic, []).append((_stamp(msg), msg))
    for items in out.values():
        items.sort(key=lambda x: x[0])
    return out


def send_times(path, topics) -> dict:
    """{topic: {stamp ns: publish time ns}}: when the node sent each message (the bag's publish
    time, the DDS source timestamp on the host clock) by the stamp it carries (/clock's: its own
    time); the first message of a stamp (the voltage of a frame the bridge wrote, not a keepalive's)."""
    out = {t: {} for t in topics}
    for topic, type_name, data, _, publish_time in read_messages(path, topics, publish_time=True):
        msg = deserialize_message(data, message_class(type_name))
        stamp = msg.clock if topic == T.CLOCK.name else msg.header.stamp
        out[topic].setdefault(stamp.sec * 1_000_000_000 + stamp.nanosec, publish_time)
    return out


def _at(items, t, tolerance=0.2):
    """The message with stamp t, else the latest before it (within tolerance)."""
    if not items:
        return None
    stamps = [s for s, _ in items]
    i = bisect.bisect_right(stamps, t + 1e-6) - 1
    if i < 0 or t - stamps[i] > tolerance:
        return None
    return items[i][1]


# what series() and link_statistics() read, and all that series() and bag_metrics() decode (the
# plan, the tracked poses, the torques, the viewer's markers were most of a bag's decoding, for
# nothing)
METRIC_TOPICS = tuple(
    t.name
    for t in (
        T.REFERENCE,
        T.TRUTH_LEADER,
        T.LEADER_POSE,
        T.VELOCITY_ESTIMATE,
        T.LEADER_TWIST,
        T.WHEEL_VOLTAGE,
        T.TRUTH_FOLLOWER,
        T.FOLLOWER_POSE,
        T.DIAGNOSTICS,
    )
)


def series(path, msgs=None) -> dict:
    """Per control period arrays (while the plan runs: its end sample, held after it, counts once);
    `msgs` is load(path) when the caller already has it."""
    msgs = load(path, METRIC_TOPICS) if msgs is None else msgs
    refs = msgs.get(T.REFERENCE.name, [])
    if not refs:
        raise ValueError(f"{path}: no /dmr/reference messages: nothing to compare against")
    truth_topic = T.TRUTH_LEADER.name if msgs.get(T.TRUTH_LEADER.name) else T.LEADER_POSE.name
    rows = []
    for t, ref in refs:
        truth = _at(msgs.get(truth_topic, []), t)
        if truth is None or not ref.points:
            continue
        pose = truth.pose.pose if hasattr(truth.pose, "pose") else truth.pose
        p = ref.points[0]
        est = _at(msgs.get(T.VELOCITY_ESTIMATE.name, []), t)
        meas = _at(msgs.get(T.LEADER_TWIST.name, []), t)
        volt = _at(msgs.get(T.WHEEL_VOLTAGE.name, []), t)
        v1 = truth.twist.twist.linear.x if hasattr(truth, "twist") else math.nan
        w1 = truth.twist.twist.angular.z if hasattr(truth, "twist") else math.nan
        u = list(volt.effort) if volt is not None and len(volt.effort) == 2 else [0.0, 0.0]
        foll = _at(msgs.get(T.TRUTH_FOLLOWER.name, []) or msgs.get(T.FOLLOWER_POSE.name, []), t)
        fpose = None if foll is None else (foll.pose.pose if hasattr(foll.pose, "pose") else foll.pose)
        cov = est.twist.covariance if est else [math.nan] * 36
        x2_d, y2_d = p.transforms[1].translation.x, p.transforms[1].translation.y
        rows.append(
            (
                p.time_from_start.sec + p.time_from_start.nanosec * 1e-9,
                pose.position.x,
                pose.position.y,
                quaternion_to_yaw(pose.orientation),
                p.transforms[0].translation.x,
                p.transforms[0].translation.y,
                quaternion_to_yaw(p.transforms[0].rotation),
                v1,
                w1,
                est.twist.twist.linear.x if est else math.nan,
                est.twist.twist.angular.z if est else math.nan,
                meas.twist.linear.x if meas else math.nan,
                meas.twist.angular.z if meas else math.nan,
                u[0],
                u[1],
                fpose.position.x if fpose else math.nan,
                fpose.position.y if fpose else math.nan,
                x2_d,
                y2_d,
                cov[0],
                cov[5],
                cov[35],
            )
        )
    # the plan's end sample again (the planner holds it once the plan is over; a real-time run
    # stops a few periods later): the robot drives on past it, which is no tracking error
    rows = [row for k, row in enumerate(rows) if k == 0 or row[0] > rows[k - 1][0]]
    if not rows:
        raise ValueError(f"{path}: no reference could be matched with a pose")
    keys = (
        "t",
        "x",
        "y",
        "th1",
        "x_d",
        "y_d",
        "th1_d",
        "v1",
        "w1",
        "v_est",
        "w_est",
        "v_meas",
        "w_meas",
        "u_r",
        "u_l",
        "x2",
        "y2",
        "x2_d",
        "y2_d",
        "cov_vv",
        "cov_vw",
        "cov_ww",
    )
    arr = np.array(rows, dtype=float)
    rec = {k: arr[:, i] for i, k in enumerate(keys)}
    return rec


def link_statistics(msgs) -> dict:
    """The bridge's last link report (/diagnostics, 'xbee_bridge: link') in load()'s output, as
    numbers where they are."""
    last = {}
    for _, msg in msgs.get(T.DIAGNOSTICS.name, []):
        for status in msg.status:
            if status.name == "xbee_bridge: link":
                last = {kv.key: kv.value for kv in status.values}
                last["message"] = status.message
    out = {}
    for k, v in last.items():
        try:
            out[k] = float(v)
        except ValueError:
            out[k] = v
    return out


def bag_metrics(path, transient=10.0, rec=None, msgs=None) -> dict:
    """simulate()'s metrics for a bag (plus link statistics); pass load()/series() results to
    avoid decoding the bag again."""
    msgs = load(path, METRIC_TOPICS) if msgs is None else msgs
    rec = series(path, msgs) if rec is None else rec
    # a hardware bag has no truth; a graph's bag may miss one estimate (a period whose message was
    # late or lost): the estimate's metrics are then over the periods that have one
    has_truth = bool(np.isfinite(rec["v1"]).any())
    has_est = has_truth and bool(np.isfinite(rec["v_est"]).any()) and bool(np.isfinite(rec["v_meas"]).any())
    metrics = compute_metrics(
        rec if has_est else {k: v for k, v in rec.items() if k != "v_est"}, transient, "particle_filter" if has_est else "ideal"
    )
    metrics["samples"] = int(len(rec["t"]))
    link = link_statistics(msgs)
    if link:
        metrics["link"] = link
    return metrics


def write_bag(result, path, h1=0.05, h2=0.05):
    """A library run (closed_loop.SimResult) as a bag with the graph's topics, so that every bag
    tool (report, replay, Foxglove) works on it too."""
    from geometry_msgs.msg import TwistStamped, TwistWithCovarianceStamped
    from nav_msgs.msg import Odometry
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState
    from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint

    from dmr_controller.messages import JOINTS, desired_transforms

    from .bag import BagWriter

    s = result.series
    bag = BagWriter(path)
    for topic in (T.REFERENCE, T.TRUTH_LEADER, T.TRUTH_FOLLOWER, T.VELOCITY_ESTIMATE, T.LEADER_TWIST, T.WHEEL_VOLTAGE):
        bag.add_topic(topic.name, topic.type)
    for k, t in enumerate(s["t"]):
        stamp, ns = seconds_to_stamp(float(t)), int(round(float(t) * 1e9))
        ref = MultiDOFJointTrajectory(joint_names=list(JOINTS))
        ref.header.stamp = stamp
        point = MultiDOFJointTrajectoryPoint()
        point.transforms = desired_transforms(s["x_d"][k], s["y_d"][k], float(s["th1_d"][k]), float(s["th2_d"][k]), h1, h2)
        point.time_from_start.sec, point.time_from_start.nanosec = stamp.sec, stamp.nanosec
        ref.points = [point]
        msgs = [(T.REFERENCE.name, ref)]
        for topic, (x, y, yaw), (v, w) in (
            (T.TRUTH_LEADER.name, (s["x"][k], s["y"][k], s["th1"][k]), (s["v1"][k], s["w1"][k])),
            (T.TRUTH_FOLLOWER.name, (s["x2"][k], s["y2"][k], s["th2"][k]), (0.0, 0.0)),
        ):
            odom = Odometry()
            odom.header.stamp = stamp
            odom.header.frame_id = T.WORLD_FRAME
            odom.pose.pose = pose_msg(x, y, yaw)
            odom.twist.twist.linear.x, odom.twist.twist.angular.z = float(v), float(w)
            msgs.append((topic, odom))
        est = TwistWithCovarianceStamped()
        est.header.stamp = stamp
        est.twist.twist.linear.x, est.twist.twist.angular.z = float(s["v_est"][k]), float(s["w_est"][k])
        est.twist.covariance = twist_covariance(((s["cov_vv"][k], s["cov_vw"][k]), (s["cov_vw"][k], s["cov_ww"][k])))
        meas = TwistStamped()
        meas.header.stamp = stamp
        meas.twist.linear.x, meas.twist.angular.z = float(s["v_meas"][k]), float(s["w_meas"][k])
        volt = JointState(name=list(T.WHEELS), effort=[float(s["u_r"][k]), float(s["u_l"][k])])
        volt.header.stamp = stamp
        msgs += [(T.VELOCITY_ESTIMATE.name, est), (T.LEADER_TWIST.name, meas), (T.WHEEL_VOLTAGE.name, volt)]
        for topic, msg in msgs:
            bag.write(topic, serialize_message(msg), ns)
    bag.close()
    return path
