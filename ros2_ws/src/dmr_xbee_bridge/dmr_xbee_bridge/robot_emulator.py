"""The far end of the link: what the leader's XBee radio and Arduino firmware do.

Reads frames from a serial port, answers each 0x10 Transmit Request with a 0x8B Transmit Status
(API modes; the radio does that on a real robot), decodes the DMR command, applies its voltages,
and stops the motors when no valid command has arrived for `watchdog` seconds (0.5 s, as the
firmware does). `applied_voltage` is what the motors get now; dmr_sim drives the plant with it.

The port is either a device path (a USB-serial adapter, a socat pty) opened with pyserial, or a
pseudo-terminal that the emulator creates itself (`create_pty`), whose slave side it links to a
stable path so that the bridge can open it by name and reopen it after a restart.

Faults of the radio link (scenario `faults:`, LINK_FAULTS), on what the robot receives, for
`duration` s from `at` on the emulator's clock (dmr_sim's simulated time):

* `packet_loss` {probability, burst}: a frame is lost with `probability`; a loss takes the next
  `burst` - 1 frames with it.
* `corruption` {probability, bits}: `bits` random bits of a frame are flipped with
  `probability`; the frame's checksum rejects it, and no voltage from it is ever applied.
* `link_latency` {delay}: frames take effect `delay` s after they arrive.
* `unplug`: the port disappears for `duration` s, then returns (dmr_sim closes its pty and makes
  a new one at the same link path; the bridge reconnects).

Standalone: ``dmr_robot_emulator --port /dev/ttyUSB0`` or ``--create-pty /tmp/dmr_robot``;
``--log FILE`` writes one JSON line per received command (and per watchdog stop).
"""

from __future__ import annotations

import argparse
import contextlib
import errno
import json
import os
import select
import signal
import sys
import threading
import time
import tty
from dataclasses import dataclass

import numpy as np

from dmr_dynamics.faults import Fault

from . import protocol as P


@dataclass(frozen=True)
class PacketLoss(Fault):
    probability: float = 0.3
    burst: int = 1
    TYPE = "packet_loss"

    def __post_init__(self):
        super().__post_init__()
        self._at_most("probability", 1.0)
        if not (isinstance(self.burst, int) and self.burst >= 1):
            raise ValueError(f"fault 'packet_loss': 'burst' must be an integer >= 1, got {self.burst!r}")


@dataclass(frozen=True)
class Corruption(Fault):
    probability: float = 0.3
    bits: int = 1
    TYPE = "corruption"

    def __post_init__(self):
        super().__post_init__()
        self._at_most("probability", 1.0)
        if not (isinstance(self.bits, int) and self.bits >= 1):
            raise ValueError(f"fault 'corruption': 'bits' must be an integer >= 1, got {self.bits!r}")


@dataclass(frozen=True)
class LinkLatency(Fault):
    delay: float = 0.1  # s
    TYPE = "link_latency"


@dataclass(frozen=True)
class Unplug(Fault):
    TYPE = "unplug"


LINK_FAULTS = {c.TYPE: c for c in (PacketLoss, Corruption, LinkLatency, Unplug)}


def link_to(target: str, link: str):
    """Point the symlink `link` at `target`, atomically: the bridge never sees a missing link
    during a restart."""
    tmp = f"{link}.{os.getpid()}.tmp"
    with contextlib.suppress(FileNotFoundError):
        os.unlink(tmp)
    os.symlink(target, tmp)
    os.replace(tmp, link)


class PtyPort:
    """A pseudo-terminal: the emulator holds the master; the slave path is for the bridge."""

    def __init__(self, link: str | None = None):
        self.master, self._slave = os.openpty()
        tty.setraw(self._slave)  # no echo, no line discipline before the bridge configures it
        os.set_blocking(self.master, False)
        self.slave_path = os.ttyname(self._slave)
        self.link = link
        if link:
            link_to(self.slave_path, link)
        self.path = link or self.slave_path

    def fileno(self) -> int:
        return self.master

    def read(self) -> bytes:
        try:
            return os.read(self.master, 4096)
        except BlockingIOError:
            return b""
        except OSError as exc:  # EIO: no process has the slave open (yet)
            if exc.errno == errno.EIO:
                return b""
            raise

    def write(self, data: bytes):
        with contextlib.suppress(BlockingIOError, OSError):
            os.write(self.master, data)

    def close(self):
        if self.link:
            with contextlib.suppress(OSError):
                if os.readlink(self.link) == self.slave_path:
                    os.unlink(self.link)
        for fd in (self.master, self._slave):
            with contextlib.suppress(OSError):
                os.close(fd)


class SerialPort:
    """A real serial device through pyserial."""

    def __init__(self, path: str, baud: int = 57600):
        import serial

        self._port = serial.Serial(path, baud, timeout=0, write_timeout=0.05, exclusive=True)
        self.path = path

    def fileno(self) -> int:
        return self._port.fileno()

    def read(self) -> bytes:
        return self._port.read(4096)

    def write(self, data: bytes):
        self._port.write(data)

    def close(self):
        self._port.close()


class RobotEmulator:
    """Robot side of the link. Call `poll()` in a loop, or `start()` a background thread."""

    def __init__(
        self,
        port,
        api_mode: str = "2",
        address64: int = P.DEFAULT_LEADER_ADDRESS,
        watchdog: float = P.FIRMWARE_WATCHDOG,
        on_event=None,
        clock=time.monotonic,
        faults=(),
        seed: int = 0,
        fault_clock=None,
    ):
        self.port = port
        self.clock = clock  # the robot's time: the watchdog's and the latency's
        self.fault_clock = fault_clock or clock  # when the faults are on
        self.faults = tuple(f for f in faults if not isinstance(f, Unplug))  # unplugging is the port owner's
        self._fault_rng = np.random.default_rng([seed, 2])
        self._burst_left = 0
        self._delayed = []  # (due, frame) under link latency
        self.lost = 0
        self.corrupted = 0
        self.corrupted_applied = 0
        self.api_mode = api_mode
        self.address64 = address64
        self.watchdog = watchdog
        self.parser = P.FrameParser(api_mode)
        self.on_event = on_event  # called with a dict per command and per watchdog stop
        self._lock = threading.Lock()
        self._voltage = (0.0, 0.0)
        self._last_valid = None
        self.commands = 0
        self.rejected = 0
        self.watchdog_stops = 0
        self._stop = threading.Event()
        self._thread = None

    @property
    def applied_voltage(self) -> tuple[float, float]:
        with self._lock:
            return self._voltage

    def poll(self, timeout: float = 0.02):
        """Wait up to `timeout` for bytes, handle every frame in them, run the watchdog."""
        ready, _, _ = select.select([self.port.fileno()], [], [], timeout)
        if ready:
            for frame in self.parser.feed(self.port.read()):
                self._receive(frame)
        now = self.clock()
        while self._delayed and self._delayed[0][0] <= now + 1e-9:
            self._handle(self._delayed.pop(0)[1])
        self.check_watchdog()

    def _receive(self, frame: P.Frame):
        """A frame off the wire, through the link's faults (the radio's view of it)."""
        now = self.clock()
        fault_now = self.fault_clock()
        active = [f for f in self.faults if f.active(fault_now)]
        for f in active:
            if isinstance(f, PacketLoss) and (self._burst_left > 0 or self._fault_rng.random() < f.probability):
                self._burst_left = (self._burst_left or f.burst) - 1
                self.lost += 1
                self._emit({"t": now, "lost": True})
                return
            if isinstance(f, Corruption) and self._fault_rng.random() < f.probability:
                self._corrupt(frame, f.bits, now)
                return
        for f in active:
            if isinstance(f, LinkLatency):
                self._delayed.append((now + f.delay, frame))
                self._emit({"t": now, "delayed": True})
                return
        self._handle(frame)

    def _corrupt(self, frame, bits, now):
        """Flip bits of the frame as it was on the wire and parse it again: the checksum (or the
        command's own checks) must reject it."""
        if self.api_mode == "transparent":
            raw = bytearray(P.build_transparent(frame.data))
        else:
            raw = bytearray(P.build_frame(frame.data, escaped=self.api_mode == "2"))
        for position in self._fault_rng.choice(len(raw) * 8, size=min(bits, len(raw) * 8), replace=False):
            raw[position // 8] ^= 1 << (position % 8)
        self.corrupted += 1
        frames = P.FrameParser(self.api_mode).feed(bytes(raw))
        applied = self.commands
        for spoiled in frames:
            self._handle(spoiled)
        self.corrupted_applied += self.commands - applied  # must stay 0: the test of the checks
        self._emit({"t": now, "corrupted": True, "passed": len(frames)})

    def _handle(self, frame: P.Frame):
        now = self.clock()
        if frame.frame_type not in (P.TX_REQUEST, P.TRANSPARENT):
            return  # a robot's radio only acts on data addressed to it
        if frame.frame_type == P.TX_REQUEST and frame.address64 not in (self.address64, 0xFFFF):
            return
        try:
            command = P.Command.decode(frame.rf_data)
        except ValueError as exc:
            self.rejected += 1
            self._emit({"t": now, "rejected": str(exc)})
            return
        if frame.frame_type == P.TX_REQUEST and frame.frame_id:
            self.port.write(P.build_frame(P.transmit_status(frame.frame_id, 0), escaped=self.api_mode == "2"))
        voltage = (command.u_right, command.u_left) if command.enabled else (0.0, 0.0)
        with self._lock:
            self._voltage = voltage
            self._last_valid = now
        self.commands += 1
        self._emit({"t": now, "seq": command.sequence, "enabled": command.enabled, "u_right": voltage[0], "u_left": voltage[1]})

    def replace_port(self, port):
        """A new port (plugged back in): a fresh parser, nothing half-read from the old one."""
        self.port, self.parser = port, P.FrameParser(self.api_mode)

    def check_watchdog(self):
        now = self.clock()
        with self._lock:
            expired = self._last_valid is not None and now - self._last_valid > self.watchdog
            if expired:
                self._voltage = (0.0, 0.0)
                self._last_valid = None
        if expired:
            self.watchdog_stops += 1
            self._emit({"t": now, "watchdog": True, "u_right": 0.0, "u_left": 0.0})

    def _emit(self, event):
        if self.on_event is not None:
            self.on_event(event)

    def start(self):
        self._thread = threading.Thread(target=self._run, name="robot_emulator", daemon=True)
        self._thread.start()
        return self

    def _run(self):
        while not self._stop.is_set():
            self.poll(0.02)

    def stop(self):
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=1.0)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="dmr_robot_emulator", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    where = parser.add_mutually_exclusive_group(required=True)
    where.add_argument("--port", help="serial device to read commands from")
    where.add_argument("--create-pty", metavar="LINK", help="create a pty and link its slave side to LINK")
    parser.add_argument("--baud", type=int, default=57600)
    parser.add_argument("--api-mode", choices=P.API_MODES, default="2")
    parser.add_argument("--address", default=hex(P.DEFAULT_LEADER_ADDRESS), help="this robot's 64-bit XBee address")
    parser.add_argument("--watchdog", type=float, default=P.FIRMWARE_WATCHDOG, help="seconds without a valid frame before 0 V")
    parser.add_argument("--log", help="append one JSON line per command and per watchdog stop")
    args = parser.parse_args(argv)
    if not args.watchdog > 0:
        parser.error("--watchdog must be > 0")
    try:
        address = int(args.address, 0)
    except ValueError:
        parser.error(f"--address must be an integer such as 0x0013A200400A0127, got {args.address!r}")
    port = PtyPort(args.create_pty) if args.create_pty else SerialPort(args.port, args.baud)
    log = open(args.log, "a", buffering=1) if args.log else None  # noqa: SIM115 (closed in finally)

    def on_event(event):
        if log:
            log.write(json.dumps(event) + "\n")

    emulator = RobotEmulator(port, args.api_mode, address, args.watchdog, on_event)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    print(f"dmr_robot_emulator: listening on {port.path} (api mode {args.api_mode})", flush=True)
    try:
        while not stop.is_set():
            emulator.poll(0.02)
    finally:
        port.close()
        if log:
            log.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
