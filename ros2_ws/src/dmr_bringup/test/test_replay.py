"""`./dmr replay`: timing, rate, /clock, filters, and clear errors; real DDS, replay in its own process."""

import subprocess
import sys
import time

import numpy as np
import pytest
import rclpy
from geometry_msgs.msg import PoseStamped
from rclpy.parameter import Parameter
from rclpy.serialization import serialize_message

from dmr_bringup.bag import BagWriter

STAMPS = [0.0, 0.1, 0.25, 0.3, 0.7, 1.0, 1.05, 1.5, 1.9, 2.0]
T0 = 1_000_000_000_000  # bag time origin, ns


def make_bag(path):
    bag = BagWriter(path)
    bag.add_topic("/vrpn_mocap/leader/pose", "geometry_msgs/msg/PoseStamped")
    bag.add_topic("/dmr/wheel_voltage_cmd", "sensor_msgs/msg/JointState")
    for i, t in enumerate(STAMPS):
        msg = PoseStamped()
        msg.pose.position.x = float(i)
        bag.write("/vrpn_mocap/leader/pose", serialize_message(msg), T0 + int(t * 1e9))
    from sensor_msgs.msg import JointState

    bag.write("/dmr/wheel_voltage_cmd", serialize_message(JointState()), T0 + 500_000_000)
    bag.close()
    return path


def replay(bag, *args):
    # --delay 3: a new DDS participant on a busy machine can take more than a second to be discovered
    cmd = [sys.executable, "-m", "dmr_bringup.cli", "replay", str(bag), "--delay", "3", *args]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def collect(ros, proc, topic="/vrpn_mocap/leader/pose", msg_type=PoseStamped, timeout=30, stderr=None):
    # each message with its send time (the DDS source timestamp, s): the replay's timing, not this
    # subscriber's wake-ups, which on a loaded host were late by up to 30 ms
    arrivals = []
    sub = ros.create_subscription(msg_type, topic, lambda m, info: arrivals.append((info["source_timestamp"] * 1e-9, m)), 50)
    deadline = time.monotonic() + timeout
    while proc.poll() is None and time.monotonic() < deadline:
        rclpy.spin_once(ros, timeout_sec=0.005)
    for _ in range(20):
        rclpy.spin_once(ros, timeout_sec=0.01)
    ros.destroy_subscription(sub)
    out, err = proc.communicate(timeout=10)
    assert proc.returncode == 0, err
    if stderr is not None:
        stderr.append(err)
    return arrivals


@pytest.mark.parametrize("rate", [1.0, 2.0])
def test_timing_is_reproduced_and_scales_with_rate(tmp_path, ros, rate):
    bag = make_bag(tmp_path / "b.mcap")
    arrivals = collect(ros, replay(bag, "--rate", str(rate), "--topics", "/vrpn_mocap/leader/pose"))
    assert [m.pose.position.x for _, m in arrivals] == list(range(len(STAMPS)))  # all, in order, as recorded
    got = np.diff([t for t, _ in arrivals])
    want = np.diff(STAMPS) / rate
    assert np.median(np.abs(got - want)) < 0.004 and np.max(np.abs(got - want)) < 0.03, (got, want)


def test_clock_drives_a_sim_time_node(tmp_path, ros):
    bag = make_bag(tmp_path / "b.mcap")
    sim = rclpy.create_node("sim_time_listener", parameter_overrides=[Parameter("use_sim_time", value=True)])
    proc = replay(bag, "--clock", "--start-offset", "0.2")
    readings = []
    deadline = time.monotonic() + 30
    while proc.poll() is None and time.monotonic() < deadline:
        rclpy.spin_once(sim, timeout_sec=0.01)
        readings.append(sim.get_clock().now().nanoseconds)
    proc.communicate(timeout=10)
    sim.destroy_node()
    seen = [r for r in readings if r > 0]
    assert seen, "the sim-time node never saw /clock"
    assert T0 + 0.2e9 <= min(seen) and max(seen) <= T0 + 2.0e9 + 1
    assert max(seen) - min(seen) > 1.0e9  # it advanced with the bag


def test_remap_and_exclude(tmp_path, ros):
    bag = make_bag(tmp_path / "b.mcap")
    arrivals = collect(
        ros,
        replay(
            bag, "--remap", "/vrpn_mocap/leader/pose:=/replayed/pose", "--exclude-topics", "/dmr/wheel_voltage_cmd", "--duration", "0.5"
        ),
        topic="/replayed/pose",
    )
    assert [m.pose.position.x for _, m in arrivals] == [0.0, 1.0, 2.0, 3.0]


def test_clear_errors(tmp_path):
    bag = make_bag(tmp_path / "b.mcap")
    truncated = tmp_path / "t.mcap"
    truncated.write_bytes(bag.read_bytes()[: len(bag.read_bytes()) // 2])
    for args, message in [
        ((str(truncated),), "bag recover"),
        ((str(bag), "--topics", "/nope"), "no topic /nope"),
        ((str(tmp_path / "missing.mcap"),), "No such file"),
    ]:
        result = subprocess.run([sys.executable, "-m", "dmr_bringup.cli", "replay", *args], capture_output=True, text=True, timeout=60)
        assert result.returncode == 2 and message in result.stderr, result.stderr
    other = tmp_path / "o.mcap"
    from mcap.writer import Writer

    with open(other, "wb") as f:
        w = Writer(f)
        w.start(profile="", library="x")
        w.finish()
    result = subprocess.run([sys.executable, "-m", "dmr_bringup.cli", "replay", str(other)], capture_output=True, text=True)
    assert result.returncode == 2 and "not 'ros2'" in result.stderr


def test_says_which_topics_nobody_listened_to(tmp_path, ros):
    bag = make_bag(tmp_path / "b.mcap")
    err = []
    arrivals = collect(ros, replay(bag), stderr=err)  # the test listens to the pose only
    assert [m.pose.position.x for _, m in arrivals] == list(range(len(STAMPS)))
    assert "nobody subscribes to /dmr/wheel_voltage_cmd" in err[0] and "/vrpn_mocap/leader/pose" not in err[0], err
