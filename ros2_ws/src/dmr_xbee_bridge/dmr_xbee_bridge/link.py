"""The PC's serial port: pyserial, exclusive, bounded writes, reopen with backoff. No rclpy.

Every failure (cannot open, device unplugged, write stuck past write_timeout) closes the port
and schedules a retry; nothing raises to the caller. `status` says in words what is going on.
"""

from __future__ import annotations

import time

import serial


class SerialLink:
    def __init__(
        self,
        path: str,
        baud: int = 57600,
        write_timeout: float = 0.05,
        backoff_initial: float = 0.25,
        backoff_max: float = 5.0,
        clock=time.monotonic,
        log=None,
    ):
        self.path = path
        self.baud = baud
        self.write_timeout = write_timeout
        self.backoff_initial = backoff_initial
        self.backoff_max = backoff_max
        self._clock = clock
        self._log = log or (lambda level, text: None)
        self._port: serial.Serial | None = None
        self._backoff = backoff_initial
        self._next_attempt = 0.0
        self.opens = 0
        self.reconnects = 0  # opens after a loss
        self.write_errors = 0
        self.status = "not opened yet"
        self._lost = False

    @property
    def is_open(self) -> bool:
        return self._port is not None

    def ensure_open(self) -> bool:
        """Open the port if it is closed and a retry is due. True when open."""
        if self._port is not None:
            return True
        now = self._clock()
        if now < self._next_attempt:
            return False
        try:
            self._port = serial.Serial(self.path, self.baud, timeout=0, write_timeout=self.write_timeout, exclusive=True)
        except (serial.SerialException, OSError, ValueError) as exc:
            self._next_attempt = now + self._backoff
            self.status = f"cannot open {self.path}: {exc}; retrying in {self._backoff:.2f} s"
            self._log("warn", self.status)
            self._backoff = min(self._backoff * 2, self.backoff_max)
            return False
        self.opens += 1
        if self._lost:
            self.reconnects += 1
            self._lost = False
        self._backoff = self.backoff_initial
        self.status = f"open {self.path} at {self.baud} baud"
        self._log("info", self.status)
        return True

    def write(self, data: bytes) -> bool:
        if not self.ensure_open():
            return False
        try:
            self._port.write(data)
            return True
        except (serial.SerialException, serial.SerialTimeoutException, OSError) as exc:
            self.write_errors += 1
            self._drop(f"write to {self.path} failed: {exc}")
            return False

    def read(self) -> bytes:
        if self._port is None:
            return b""
        try:
            return self._port.read(4096)
        except (serial.SerialException, OSError, TypeError) as exc:
            # pyserial raises SerialException "device reports readiness to read but returned no data"
            # when the far end of a pty is gone; TypeError comes from a port closed under it.
            self._drop(f"read from {self.path} failed: {exc}")
            return b""

    def _drop(self, reason: str):
        self.status = f"{reason}; reopening"
        self._log("error", self.status)
        self.close()
        self._lost = True
        self._next_attempt = self._clock() + self._backoff

    def close(self):
        if self._port is not None:
            try:
                self._port.close()
            except (serial.SerialException, OSError):
                pass
            self._port = None
