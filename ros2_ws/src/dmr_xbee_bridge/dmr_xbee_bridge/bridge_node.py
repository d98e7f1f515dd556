"""`xbee_bridge`: wheel torques from the controller -> wheel voltages over the XBee link.

Subscribes /dmr/wheel_torque_cmd (sensor_msgs/JointState, effort in N m for `right_wheel`,
`left_wheel`) and /dmr/velocity_estimate (for back-EMF compensation); publishes what it sent on
/dmr/wheel_voltage_cmd (effort in V) and link health on /diagnostics.

Timing: a new torque command goes out at once (unless the previous frame left less than half a
period ago; then the next one carries it); the keep-alive timer repeats the current command
`rate_hz` times a second when the controller is quiet, and stays out of the way while the
controller streams (a keep-alive a moment before each new command would double the rate or delay
the command by a period).

Safety: a command older than `command_timeout`, a NaN or out-of-range torque, a missing wheel, or
a torque of exactly (0, 0) (what the controller sends when it cannot compute) sends 0 V with the
motors-enabled flag cleared: zero torque through back-EMF compensation would let the robot coast.
At shutdown it sends zero frames before closing.
"""

from __future__ import annotations

import math

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import TwistWithCovarianceStamped
from rclpy.node import Node
from rclpy.qos import QoSProfile
from sensor_msgs.msg import JointState

from dmr_dynamics.node_utils import (
    Param,
    declare_params,
    diagnostic,
    non_negative,
    one_of,
    positive,
    publish_diagnostics,
    run_node,
    seconds_to_stamp,
)

from . import protocol as P
from .link import SerialLink
from .motor import MotorMap

WHEELS = ("right_wheel", "left_wheel")
ZERO_FRAMES_AT_SHUTDOWN = 3


def _address(value) -> bool:
    try:
        return 0 <= int(str(value), 0) < 2**64
    except ValueError:
        return False


PARAMS = [
    Param("port", "/dev/ttyUSB0", "serial device of the XBee adapter (or the pty of dmr_sim)", lambda v: bool(v), "a path"),
    Param("baud", 57600, "serial baud rate", positive, "> 0"),
    Param("rate_hz", 10.0, "command rate on the link (keep-alive when the controller is quiet)", positive, "> 0"),
    Param("command_timeout", 0.3, "seconds without a fresh torque command before sending 0 V", positive, "> 0"),
    Param("estimate_timeout", 0.5, "seconds after which the velocity estimate is not used for back-EMF", positive, "> 0"),
    Param("api_mode", "2", "XBee API mode: 1, 2 (escaped) or transparent", one_of(*P.API_MODES), "1, 2 or transparent", str),
    Param("dest_address", "0x0013A200400A0127", "64-bit XBee address of the leader robot", _address, "an integer < 2^64", str),
    Param("request_status", True, "ask the radio for 0x8B Transmit Status frames (API modes)"),
    Param("motor_gain", 0.016, "motor torque per volt a, N m/V", positive, "> 0"),
    Param("motor_damping", 0.002, "motor back-EMF damping c, N m s/rad", non_negative, ">= 0"),
    Param("wheel_radius", 0.035, "wheel radius r, m", positive, "> 0"),
    Param("half_track", 0.085, "half the wheel separation b, m", positive, "> 0"),
    Param("voltage_limit", 5.0, "wheel voltages are clamped to +-this, V", positive, "> 0"),
    Param("max_torque", 1.0, "a torque command beyond +-this (N m) is rejected as out of range", positive, "> 0"),
    Param("back_emf_compensation", True, "add c * omega_wheel / a from the velocity estimate"),
    Param("write_timeout", 0.05, "seconds a serial write may block", positive, "> 0"),
    Param("keepalive", True, "repeat the command at rate_hz when the controller is quiet (off in lockstep simulation)"),
    Param("sync_stamps", False, "lockstep simulation: use the velocity estimate of the torque command's own stamp"),
]


class XBeeBridge(Node):
    def __init__(self):
        super().__init__("xbee_bridge")
        cfg = declare_params(self, PARAMS)
        self.cfg = cfg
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
        self.link = SerialLink(cfg["port"], cfg["baud"], cfg["write_timeout"], log=self._log_link)

        self._torque = None  # (tau_R, tau_L) of the latest valid command
        self._torque_time = None  # node-clock seconds of its arrival
        self._velocity = (0.0, 0.0)
        self._velocity_time = None
        self._last_send = -math.inf
        self.frames_sent = 0
        self.zero_frames = 0
        self.rejected_commands = 0
        self.clamped = 0
        self.status_ok = 0
        self.status_failed = 0
        self._last_reason = "no command yet"

        self.voltage_pub = self.create_publisher(JointState, "/dmr/wheel_voltage_cmd", 10)
        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.create_subscription(JointState, "/dmr/wheel_torque_cmd", self._on_torque, QoSProfile(depth=10))
        self.create_subscription(TwistWithCovarianceStamped, "/dmr/velocity_estimate", self._on_velocity, 10)
        self.keepalive = self.create_timer(self.period, self._on_keepalive) if cfg["keepalive"] else None
        self._estimates = {}  # stamp -> (v1, w1), for sync_stamps
        self._pending_stamp = None
        self.create_timer(0.02, self._read_link)
        self.create_timer(1.0, self._publish_diagnostics)
        if self.link.ensure_open():
            self._write(0.0, 0.0, False)

    # ------------------------------------------------------------------ inputs
    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _on_torque(self, msg: JointState):
        tau = self._parse_torque(msg)
        now = self._now()
        if tau is None:
            self._torque = None  # rejected: zero until the next valid command
        else:
            self._torque = tau
        self._torque_time = now
        stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        if self.cfg["sync_stamps"]:
            self._pending_stamp = stamp
            self._send_synced()
        elif now - self._last_send >= 0.5 * self.period:
            self._send(stamp=msg.header.stamp)

    def _send_synced(self):
        """Lockstep: answer the torque of stamp t with the estimate of stamp t, once both are in."""
        t = self._pending_stamp
        newer = any(s > t for s in self._estimates) if t is not None else False
        if t is None or (self.cfg["back_emf_compensation"] and t not in self._estimates and not newer):
            return  # the estimate of this period is on its way (if a newer one came, this one was lost)
        self._velocity = self._estimates.get(t, self._velocity)
        self._velocity_time = self._torque_time
        for s in [s for s in self._estimates if s <= t]:
            del self._estimates[s]
        self._pending_stamp = None
        self._send(stamp=seconds_to_stamp(t))

    def _parse_torque(self, msg: JointState):
        try:
            if msg.name:
                index = [list(msg.name).index(w) for w in WHEELS]
                tau = tuple(float(msg.effort[i]) for i in index)
            else:
                tau = (float(msg.effort[0]), float(msg.effort[1]))
        except (ValueError, IndexError):
            return self._reject(f"torque command needs efforts for {WHEELS}, got names={list(msg.name)} effort={list(msg.effort)}")
        if not all(math.isfinite(t) for t in tau):
            return self._reject(f"non-finite torque command {tau}")
        if any(abs(t) > self.cfg["max_torque"] for t in tau):
            return self._reject(f"torque command {tau} beyond max_torque {self.cfg['max_torque']} N m")
        return tau

    def _reject(self, reason: str):
        self.rejected_commands += 1
        self._last_reason = reason
        self.get_logger().error(f"{reason}: sending 0 V", throttle_duration_sec=1.0)
        return None

    def _on_velocity(self, msg: TwistWithCovarianceStamped):
        v, w = msg.twist.twist.linear.x, msg.twist.twist.angular.z
        if not (math.isfinite(v) and math.isfinite(w)):
            return
        if self.cfg["sync_stamps"]:
            self._estimates[msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9] = (v, w)
            self._send_synced()
        else:
            self._velocity = (v, w)
            self._velocity_time = self._now()

    # ------------------------------------------------------------------ output
    def _voltages(self, now: float):
        """(V_R, V_L, enabled) for the current command; zero and disabled when in doubt."""
        if self._torque is None or self._torque_time is None:
            return 0.0, 0.0, False
        if now - self._torque_time > self.cfg["command_timeout"]:
            self._last_reason = f"torque command older than {self.cfg['command_timeout']} s"
            return 0.0, 0.0, False
        if self._torque == (0.0, 0.0):
            # exactly zero is the controller's "stop" (it cannot compute): motors off, not a free-wheeling
            # robot whose back-EMF we cancel
            self._last_reason = "the controller commands a stop (zero torque)"
            return 0.0, 0.0, False
        v, w = self._velocity
        if self._velocity_time is None or now - self._velocity_time > self.cfg["estimate_timeout"]:
            v, w = 0.0, 0.0
        vr, vl, clamped = self.motor.voltages(*self._torque, v, w)
        self.clamped += clamped
        return vr, vl, True

    def _on_keepalive(self):
        """Every period: repeat the command, unless the controller's own stream is carrying the link
        (a command arrived within 1.5 periods, so the next one is due); never within half a period of
        the last frame. A streaming controller thus sets the rate, and its commands go out on arrival."""
        now = self._now()
        recent = self._torque_time is not None and now - self._torque_time < 1.5 * self.period
        streaming = recent and now - self._last_send < 1.5 * self.period
        if not streaming and now - self._last_send >= 0.5 * self.period:
            self._send()

    def _send(self, stamp=None):
        self._write(*self._voltages(self._now()), stamp=stamp)

    def _write(self, vr: float, vl: float, enabled: bool, stamp=None) -> bool:
        raw, command, _ = self.encoder.encode(vr, vl, enabled)
        if not self.link.write(raw):
            return False
        self._last_send = self._now()  # every frame counts for the rate, the one sent on opening too
        self.frames_sent += 1
        self.zero_frames += not enabled
        msg = JointState()
        msg.header.stamp = stamp if stamp is not None else self.get_clock().now().to_msg()  # the command it answers
        msg.name = list(WHEELS)
        msg.effort = [command.u_right if enabled else 0.0, command.u_left if enabled else 0.0]
        self.voltage_pub.publish(msg)
        return True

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
        was_open = self.link.is_open
        data = self.link.read()
        if was_open and not self.link.is_open:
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

    def _publish_diagnostics(self):
        now = self._now()
        age = math.inf if self._torque_time is None else now - self._torque_time
        if not self.link.is_open:
            level, message = DiagnosticStatus.ERROR, self.link.status
        elif self._torque is None or age > self.cfg["command_timeout"]:
            level, message = DiagnosticStatus.WARN, f"sending 0 V: {self._last_reason}"
        else:
            level, message = DiagnosticStatus.OK, "commanding the robot"
        stats = self.parser.stats
        publish_diagnostics(
            self,
            self.diag_pub,
            diagnostic(
                "xbee_bridge: link",
                message,
                level,
                hardware_id=self.cfg["port"],
                frames_sent=self.frames_sent,
                zero_frames=self.zero_frames,
                tx_status_ok=self.status_ok,
                tx_status_failures=self.status_failed,
                parse_errors=stats.errors(),
                reconnects=self.link.reconnects,
                write_errors=self.link.write_errors,
                command_age=f"{age:.3f}",
                rejected_commands=self.rejected_commands,
                clamped=self.clamped,
            ),
        )


def main(args=None) -> int:
    return run_node(XBeeBridge, args, on_exit=XBeeBridge.send_zero)


if __name__ == "__main__":
    raise SystemExit(main())
