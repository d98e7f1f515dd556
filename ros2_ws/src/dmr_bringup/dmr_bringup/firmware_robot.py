"""The leader's real firmware as dmr_sim's robot: firmware/dmr_leader built with avr-gcc and run
in the simavr harness (firmware/sim), instead of the Python emulator.

`build_firmware(out)` runs both Makefiles into `out`; `FirmwareRobot` starts the harness, links
its pty to `link` (the path the bridge opens) and keeps the motor voltages the firmware applies
(the harness prints one JSON line per change). The AVR runs in step with the wall clock, so this
robot is for real-time runs only.
"""

from __future__ import annotations

import json
import subprocess
import threading
import time
from pathlib import Path

from dmr_xbee_bridge.robot_emulator import link_to

FIRMWARE = Path(__file__).resolve().parents[4] / "firmware"
SUPPLY_V = 6.0  # firmware/dmr_leader/config.h DMR_SUPPLY_MV


def build_firmware(out: Path, api_mode: str = "2") -> tuple[Path, Path]:
    """(ELF, harness) built into `out`; RuntimeError with make's output when a build fails."""
    out.mkdir(parents=True, exist_ok=True)
    mode = {"1": "1", "2": "2", "transparent": "0"}[api_mode]
    for folder, extra in (("dmr_leader", [f"API_MODE={mode}"]), ("sim", [])):
        result = subprocess.run(["make", "-C", str(FIRMWARE / folder), f"OUT={out}", *extra], capture_output=True, text=True)
        if result.returncode != 0:
            raise RuntimeError(
                f"building firmware/{folder} failed (needs gcc-avr avr-libc simavr libsimavr-dev libelf-dev):\n{result.stderr[-2000:]}"
            )
    return out / "dmr_leader.elf", out / "dmr_avr_harness"


AVR_LAG_LIMIT = 0.1  # s: an AVR further behind the wall clock has lost a control period
AVR_LAGGING = "the simulated AVR fell behind real time"  # dmr_sim's warning, once


class FirmwareRobot:
    def __init__(self, elf: str, harness: str, link: str):
        self.proc = subprocess.Popen([harness, elf, str(SUPPLY_V)], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        pty = None
        for line in self.proc.stdout:
            if line.startswith("pty "):
                pty = line.split()[1]
                break
        if pty is None:
            raise RuntimeError(f"the simavr harness did not start (exit code {self.proc.poll()})")
        link_to(pty, link)
        self.path = link
        self.events = []  # (time.monotonic(), V_R, V_L) at each change of the motor outputs
        self._started = time.monotonic()
        self.lag = 0.0  # s the simulated AVR fell behind the wall clock, at most (a slow machine)
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self):
        for line in self.proc.stdout:
            if line.startswith("{"):
                event = json.loads(line)
                now = time.monotonic()
                self.lag = max(self.lag, now - self._started - event["t"])
                self.events.append((now, event["right"], event["left"]))

    @property
    def applied_voltage(self) -> tuple[float, float]:
        return self.events[-1][1:] if self.events else (0.0, 0.0)

    def close(self) -> bool:
        """Stop the harness; False when it had to be killed (it did not stop on SIGTERM)."""
        self.proc.terminate()
        try:
            self.proc.wait(timeout=5)
            return True
        except subprocess.TimeoutExpired:
            self.proc.kill()
            return False
