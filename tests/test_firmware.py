"""The leader's firmware (firmware/dmr_leader), built with avr-gcc and run in simavr at 16 MHz,
against the real xbee_bridge node over the harness's pseudo-terminal. Skipped, saying what to
install, where the AVR toolchain or simavr is missing (./dmr installs them when run as root)."""

import os
import shutil
import signal
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from sensor_msgs.msg import JointState

from dmr_bringup.firmware_robot import SUPPLY_V
from dmr_xbee_bridge import protocol as P

REPO = Path(__file__).resolve().parents[1]
NEEDS = "apt install gcc-avr avr-libc simavr libsimavr-dev libelf-dev"
PWM_STEP = SUPPLY_V / 255
GAIN = 0.016  # N m/V, the bridge's motor_gain: with back-EMF compensation off, V = tau / a


@pytest.fixture(scope="module")
def build(tmp_path_factory):
    """build(api_mode) -> folder with dmr_leader.elf and dmr_avr_harness, built once per mode."""
    from dmr_bringup.firmware_robot import build_firmware

    headers = ("/usr/include/simavr/sim_avr.h", "/usr/include/libelf.h")
    if not (shutil.which("avr-g++") and shutil.which("cc") and all(Path(h).exists() for h in headers)):
        pytest.skip(f"the firmware tests need the AVR toolchain and simavr: {NEEDS}")
    built = {}

    def _build(api_mode="2"):
        if api_mode not in built:
            out = tmp_path_factory.mktemp(f"firmware_{api_mode}")
            build_firmware(out, api_mode)
            built[api_mode] = out
        return built[api_mode]

    return _build


def frame(rf: bytes, api_mode: str) -> bytes:
    """A command frame as the bridge would send it in that mode."""
    if api_mode == "transparent":
        return P.build_transparent(rf)
    return P.build_frame(P.transmit_request(P.DEFAULT_LEADER_ADDRESS, rf), escaped=api_mode == "2")


def motors(folder, tmp_path):
    """The firmware running in the harness (dmr_sim's own FirmwareRobot), its pty at tmp_path/robot."""
    from dmr_bringup.firmware_robot import FirmwareRobot

    return FirmwareRobot(str(folder / "dmr_leader.elf"), str(folder / "dmr_avr_harness"), str(tmp_path / "robot"))


def wait_until(predicate, timeout):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.01)
    return predicate()


@pytest.mark.parametrize("api_mode", ["2", "1", "transparent"])
def test_the_bridge_drives_the_firmware(build, spawn, ros, api_mode, tmp_path):
    robot = motors(build(api_mode), tmp_path)
    bridge = spawn("dmr_xbee_bridge.bridge_node", "--ros-args", "-p", f"port:={robot.path}", "-p", "back_emf_compensation:=false",
                   "-p", f"api_mode:={api_mode}")  # fmt: skip
    pub = ros.create_publisher(JointState, "/dmr/wheel_torque_cmd", 10)
    stop = threading.Event()
    torque = [(2.0 * GAIN, -1.0 * GAIN)]

    def stream():
        while not stop.is_set():
            pub.publish(JointState(name=["right_wheel", "left_wheel"], effort=list(torque[0])))
            time.sleep(0.1)

    thread = threading.Thread(target=stream, daemon=True)
    thread.start()
    try:
        # commands reach the motors with their sign and size, within one PWM step
        assert wait_until(
            lambda: abs(robot.applied_voltage[0] - 2.0) <= PWM_STEP and abs(robot.applied_voltage[1] + 1.0) <= PWM_STEP, 30
        ), (
            robot.applied_voltage,
            bridge.output()[-2000:],
        )
        # garbage between frames, a frame with a bad checksum (asking for 4 V), an unknown payload
        # version and an out-of-range voltage (each with a good checksum) apply nothing
        before = len(robot.events)
        with open(robot.path, "wb", buffering=0) as line:
            bad = bytearray(frame(P.Command(9, True, 4.0, 4.0).encode(), api_mode))
            bad[-1] ^= 0xFF
            unknown_version = struct.pack("<BBBhh", 2, 10, 1, 4000, 4000)
            out_of_range = struct.pack("<BBBhh", 1, 11, 1, 6000, 6000)
            valid_but_wrong = [frame(rf, api_mode) for rf in (unknown_version, out_of_range)]
            line.write(b"\x00\x13garbage\x7d" + bytes(bad) + b"".join(valid_but_wrong))
        time.sleep(0.5)
        assert all(abs(right - 2.0) <= PWM_STEP for _, right, _ in robot.events[before:]), robot.events[before:]
        assert abs(robot.applied_voltage[0] - 2.0) <= PWM_STEP
        # motors-enabled flag off (the bridge sends it for a zero torque) means 0 V
        torque[0] = (0.0, 0.0)
        assert wait_until(lambda: robot.applied_voltage == (0.0, 0.0), 2.0), robot.applied_voltage
        torque[0] = (2.0 * GAIN, -1.0 * GAIN)
        assert wait_until(lambda: abs(robot.applied_voltage[0] - 2.0) <= PWM_STEP, 2.0)
        # the bridge frozen: the firmware's watchdog stops the motors after 0.5 s of silence
        os.kill(bridge.popen.pid, signal.SIGSTOP)
        frozen = time.monotonic()
        assert wait_until(lambda: robot.applied_voltage == (0.0, 0.0), 2.0), robot.applied_voltage
        stopped = next(t for t, *volts in robot.events if t >= frozen and tuple(volts) == (0.0, 0.0))
        # in MCU time; on the wall clock later by as much as the simulated AVR fell behind it, or
        # earlier by as much when it was behind at the freeze and caught up (0.34 s once, lag 0.36)
        assert 0.4 - robot.lag <= stopped - frozen <= 0.8 + robot.lag, (stopped - frozen, robot.lag)
        os.kill(bridge.popen.pid, signal.SIGCONT)
        assert wait_until(lambda: abs(robot.applied_voltage[0] - 2.0) <= PWM_STEP, 5.0), robot.applied_voltage
        # SIGTERM of the bridge leaves the motors at 0 (its zero frames on the way out)
        stop.set()
        thread.join()
        bridge.stop(signal.SIGTERM)
        assert wait_until(lambda: robot.applied_voltage == (0.0, 0.0), 1.0), robot.applied_voltage
    finally:
        stop.set()
        ros.destroy_publisher(pub)
        assert robot.close(), "the harness did not stop on SIGTERM"


def test_the_firmware_in_the_graph_tracks_like_the_library(build, tmp_path):
    """./dmr launch sim --robot firmware: dmr_sim drives the plant with the voltages the firmware
    applies (simavr, real time); once past the start, the tracking stays within the bound the
    emulator's graph run is held to (test_graph) of the library's at the latency of a real-time
    graph, the PWM quantisation (23.5 mV) being the difference in the robot.

    The steady part (after 7.5 s), not the whole run: the start's error is most of a 15 s run's
    and, in real time, depends on how fast a loaded machine brings the graph up (in CI the bridge
    ran 0.3 s late at the start: e_rms x 2.15 cm against 1.05 in the library, where the steady
    part was on the library's). The library at 50 ms of actuation delay: what the real-time
    graph's steady errors match (x 2.0-4.3 mm against its 2.0, theta 5-10 mrad against 9.3; with
    no delay 1.4 mm and 4.6 mrad)."""
    build()  # skips where the tools are missing
    from dmr_bringup.analysis import bag_metrics, load
    from dmr_bringup.closed_loop import simulate
    from dmr_bringup.firmware_robot import AVR_LAG_LIMIT, AVR_LAGGING
    from dmr_bringup.scenario import load_scenario

    cmd = [sys.executable, "-m", "dmr_bringup.cli", "launch", "sim", "trial2_lane_change", "--robot", "firmware", "--duration", "15",
           "--record", str(tmp_path), "--domain-id", str(90 + os.getpid() % 9), "--no-view"]  # fmt: skip
    # stopped as soon as dmr_sim says the AVR lost real time: on such a machine there is nothing to judge
    run = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    out, lagging = [], None
    hung = threading.Timer(180, run.kill)  # the launch's own limit, as subprocess.run's timeout was
    hung.start()
    try:
        for line in run.stdout:
            out.append(line)
            if AVR_LAGGING in line and lagging is None:
                lagging = line.strip()
                run.send_signal(signal.SIGINT)
        run.wait(timeout=30)
    finally:
        hung.cancel()
        if run.poll() is None:
            run.kill()
            run.wait()
    bags = list(tmp_path.glob("*.mcap"))
    diagnostics = load(bags[0]).get("/diagnostics", []) if bags and lagging is None else []
    lag = max((float(kv.value) for _, a in diagnostics for st in a.status for kv in st.values if kv.key == "avr_lag"), default=0.0)
    if lagging or lag > AVR_LAG_LIMIT:  # simavr lost a control period against the wall clock: not a real-time loop
        pytest.skip(lagging or f"{AVR_LAGGING}: {lag:.2f} s behind the wall clock (simavr needs a core of its own)")
    assert run.returncode == 0, "".join(out)[-5000:]
    (bag,) = bags
    graph = bag_metrics(bag, transient=7.5)["e_rms_steady"]
    scenario = load_scenario("trial2_lane_change").with_(duration=15.0, transient=7.5, plant={"actuation_delay": 0.05})
    library = simulate(scenario).metrics["e_rms_steady"]
    for k in ("x", "y", "theta"):
        assert graph[k] <= 1.3 * library[k] + 0.005, (graph, library, f"AVR lag at most {lag:.3f} s")
