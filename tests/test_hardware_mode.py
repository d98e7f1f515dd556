"""`./dmr launch hardware` against a pty, with the robot emulator as its own process (as a real
robot would be) and the test publishing the poses as a motion-capture driver would."""

import json
import os
import subprocess
import sys
import threading
import time

from geometry_msgs.msg import PoseStamped

DOMAIN = int(os.environ["DMR_TEST_GRAPH_DOMAIN"]) + 55  # a domain nobody else uses (the graph tests add at most 45)


def commands(path):
    if not path.exists():
        return []
    return [e for e in map(json.loads, path.read_text().splitlines()) if "seq" in e]


def launch_hardware(tmp_path, port, *extra, env=None):
    cmd = [sys.executable, "-m", "dmr_bringup.cli", "launch", "hardware", "--port", str(port), "--yes",
           "--record", str(tmp_path), "--view-port", "0", *extra]  # fmt: skip
    return subprocess.run(cmd, capture_output=True, text=True, timeout=180, env=env)


def test_hardware_mode_drives_a_robot_on_a_serial_port(tmp_path, spawn, wait_for, ros):
    link, log = tmp_path / "xbee", tmp_path / "robot.jsonl"
    spawn("dmr_xbee_bridge.robot_emulator", "--create-pty", link, "--log", log)
    assert wait_for(link.exists, 10)
    pubs = {n: ros.create_publisher(PoseStamped, f"/vrpn_mocap/{n}/pose", 10) for n in ("leader", "follower")}
    stop = threading.Event()

    def mocap():  # the robots standing at the start of the plan, seen at 20 Hz
        while not stop.is_set():
            for name, x in (("leader", 0.0), ("follower", -0.1)):
                msg = PoseStamped()
                msg.header.stamp = ros.get_clock().now().to_msg()
                msg.header.frame_id = "world"
                msg.pose.position.x = x
                msg.pose.orientation.w = 1.0
                pubs[name].publish(msg)
            time.sleep(0.05)

    thread = threading.Thread(target=mocap, daemon=True)
    thread.start()
    try:
        env = {**os.environ, "ROS_DOMAIN_ID": os.environ["ROS_DOMAIN_ID"]}
        result = launch_hardware(tmp_path, link, "--duration", "4", "--pose-timeout", "20", env=env)
    finally:
        stop.set()
        thread.join()
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-2000:]
    started = [line for line in result.stdout.splitlines() if line.startswith("dmr: started")]
    assert started
    got = commands(log)
    enabled = [c for c in got if c["enabled"]]
    assert enabled, "the robot was never commanded"
    first = enabled[0]["t"]
    assert all(not c["enabled"] and c["u_right"] == 0.0 for c in got if c["t"] < first)  # 0 V until the start
    assert any(c["t"] < first for c in got)  # and it had been told so before
    assert not got[-1]["enabled"] and got[-1]["u_right"] == 0.0  # the bridge stopped it at the end
    assert all(abs(c["u_right"]) <= 5 and abs(c["u_left"]) <= 5 for c in got)


def test_hardware_mode_refuses_to_start_without_poses(tmp_path, spawn, wait_for):
    link = tmp_path / "xbee"
    spawn("dmr_xbee_bridge.robot_emulator", "--create-pty", link)
    assert wait_for(link.exists, 10)
    env = {**os.environ, "ROS_DOMAIN_ID": str(DOMAIN)}
    result = launch_hardware(tmp_path, link, "--pose-timeout", "3", "--follower-pose-topic", "/mocap/trailer", env=env)
    assert result.returncode == 1
    assert "no pose on /vrpn_mocap/leader/pose, /mocap/trailer" in result.stderr


def test_hardware_mode_needs_a_port(tmp_path):
    result = subprocess.run([sys.executable, "-m", "dmr_bringup.cli", "launch", "hardware"], capture_output=True, text=True)
    assert result.returncode == 2 and "--port" in result.stderr
    # a port that is not there stops it at once, naming it (it had started the graph and waited 15 s for poses)
    missing = str(tmp_path / "ttyUSB9")
    result = subprocess.run(
        [sys.executable, "-m", "dmr_bringup.cli", "launch", "hardware", "--port", missing, "--yes"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode == 2 and f"--port {missing}: no such device (serial ports on this machine: " in result.stderr, result.stderr
    assert "[recorder]" not in result.stdout + result.stderr  # no node was started
