"""Bridge and robot emulator as separate processes over a real pseudo-terminal, torques over DDS."""

import json
import math
import signal
import threading
import time

import pytest
from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import JointState

RATE_HZ = 10.0
TIMEOUT = 0.3


def read_log(path):
    if not path.exists():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def commands(path):
    return [e for e in read_log(path) if "seq" in e]


class TorqueStream:
    """Publishes a torque command at `rate` Hz from a thread until stopped."""

    def __init__(self, node, tau, rate=10.0, speeds=()):
        self.pub = node.create_publisher(JointState, "/dmr/wheel_torque_cmd", 10)
        self.tau, self.rate, self.speeds = tau, rate, speeds
        self.last_publish = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self):
        while not self._stop.is_set():
            msg = JointState(name=["right_wheel", "left_wheel"], effort=list(self.tau), velocity=list(self.speeds))
            self.pub.publish(msg)
            self.last_publish = time.monotonic()
            time.sleep(1.0 / self.rate)

    def __enter__(self):
        self._thread.start()
        return self

    def stop(self):
        self._stop.set()
        self._thread.join()

    def __exit__(self, *exc):
        self.stop()


@pytest.fixture
def link(tmp_path, spawn, wait_for):
    path, log = tmp_path / "robot", tmp_path / "robot.jsonl"
    emulator = spawn("dmr_xbee_bridge.robot_emulator", "--create-pty", path, "--log", log)
    assert wait_for(path.exists, 10), emulator.output()
    bridge = spawn(
        "dmr_xbee_bridge.bridge_node", "--ros-args", "-p", f"port:={path}", "-p", f"rate_hz:={RATE_HZ}", "-p", f"command_timeout:={TIMEOUT}"
    )
    assert wait_for(lambda: len(commands(log)) >= 6, 15), bridge.output()
    return {"path": path, "log": log, "emulator": emulator, "bridge": bridge}


def enabled_once(log, ros, wait_for, timeout=15):
    return wait_for(lambda: any(c["enabled"] for c in commands(log)), timeout, spin=ros)


def test_rate_limits_and_stop_on_silence(link, ros, wait_for):
    log = link["log"]
    quiet = commands(log)
    with TorqueStream(ros, (0.5, -0.02)) as stream:  # 0.5 N m is beyond 5 V: must be clamped
        assert enabled_once(log, ros, wait_for), link["bridge"].output()
        t0 = time.monotonic()
        time.sleep(3.0)
        window = [c for c in commands(log) if c["t"] >= t0]
        stream.stop()
        stopped_at = stream.last_publish
    assert wait_for(lambda: any(not c["enabled"] and c["t"] > stopped_at for c in commands(log)), 3)
    # commands arrive at 10 Hz +-10 % while the controller streams, and as keep-alive when quiet
    rate = (len(window) - 1) / (window[-1]["t"] - window[0]["t"])
    assert 0.9 * RATE_HZ <= rate <= 1.1 * RATE_HZ, (rate, [round(b["t"] - a["t"], 3) for a, b in zip(window, window[1:])])
    quiet = quiet[1:]  # the first frame is the "motors off" sent on opening the port, not a keep-alive
    keepalive = (len(quiet) - 1) / (quiet[-1]["t"] - quiet[0]["t"])
    assert 0.9 * RATE_HZ <= keepalive <= 1.1 * RATE_HZ, (keepalive, [round(b["t"] - a["t"], 3) for a, b in zip(quiet, quiet[1:])])
    assert all(abs(c["u_right"]) <= 5.0 and abs(c["u_left"]) <= 5.0 for c in commands(log))
    assert any(c["u_right"] == 5.0 for c in window)
    assert all(c["u_left"] < 0 for c in window if c["enabled"])
    # 0 V within the timeout (plus one keep-alive period) after the last torque command
    first_zero = min(c["t"] for c in commands(log) if not c["enabled"] and c["t"] > stopped_at)
    assert first_zero - stopped_at <= TIMEOUT + 1.0 / RATE_HZ + 0.05, first_zero - stopped_at
    sequences = [c["seq"] for c in commands(log)]
    assert all((b - a) % 256 == 1 for a, b in zip(sequences, sequences[1:]))  # none lost on the pty


def test_back_emf_is_compensated_at_the_wheel_speeds_the_command_carries(link, ros, wait_for):
    from dmr_dynamics.model import DMRParams

    p, log = DMRParams(), link["log"]
    with TorqueStream(ros, (0.01, 0.02), speeds=(6.0, -2.0)):
        assert enabled_once(log, ros, wait_for), link["bridge"].output()
        time.sleep(0.3)
    last = [c for c in commands(log) if c["enabled"]][-1]
    for u, tau, omega in ((last["u_right"], 0.01, 6.0), (last["u_left"], 0.02, -2.0)):
        assert u == pytest.approx((tau + p.motor_damping * omega) / p.motor_gain, abs=1e-3)  # V = (tau + c omega) / a


def test_nan_command_sends_zero(link, ros, wait_for):
    log = link["log"]
    with TorqueStream(ros, (0.01, 0.01)) as stream:
        assert enabled_once(log, ros, wait_for)
        stream.tau = (math.nan, 0.01)
        switched = time.monotonic()
        assert wait_for(lambda: any(not c["enabled"] and c["t"] > switched + 0.05 for c in commands(log)), 2)
        time.sleep(0.5)
        later = [c for c in commands(log) if c["t"] > switched + 0.2]
    assert later and all(not c["enabled"] and c["u_right"] == 0.0 for c in later)
    assert "non-finite torque" in link["bridge"].output()


def test_sigterm_leaves_zero_volts(link, ros, wait_for):
    log = link["log"]
    with TorqueStream(ros, (0.02, 0.02)):
        assert enabled_once(log, ros, wait_for)
        time.sleep(0.5)
        killed = time.monotonic()
        link["bridge"].stop(signal.SIGTERM)
        assert link["bridge"].popen.returncode == 0, link["bridge"].output()
    after = [e for e in read_log(log) if e["t"] >= killed]
    final_commands = [e for e in after if "seq" in e]
    assert final_commands, "the bridge sent nothing at shutdown"
    assert not final_commands[-1]["enabled"] and final_commands[-1]["u_right"] == 0.0
    # the zero came from the bridge, before the firmware watchdog would have fired
    assert final_commands[-1]["t"] - killed < 0.5


def test_reconnects_when_the_far_end_returns(link, ros, wait_for, spawn, tmp_path):
    reconnects = []

    def on_diag(msg):
        for status in msg.status:
            if status.name == "xbee_bridge: link":
                reconnects.append(int({kv.key: kv.value for kv in status.values}["reconnects"]))

    sub = ros.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 10)
    with TorqueStream(ros, (0.02, 0.02)):
        assert enabled_once(link["log"], ros, wait_for)
        link["emulator"].stop(signal.SIGKILL)  # like pulling the USB adapter
        time.sleep(1.5)
        new_log = tmp_path / "robot2.jsonl"
        spawn("dmr_xbee_bridge.robot_emulator", "--create-pty", link["path"], "--log", new_log)
        assert enabled_once(new_log, ros, wait_for, timeout=20), link["bridge"].output()
        assert wait_for(lambda: reconnects and reconnects[-1] >= 1, 5, spin=ros)
    ros.destroy_subscription(sub)
    assert link["bridge"].popen.poll() is None, "the bridge must survive a lost port"
    assert "reopening" in link["bridge"].output()


@pytest.mark.parametrize("param,value", [("rate_hz", "-1.0"), ("api_mode", "3"), ("dest_address", "'xyz'")])
def test_bad_parameter_stops_startup_naming_it(spawn, param, value):
    bridge = spawn("dmr_xbee_bridge.bridge_node", "--ros-args", "-p", "port:=/nonexistent", "-p", f"{param}:={value}")
    assert bridge.wait(30) == 2
    assert f"'{param}'" in bridge.output()
