"""When the bridge sends a frame, and what it may command: the link's timing and safety rules
as a plain class (no rclpy), so that each rule is tested on its own with made-up times.

Timing: a new torque command goes out at once, unless the previous frame left less than half a
period ago (then the next frame carries it). The keep-alive repeats the current command every
period when the controller is quiet, and stays out of the way while the controller streams (a
command arrived and a frame went out within 1.5 periods): a keep-alive just before each new
command would double the rate or delay the command by a period.

Safety: no command yet, a rejected command (NaN, out of range, missing wheel), a command older
than `command_timeout`, or a torque of exactly (0, 0) (the controller's "stop": it cannot
compute) means motors off at 0 V, never a guess; zero torque through back-EMF compensation
would let the robot coast. A command is its torques and the wheel speeds they were computed at
(for back-EMF compensation), so that no second input has to be matched with it.
"""

from __future__ import annotations

import math


class CommandPolicy:
    def __init__(self, period: float, command_timeout: float):
        self.period, self.command_timeout = period, command_timeout
        self.command = None  # ((tau_R, tau_L), (omega_R, omega_L)) of the latest command, None if it was rejected
        self.torque_time = None  # when the latest command (valid or not) arrived
        self.last_send = -math.inf
        self.reason = "no command yet"  # why the motors are off, when they are

    def on_command(self, now: float, command) -> bool:
        """A command ((tau_R, tau_L), (omega_R, omega_L)) arrived (None: rejected); True when it
        should go out now."""
        self.command, self.torque_time = command, now
        return now - self.last_send >= 0.5 * self.period

    def on_keepalive(self, now: float) -> bool:
        """The keep-alive timer fired; True when a frame should go out."""
        recent = self.torque_time is not None and now - self.torque_time < 1.5 * self.period
        streaming = recent and now - self.last_send < 1.5 * self.period
        return not streaming and now - self.last_send >= 0.5 * self.period

    def sent(self, now: float):
        self.last_send = now  # every frame counts for the rate, the one sent on opening too

    def command_age(self, now: float) -> float:
        return math.inf if self.torque_time is None else now - self.torque_time

    def output(self, now: float):
        """(torque, wheel speeds) to turn into voltages, or None: motors off (self.reason says why)."""
        if self.command is None or self.torque_time is None:
            return None  # the reason was set when the command was rejected
        if now - self.torque_time > self.command_timeout:
            self.reason = f"torque command older than {self.command_timeout} s"
            return None
        if tuple(self.command[0]) == (0.0, 0.0):
            self.reason = "the controller commands a stop (zero torque)"
            return None
        return self.command
