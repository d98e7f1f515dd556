"""The robot's side of a faulty radio link, over a real pseudo-terminal: lost, corrupted and
late frames, on the emulator's own clock (a fake one here, so the times are exact)."""

import os
import time

import pytest

from dmr_dynamics.faults import parse_fault
from dmr_xbee_bridge import protocol as P
from dmr_xbee_bridge.robot_emulator import LINK_FAULTS, PtyPort, RobotEmulator


class Clock:
    t = 0.0

    def __call__(self):
        return self.t


def robot(faults, mode="2", seed=0):
    port, clock, events = PtyPort(), Clock(), []
    emulator = RobotEmulator(
        port, mode, on_event=events.append, clock=clock, faults=[parse_fault(f, LINK_FAULTS) for f in faults], seed=seed
    )
    slave = os.open(port.slave_path, os.O_RDWR | os.O_NOCTTY)
    return port, slave, emulator, clock, events


def send(slave, emulator, encoder, u, clock=None, t=None):
    if clock is not None:
        clock.t = t
    os.write(slave, encoder.encode(u, -u, True)[0])
    deadline = time.monotonic() + 2.0
    before = emulator.commands + emulator.lost + emulator.corrupted + len(emulator._delayed)
    while emulator.commands + emulator.lost + emulator.corrupted + len(emulator._delayed) == before and time.monotonic() < deadline:
        emulator.poll(0.01)


@pytest.mark.parametrize("mode", ["1", "2", "transparent"])
def test_a_corrupted_frame_never_applies_a_voltage(mode):
    """Every frame has one bit flipped (anywhere: delimiter, length, escapes, payload, checksum)."""
    port, slave, emulator, clock, events = robot([{"type": "corruption", "at": 0.0, "duration": 1e6, "probability": 1.0}], mode)
    encoder = P.LinkEncoder(mode, P.DEFAULT_LEADER_ADDRESS, want_status=False)
    try:
        for k in range(1500):
            send(slave, emulator, encoder, 1.0 + (k % 7) * 0.5)
        assert (
            emulator.corrupted == 1500 and emulator.commands == emulator.corrupted_applied == 0 and emulator.applied_voltage == (0.0, 0.0)
        )
        # the XBee checksum alone lets a few through (a flipped length byte that lands on a byte
        # that happens to sum right): the address, frame type and the command's own checks (size, version, range) stop them
        passed = sum(e.get("passed", 0) for e in events)
        assert passed <= 15  # (and, above, not one of them applied)
    finally:
        os.close(slave)
        port.close()


def test_packet_loss_keeps_the_last_voltage_until_the_watchdog():
    port, slave, emulator, clock, events = robot([{"type": "packet_loss", "at": 1.0, "duration": 2.0, "probability": 1.0}])
    encoder = P.LinkEncoder("2", P.DEFAULT_LEADER_ADDRESS, want_status=False)
    try:
        send(slave, emulator, encoder, 2.0, clock, 0.9)
        assert emulator.applied_voltage == (2.0, -2.0)
        send(slave, emulator, encoder, 3.0, clock, 1.0)  # lost: the robot still applies 2 V ...
        assert emulator.lost == 1 and emulator.applied_voltage == (2.0, -2.0)
        clock.t = 1.41  # ... until its watchdog, 0.5 s after the last valid frame
        emulator.poll(0.0)
        assert emulator.applied_voltage == (0.0, 0.0) and emulator.watchdog_stops == 1
        send(slave, emulator, encoder, 1.5, clock, 3.0)  # the fault is over
        assert emulator.applied_voltage == (1.5, -1.5)
    finally:
        os.close(slave)
        port.close()


def test_bursts_and_latency():
    port, slave, emulator, clock, events = robot(
        [
            {"type": "packet_loss", "at": 0.0, "duration": 1.0, "probability": 0.2, "burst": 4},
            {"type": "link_latency", "at": 2.0, "duration": 1.0, "delay": 0.2},
        ],
        seed=3,
    )
    encoder = P.LinkEncoder("2", P.DEFAULT_LEADER_ADDRESS, want_status=False)
    try:
        outcome = []
        for k in range(100):
            lost = emulator.lost
            send(slave, emulator, encoder, 1.0, clock, 0.005 * k)
            outcome.append(emulator.lost > lost)
        runs = "".join("x" if o else "." for o in outcome).split(".")[:-1]  # the last run may be cut short
        assert {len(r) for r in runs if r} <= {4, 8, 12} and 10 <= sum(outcome) <= 70  # whole bursts of 4
        send(slave, emulator, encoder, 4.0, clock, 2.0)
        assert emulator.applied_voltage != (4.0, -4.0)  # arrived, not yet in effect
        clock.t = 2.2
        emulator.poll(0.0)
        assert emulator.applied_voltage == (4.0, -4.0)
    finally:
        os.close(slave)
        port.close()
