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
from rclpy.serialization import deserialize_message

from .bag import get_message, read_messages
from .closed_loop import compute_metrics


def _yaw(q):
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def _stamp(msg):
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


def load(path):
    """{topic: [(stamp seconds, message), ...]} sorted by stamp."""
    out = {}
    for topic, type_name, data, _ in read_messages(path):
        msg = deserialize_message(data, get_message(type_name))
        if hasattr(msg, "header"):
            out.setdefault(topic, []).append((_stamp(msg), msg))
    for items in out.values():
        items.sort(key=lambda x: x[0])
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


def series(path) -> dict:
    msgs = load(path)
    refs = msgs.get("/dmr/reference", [])
    if not refs:
        raise ValueError(f"{path}: no /dmr/reference messages: nothing to compare against")
    truth_topic = "/dmr/ground_truth/leader" if msgs.get("/dmr/ground_truth/leader") else "/vrpn_mocap/leader/pose"
    rows = []
    for t, ref in refs:
        truth = _at(msgs.get(truth_topic, []), t)
        if truth is None or not ref.points:
            continue
        pose = truth.pose.pose if hasattr(truth.pose, "pose") else truth.pose
        p = ref.points[0]
        est = _at(msgs.get("/dmr/velocity_estimate", []), t)
        meas = _at(msgs.get("/vrpn_mocap/leader/twist", []), t)
        volt = _at(msgs.get("/dmr/wheel_voltage_cmd", []), t)
        v1 = truth.twist.twist.linear.x if hasattr(truth, "twist") else math.nan
        w1 = truth.twist.twist.angular.z if hasattr(truth, "twist") else math.nan
        u = list(volt.effort) if volt is not None and len(volt.effort) == 2 else [0.0, 0.0]
        foll = _at(msgs.get("/dmr/ground_truth/follower", []) or msgs.get("/vrpn_mocap/follower/pose", []), t)
        fpose = None if foll is None else (foll.pose.pose if hasattr(foll.pose, "pose") else foll.pose)
        cov = est.twist.covariance if est else [math.nan] * 36
        x2_d, y2_d = p.transforms[1].translation.x, p.transforms[1].translation.y
        rows.append(
            (
                p.time_from_start.sec + p.time_from_start.nanosec * 1e-9,
                pose.position.x,
                pose.position.y,
                _yaw(pose.orientation),
                p.transforms[0].translation.x,
                p.transforms[0].translation.y,
                _yaw(p.transforms[0].rotation),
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
    rec["saturated"] = (np.abs(rec["u_r"]) >= 4.999) | (np.abs(rec["u_l"]) >= 4.999)
    return rec


def bag_metrics(path, transient=10.0, rec=None) -> dict:
    rec = series(path) if rec is None else rec
    has_truth = np.all(np.isfinite(rec["v1"]))
    has_est = has_truth and np.all(np.isfinite(rec["v_est"])) and np.all(np.isfinite(rec["v_meas"]))
    metrics = compute_metrics(
        rec if has_est else {k: v for k, v in rec.items() if k != "v_est"}, transient, "particle_filter" if has_est else "ideal"
    )
    metrics["samples"] = int(len(rec["t"]))
    return metrics
