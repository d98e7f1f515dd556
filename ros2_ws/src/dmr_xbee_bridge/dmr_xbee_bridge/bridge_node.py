"""`xbee_bridge`: wheel torques from the controller -> wheel voltages over the XBee link.

Subscribes /dmr/wheel_torque_cmd (sensor_msgs/JointState, effort in N m for `right_wheel`,
`left_wheel`, and velocity: the wheel speeds in rad/s the torques were computed at, for back-EMF
compensation; without them none); publishes what it sent on /dmr/wheel_voltage_cmd (effort in V)
and link health on /diagnostics. When it sends and what it may command (0 V when in doubt) is
command_policy.CommandPolicy. With `sync_stamps` (lockstep simulation) every command goes out at
once, and its frame's sequence number is the index of the period it answers (mod 256), so that
dmr_sim knows which period a frame belongs to even when a node restarted and answers came late;
a period it sent no frame for (the controller dead) dmr_sim ran at 0 V, and the bridge says so on
/dmr/wheel_voltage_cmd once /clock shows it (`_on_clock`). At shutdown it sends zero frames before
closing.
"""

from __future__ import annotations

import math

from dmr_common import cdr
from dmr_common.conversions import seconds_to_stamp, stamp_seconds
from dmr_common.node import ERROR, OK, WARN, DMRNode, Param, non_negative, one_of, positive, status
from dmr_common.topics import CLOCK, WHEEL_TORQUE, WHEEL_VOLTAGE, WHEELS

from dmr_dynamics.model import DMRParams

from . import protocol as P
from .command_policy import CommandPolicy
from .link import SerialLink
from .motor import MotorMap

# the torque and the voltage as dmr_common.cdr's named tuples, taken and written as CDR
JointState, Header = cdr.message_type(WHEEL_VOLTAGE.type), cdr.message_type("std_msgs/msg/Header")

ZERO_FRAMES_AT_SHUTDOWN = 3
_ROBOT = DMRParams()  # the motor constants' defaults, held once


def _address(value) -> bool:
    try:
        return 0 <= int(str(value), 0) < 2**64
    except ValueError:
        return False


class XBeeBridge(DMRNode):
    PARAMS = [
        Param("port", "/dev/ttyUSB0", "serial device of the XBee adapter (or the pty of dmr_sim)", lambda v: bool(v), "a path"),
        Param("baud", 57600, "serial baud rate", positive, "> 0"),
        Param("rate_hz", 10.0, "command rate on the link (keep-alive when the controller is quiet)", positive, "> 0"),
        Param("command_timeout", 0.3, "seconds without a fresh torque command (or since its stamp) before sending 0 V", positive, "> 0"),
        Param("api_mode", "2", "XBee API mode: 1, 2 (escaped) or transparent", one_of(*P.API_MODES), "1, 2 or transparent", str),
        Param("dest_address", hex(P.DEFAULT_LEADER_ADDRESS), "64-bit XBee address of the leader robot", _address, "an integer < 2^64", str),
        Param("request_status", True, "ask the radio for 0x8B Transmit Status frames (API modes)"),
        Param("motor_gain", _ROBOT.motor_gain, "motor torque per volt a, N m/V", positive, "> 0"),
        Param("motor_damping", _ROBOT.motor_damping, "motor back-EMF damping c, N m s/rad", non_negative, ">= 0"),
        Param("wheel_radius", _ROBOT.r, "wheel radius r, m", positive, "> 0"),
        Param("half_track", _ROBOT.b, "half the wheel separation b, m", positive, "> 0"),
        Param("voltage_limit", _ROBOT.voltage_limit, "wheel voltages are clamped to +-this, V", positive, "> 0"),
        Param("max_torque", 1.0, "a torque command beyond +-this (N m) is rejected as out of range", positive, "> 0"),
        Param("back_emf_compensation", True, "add c * omega_wheel / a at the wheel speeds the torque command carries"),
        Param("write_timeout", 0.05, "seconds a serial write may block", positive, "> 0"),
        Param("keepalive", True, "repeat the command at rate_hz when the controller is quiet (off in lockstep simulation)"),
        Param("sync_stamps", False, "lockstep simulation: send every command at once, its frame numbered by its period"),
    ]

    def __init__(self):
        super().__init__("xbee_bridge")
        cfg = self.cfg
        self.motor = MotorMap(
            cfg["motor_gain"],
            cfg["motor_damping"],
            cfg["wheel_radius"],
            cfg["half_track"],
            cfg["voltage_limit"],
            cfg["back_emf_compensation"],
        )
        self.encoder = P.LinkEncoder(
            cfg["api_mode"], int(str(cfg["dest_address"]), 0), want_status=cfg["request_status"] and cfg["api_mode"] != "transparent"
        )
        self.parser = P.FrameParser(cfg["api_mode"])
        self.period = 1.0 / cfg["rate_hz"]
        self.policy = CommandPolicy(self.period, cfg["command_timeout"])
        self.link = SerialLink(cfg["port"], cfg["baud"], cfg["write_timeout"], log=self._log_link)
        self.frames_sent = 0
        self.zero_frames = 0
        self.rejected_commands = 0
        self.clamped = 0
        self.status_ok = 0
        self.status_failed = 0

        self.voltage_pub = self.publisher(WHEEL_VOLTAGE, as_cdr=True)
        self.subscribe(WHEEL_TORQUE, self._on_torque, as_cdr=True)
        self.subscribe(CLOCK, self._on_clock)
        self._last_period = None  # lockstep: the stamp of the latest period sent (or recorded at 0 V)
        if cfg["keepalive"]:
            self.create_timer(self.period, self._on_keepalive)
        self.create_timer(0.02, self._read_link)
        if self.link.ensure_open():
            self._write(0.0, 0.0, False)

    # ------------------------------------------------------------------ inputs
    def _on_torque(self, msg):  # a sensor_msgs/JointState
        command = self._parse_torque(msg)
        stamp, now = stamp_seconds(msg.header.stamp), self.now()
        if command is not None and stamp > 0 and now - stamp > self.cfg["command_timeout"]:
            # answers a measurement long past (a backlog after a restart): the robot is elsewhere now
            command = self._reject(f"torque command stamped {now - stamp:.2f} s ago, beyond command_timeout")
        send_now = self.policy.on_command(now, command)
        if send_now or self.cfg["sync_stamps"]:  # lockstep: each command answers its own period
            self._send(stamp=msg.header.stamp)

    def _on_clock(self, msg):
        """Lockstep: dmr_sim publishes the clock of a period once it has run the one before, on
        the frame sent for it or, with none within its frame_timeout, at 0 V. A period without
        a frame from here therefore ran at 0 V: published as such, because the estimator steps
        on the voltage of the previous period and would otherwise wait for it (10 periods of
        dmr_sim's 10 s frame_timeout after the controller was killed). A bridge respawned after a
        kill starts with nothing sent: its first /clock follows the kill's period, which no
        bridge answered (dmr_sim holds it until the launcher has killed), so that one ran at 0 V
        too; before, the estimator waited for its voltage 10 periods of frame_timeout."""
        if not self.cfg["sync_stamps"]:
            return
        previous = stamp_seconds(msg.clock) - self.period
        last = self._last_period if self._last_period is not None else -self.period  # nothing sent: before period 0
        if previous - last > 0.5 * self.period:
            self._last_period = previous
            self._publish_voltage(seconds_to_stamp(previous), 0.0, 0.0)

    def _parse_torque(self, msg):
        try:
            index = [list(msg.name).index(w) for w in WHEELS] if msg.name else [0, 1]
            tau = tuple(float(msg.effort[i]) for i in index)
            speeds = tuple(float(msg.velocity[i]) for i in index) if len(msg.velocity) else (0.0, 0.0)
        except (ValueError, IndexError):
            return self._reject(
                f"torque command needs efforts (and velocities, if any) for {WHEELS}, "
                f"got names={list(msg.name)} effort={list(msg.effort)} velocity={list(msg.velocity)}"
            )
        if not all(math.isfinite(t) for t in (*tau, *speeds)):
            return self._reject(f"non-finite torque command {tau} at wheel speeds {speeds}")
        if any(abs(t) > self.cfg["max_torque"] for t in tau):
            return self._reject(f"torque command {tau} beyond max_torque {self.cfg['max_torque']} N m")
        return tau, speeds

    def _reject(self, reason: str):
        self.rejected_commands += 1
        self.policy.reason = reason
        self.get_logger().error(f"{reason}: sending 0 V", throttle_duration_sec=1.0)
        return None

    # ------------------------------------------------------------------ output
    def _voltages(self, now: float):
        """(V_R, V_L, enabled) for the current command; zero and disabled when in doubt."""
        out = self.policy.output(now)
        if out is None:
            return 0.0, 0.0, False
        (tau_r, tau_l), (omega_r, omega_l) = out
        vr, vl, clamped = self.motor.voltages_at(tau_r, tau_l, omega_r, omega_l)
        self.clamped += clamped
        return vr, vl, True

    def _on_keepalive(self):
        if self.policy.on_keepalive(self.now()):
            self._send()

    def _send(self, stamp=None):
        self._write(*self._voltages(self.now()), stamp=stamp)

    def _write(self, vr: float, vl: float, enabled: bool, stamp=None) -> bool:
        sequence = None
        if self.cfg["sync_stamps"] and stamp is not None:
            sequence = P.lockstep_sequence(stamp_seconds(stamp), self.cfg["rate_hz"])
        raw, command, _ = self.encoder.encode(vr, vl, enabled, sequence)
        if not self.link.write(raw):
            return False
        if sequence is not None:
            self._last_period = stamp_seconds(stamp)  # only a frame written answers its period
        self.policy.sent(self.now())
        self.frames_sent += 1
        self.zero_frames += not enabled
        if stamp is None:
            if self.cfg["sync_stamps"]:
                # lockstep: a frame that answers no period (the opening one, a keepalive) is no period's
                # voltage; stamped by the clock before /clock it read as period 0's, twice in a bag
                return True
            stamp = self.get_clock().now().to_msg()
        self._publish_voltage(stamp, command.u_right if enabled else 0.0, command.u_left if enabled else 0.0)  # the command it answers
        return True

    def _publish_voltage(self, stamp, u_right: float, u_left: float):
        self.voltage_pub.publish(JointState(Header(stamp), name=WHEELS, effort=(u_right, u_left)))

    def send_zero(self):
        """Zero-voltage frames straight to the port (used at shutdown, when ROS may be gone)."""
        for _ in range(ZERO_FRAMES_AT_SHUTDOWN):
            raw, _, _ = self.encoder.encode(0.0, 0.0, False)
            self.link.write(raw)
        self.link.close()

    # ------------------------------------------------------------------ link health
    def _read_link(self):
        if not self.link.is_open:
            if self.link.ensure_open():
                self._write(0.0, 0.0, False)  # motors off until the first command: the robot knows the link is up
            return
        data = self.link.read()
        if not self.link.is_open:
            return
        for frame in self.parser.feed(data):
            if frame.frame_type == P.TX_STATUS:
                if frame.delivery_status == 0:
                    self.status_ok += 1
                else:
                    self.status_failed += 1
                    self.get_logger().warn(
                        f"transmit status 0x{frame.delivery_status:02X} for frame {frame.frame_id}", throttle_duration_sec=1.0
                    )

    def _log_link(self, level: str, text: str):
        # rclpy ties a severity to each call site, so one call per level
        if level == "info":
            self.get_logger().info(text)
        elif level == "warn":
            self.get_logger().warn(text)
        else:
            self.get_logger().error(text)

    def diagnostics(self):
        now = self.now()
        age = self.policy.command_age(now)
        if not self.link.is_open:
            level, message = ERROR, self.link.status
        elif self.policy.output(now) is None:
            level, message = WARN, f"sending 0 V: {self.policy.reason}"
        else:
            level, message = OK, "commanding the robot"
        return status(
            "xbee_bridge: link",
            message,
            level,
            hardware_id=self.cfg["port"],
            frames_sent=self.frames_sent,
            zero_frames=self.zero_frames,
            tx_status_ok=self.status_ok,
            tx_status_failures=self.status_failed,
            parse_errors=self.parser.stats.errors(),
            reconnects=self.link.reconnects,
            write_errors=self.link.write_errors,
            command_age=f"{age:.3f}",
            rejected_commands=self.rejected_commands,
            clamped=self.clamped,
        )

    def on_shutdown(self):
        self.send_zero()


main = XBeeBridge.main

if __name__ == "__main__":
    raise SystemExit(main())
