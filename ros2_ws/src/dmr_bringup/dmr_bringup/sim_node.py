"""`dmr_sim`: the simulated robot at the far end of the serial link (plant + robot emulator).

The plant (true parameters, `model.*` and `plant.*` parameters) is driven by the voltages that
the robot emulator decodes from the serial link: a pseudo-terminal that this node creates and
links to `pty_link` (the bridge opens that path), or an existing `port`. It publishes the truth
on /dmr/ground_truth/{leader,follower} (nav_msgs/Odometry) and, on simulated time, /clock.

Real time (lockstep false): the plant advances with the wall clock at `physics_rate_hz` and the
truth is published at `publish_rate_hz`, as a robot in a motion-capture room would move.

Lockstep (the launcher's --fast): time is simulated. Per control period T = 1/control_rate_hz,
dmr_sim publishes /clock and the truth for t_k, waits for the command frame that the graph sends
in answer (its sequence number is k mod 256: a late answer to an earlier period, after a node
restarted, is applied as the robot would but does not end the wait), then integrates the plant
over T with it and moves on: as fast as the graph can go, and the same inputs give the same run.
Past `end_time` it holds, and says so once on /dmr/finished (the launcher's end of the run).
Before the first period it waits for /dmr/start. The serial link has a thread of its own that
sleeps on the port's file descriptor: a frame is read the moment it is written, and in lockstep
the next period starts the moment the last one is integrated (no timer on that path).

Faults (`faults`: a JSON list of the scenario's robot and link faults, times from /dmr/start):
the plant's (wheel_slip, stall, battery_sag, push) and the link's, which the emulator applies to
what it receives (packet_loss, corruption, link_latency) on this node's clock, its watchdog
too; `unplug` closes the pty for its duration (the link path disappears) and makes a new one
at the same path, as a USB adapter pulled and plugged back in (in lockstep it cuts the link
instead: every frame lost for its duration, as the robot sees an unplugged radio; the bridge's
reopen is a wall-clock matter, for real time). In lockstep a lost, spoiled or delayed frame
still answers its period (the robot keeps what it applied), so the run goes on;
and a `kill` (the launcher's) holds its period after /clock, before the truth, until the
launcher publishes /dmr/start again (it kills on that /clock first), and after the step, before
the next /clock, until the launcher says so once more (the respawned nodes are matched): so a
killed node is dead for exactly that period on every run, which runs at 0 V if it was one the
command needs. The launcher speaks so at a node's death too (one it did not kill, noticed
whenever it comes): a hold is on while its words after the first start are odd, one when the
first node dies and one when every dead node is back. The period that death left unanswered
then ends when they are back, at 0 V, not after frame_timeout.
"""

from __future__ import annotations

import math
import os
import threading
import time

from dmr_common import cdr
from dmr_common.conversions import pose_msg, seconds_to_stamp
from dmr_common.node import OK, WARN, DMRNode, Param, ParameterError, non_negative, positive, status
from dmr_common.topics import CLOCK, FINISHED, START, TRUTH_FOLLOWER, TRUTH_LEADER, WORLD_FRAME
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Empty

from dmr_dynamics.faults import faults_from_json
from dmr_dynamics.model import DMRModel, DMRParams, JackknifeError
from dmr_dynamics.plant import PLANT_FAULTS, Plant, PlantEffects
from dmr_xbee_bridge import protocol as P
from dmr_xbee_bridge.robot_emulator import LINK_FAULTS, PacketLoss, PtyPort, RobotEmulator, SerialPort, Unplug

from .firmware_robot import AVR_LAG_LIMIT, AVR_LAGGING, FirmwareRobot
from .scenario import PROCESS_FAULTS, Kill

# the truth as dmr_common.cdr's named tuples, written as CDR (no rclpy message made)
Odometry, Header = cdr.message_type(TRUTH_LEADER.type), cdr.message_type("std_msgs/msg/Header")
PoseWithCovariance, TwistWithCovariance = (
    cdr.message_type(f"geometry_msgs/msg/{t}") for t in ("PoseWithCovariance", "TwistWithCovariance")
)
Twist, Vector3 = (cdr.message_type(f"geometry_msgs/msg/{t}") for t in ("Twist", "Vector3"))


class DMRSim(DMRNode):
    PARAMS = [
        Param("port", "", "serial port to read commands from; empty: create a pty and link it to pty_link"),
        Param("pty_link", "/tmp/dmr_robot", "path of the link to the pty's slave side, for the bridge to open"),
        Param("api_mode", "2", "XBee API mode of the link: 1, 2 or transparent", lambda v: v in P.API_MODES, "1, 2 or transparent", str),
        Param("robot_address", hex(P.DEFAULT_LEADER_ADDRESS), "64-bit XBee address of the simulated leader", coerce=str),
        Param(
            "initial_pose",
            [0.0, 0.0, 0.0, 0.0],
            "x1, y1, th1, th2 of the robots at the start (m, rad)",
            lambda v: len(v) == 4 and all(math.isfinite(x) for x in v),
            "4 finite numbers",
        ),
        Param("lockstep", False, "simulated time in lockstep with the graph (publishes /clock)"),
        Param("control_rate_hz", 10.0, "lockstep: the control period is 1/this", positive, "> 0"),
        Param("physics_rate_hz", 100.0, "real time: plant steps per second", positive, "> 0"),
        Param("publish_rate_hz", 100.0, "real time: ground-truth messages per second", positive, "> 0"),
        Param("substep", 0.01, "RK4 sub-step of the plant, s", positive, "> 0"),
        Param("end_time", 0.0, "lockstep: stop advancing once simulated time reaches this (0: never)", lambda v: v >= 0, ">= 0"),
        # long: the one wall-clock rule in lockstep, so a run that hits it is no longer the same run;
        # it is for a node that died (and is respawning), never for a slow machine
        Param("frame_timeout", 10.0, "lockstep: wall seconds to wait for a command frame before giving up (0 V)", positive, "> 0"),
        Param("firmware_elf", "", "the leader firmware's ELF to run in simavr instead of the emulator (real time only)"),
        Param("firmware_harness", "", "the simavr harness that runs firmware_elf (firmware/sim)"),
        Param("watchdog", P.FIRMWARE_WATCHDOG, "firmware watchdog: seconds without a valid frame before the motors stop", positive, "> 0"),
        Param(
            "faults",
            "[]",
            f"JSON list of robot and link faults ({', '.join([*PLANT_FAULTS, *LINK_FAULTS])}) and, in lockstep, the kills whose periods "
            "it holds for the launcher; times from /dmr/start",
        ),
        Param("seed", 0, "random seed of the link faults", non_negative, ">= 0"),
    ]

    def __init__(self):
        super().__init__("dmr_sim")
        cfg = self.cfg
        params = self.declare_section("model", DMRParams)
        effects = self.declare_section("plant", PlantEffects)
        q0 = DMRModel(params).q_from_leader_pose(*cfg["initial_pose"])
        try:
            faults = faults_from_json(cfg["faults"], {**PLANT_FAULTS, **LINK_FAULTS, **PROCESS_FAULTS})
        except ValueError as exc:
            raise ParameterError(f"parameter 'faults': {exc}") from exc
        kills = [f for f in faults if isinstance(f, Kill)]
        if kills and not cfg["lockstep"]:
            raise ParameterError("parameter 'faults': a kill is the launcher's; dmr_sim holds its period only in lockstep")
        self.holds = sorted({f.at for f in kills})  # run times whose periods wait for the launcher's kill
        faults = [f for f in faults if not isinstance(f, Kill)]
        # floats, not numba's kernel: one robot at 10 Hz takes ~0.3 ms a period either way, and
        # numba's import and cache load would add ~1.5 s of CPU to the graph's start
        plant_faults = [f for f in faults if f.TYPE in PLANT_FAULTS]
        self.plant = Plant(params, effects, q0=q0, substep=cfg["substep"], faults=plant_faults, compiled=False)
        self._start = None  # plant time at /dmr/start: fault times count from it
        self.unplugs, self.cuts = [f for f in faults if isinstance(f, Unplug)], []
        self.unplugged = False
        if cfg["lockstep"]:
            # a cut of the link instead: the port's disappearance and the bridge's reopen run on
            # the wall clock (its backoff), which lockstep has not got: the period after the port
            # came back lost its frame or not as they raced, and waited out frame_timeout
            faults = [PacketLoss(f.at, f.duration, probability=1.0) if isinstance(f, Unplug) else f for f in faults]
            self.cuts, self.unplugs = self.unplugs, []
        self._lag_reported = False

        self.frames = 0
        self._sequences, self._spoiled = set(), 0  # what reached the robot in this lockstep period
        if cfg["firmware_elf"]:  # the real firmware in simavr drives the motors
            if faults:
                raise ParameterError("parameter 'faults': the firmware robot runs without injected faults (use the emulator)")
            if cfg["lockstep"]:
                raise ParameterError("parameter 'firmware_elf': the firmware runs in wall-clock time; lockstep needs the emulator")
            self.port = self.emulator = FirmwareRobot(cfg["firmware_elf"], cfg["firmware_harness"], cfg["pty_link"])
        else:
            self.port = SerialPort(cfg["port"]) if cfg["port"] else PtyPort(cfg["pty_link"])
            self.emulator = RobotEmulator(
                self.port,
                cfg["api_mode"],
                int(str(cfg["robot_address"]), 0),
                cfg["watchdog"],
                on_event=self._on_frame,
                clock=lambda: self.plant.t,
                fault_clock=self.fault_time,
                faults=[f for f in faults if f.TYPE in LINK_FAULTS],
                seed=cfg["seed"],
            )
        self.get_logger().info(f"robot serial port: {self.port.path}")
        print(f"dmr_sim: serial port {self.port.path}", flush=True)  # the launcher waits for this line

        self.pub_leader = self.publisher(TRUTH_LEADER, as_cdr=True)
        self.pub_follower = self.publisher(TRUTH_FOLLOWER, as_cdr=True)
        self._started, self._stopping = threading.Event(), threading.Event()
        self._words, self._word = 0, threading.Condition()  # the launcher's /dmr/start after the first: odd while a node is dead
        self._late = 0  # words still to come that end holds which waited them out (frame_timeout)
        self.subscribe(START, self._on_start)
        if cfg["lockstep"]:
            self.clock_pub = self.publisher(CLOCK)
            self.finished_pub = self.publisher(FINISHED)
            self.period = 1.0 / cfg["control_rate_hz"]
            self.tick = 0
            self._finished = False
            self._publish_clock(0.0)
        if not cfg["firmware_elf"]:  # the firmware robot reads its own port
            self._link = threading.Thread(target=self._serial_loop, name="serial link", daemon=True)
            self._link.start()
        if not cfg["lockstep"]:
            self._wall_start = time.monotonic()
            self.create_timer(1.0 / cfg["physics_rate_hz"], self._realtime_step)
            self.create_timer(1.0 / cfg["publish_rate_hz"], self._publish_truth_now)

    def _on_frame(self, event):
        if "seq" in event:
            self.frames += 1
            self._sequences.add(event["seq"])
        elif event.get("lost") or event.get("corrupted") or event.get("delayed"):
            self._spoiled += 1  # a frame reached the robot, spoiled or late: it answers its period

    def _on_start(self, _msg):
        if self._started.is_set():
            with self._word:  # the launcher again: a node killed or dead, or every dead node back
                if self._late:
                    self._late -= 1  # the end of a hold that stopped waiting for it
                else:
                    self._words += 1
                self._word.notify_all()
            return
        self.get_logger().info("start")
        self._start = self.plant.t
        if not self.cfg["lockstep"]:
            # the run's physics in step with the wall clock from here: anchored at construction, a
            # process whose executor spun late (composed, with 1.5 s in a constructor) had the plant
            # catching up when the first command came, and the robots folded (12 of 15 runs)
            self._wall_start = time.monotonic() - self.plant.t
        self._started.set()

    def _serial_loop(self):
        """The link's thread: lockstep periods once started, else the port read as frames come."""
        try:
            while not self._stopping.is_set():
                if self.cfg["lockstep"] and self._started.is_set():
                    self._lockstep()
                else:
                    self._poll(0.05)
        except SystemExit as exc:  # the plant folded up (logged): the node is over, and says so by its exit code
            os._exit(exc.code if isinstance(exc.code, int) else 3)

    def fault_time(self) -> float:
        """Seconds since /dmr/start on the plant's clock (the robot's own time), -inf before."""
        return -math.inf if self._start is None else self.plant.t - self._start

    def _poll(self, timeout=0.0):
        """Read the link, through an unplugged port when a fault says so."""
        self._replug()
        if self.unplugged:
            self.emulator.check_watchdog()
            self._stopping.wait(min(timeout, 0.01))  # no port to sleep on
        else:
            self.emulator.poll(timeout)

    def _replug(self):
        now = self.fault_time()
        out = any(f.active(now) for f in self.unplugs)
        if out and not self.unplugged:
            self.get_logger().warn(f"fault: unplugging the robot's serial port {self.port.path}")
            self.port.close()
            self.unplugged = True
        elif not out and self.unplugged:
            self.port = PtyPort(self.cfg["pty_link"])
            self.emulator.replace_port(self.port)
            self.unplugged = False
            self.get_logger().warn(f"fault over: the robot's serial port is back at {self.port.path}")

    # ------------------------------------------------------------------ real time
    def _advance(self, dt, voltage):
        try:
            self.plant.step(dt, voltage)
        except JackknifeError as exc:  # the simulated robots folded up: the run is over, say so and stop
            self.get_logger().fatal(f"at t = {self.plant.t:.2f} s: {exc}")
            raise SystemExit(3) from exc

    def _realtime_step(self):
        target = time.monotonic() - self._wall_start
        dt = target - self.plant.t
        if dt > 0:
            self._advance(min(dt, 0.1), self.emulator.applied_voltage)

    # ------------------------------------------------------------------ lockstep
    def _publish_clock(self, t):
        self.clock_pub.publish(Clock(clock=seconds_to_stamp(t)))

    def _lockstep(self):
        """One period: truth for t_k out, wait for the answer, integrate."""
        t = self.tick * self.period
        if 0 < self.cfg["end_time"] < t - 1e-9:
            if not self._finished:
                self._finished = True
                self.finished_pub.publish(Empty())
            self._stopping.wait(0.05)  # the run is over: hold, so that every run records the same periods
            return
        self._sequences.clear()
        spoiled_before = self._spoiled
        answer = P.lockstep_sequence(t, self.cfg["control_rate_hz"])

        def answered():
            return answer in self._sequences or self._spoiled > spoiled_before

        kill = bool(self.holds) and self.fault_time() >= self.holds[0] - 1e-9
        words = self._words
        self._publish_clock(t)
        if kill:
            while self.holds and self.fault_time() >= self.holds[0] - 1e-9:
                self.holds.pop(0)
            self._await_word(lambda: self._words > words, t, "held for a kill")
        self._publish_truth(t)
        deadline = time.monotonic() + self.cfg["frame_timeout"]
        held = kill
        while not answered() and not self._stopping.is_set():
            held = held or self._dead()
            if held and not self._dead():
                break  # the dead nodes are back, and nobody answered their period: it runs at 0 V
            self._poll(0.05)  # wakes as soon as the port has bytes
            if time.monotonic() > deadline:
                self.get_logger().error(
                    f"no command frame for t = {t:.2f} s within {self.cfg['frame_timeout']} s: integrating with 0 V",
                    throttle_duration_sec=5.0,
                )
                break
        self._poll()  # the watchdog at this period's time (the robot's own)
        voltage = self.emulator.applied_voltage if answered() else (0.0, 0.0)
        self._advance(self.period, voltage)
        self.tick += 1
        if self._dead() and not self._await_word(lambda: not self._dead(), t, "the dead nodes not back"):
            with self._word:  # and on, as if it had come: when it does, it must not start a hold
                self._words += 1
                self._late += 1

    def _dead(self) -> bool:
        """The launcher says a node is dead (killed or died) and not back yet."""
        return self._words % 2 == 1

    def _await_word(self, done, t, what):
        """A kill's period waits for the launcher twice, each time at most frame_timeout (the one
        wall-clock rule): after its /clock, before its truth, until the launcher (which kills on
        that /clock) has killed; after its step, before the next /clock, until the respawned nodes
        are matched both ways. So the dead are dead for exactly that period, on every run, and
        the next one starts when they can hear it (without the second word, it waited out
        frame_timeout, and then once more when the respawn took longer). A death the launcher
        did not cause holds the step after the period it was noticed in likewise."""
        with self._word:
            if not self._word.wait_for(lambda: done() or self._stopping.is_set(), self.cfg["frame_timeout"]):
                self.get_logger().error(f"t = {t:.2f} s: {what}, no word from the launcher within frame_timeout: going on")
                return False
        return True

    # ------------------------------------------------------------------ output
    def _publish_truth_now(self):
        """Real time: the plant brought up to the wall clock first, so that the stamp (now) is the
        time of the state it carries; between physics ticks the state was up to a tick (10 ms)
        older than its stamp, which at 1 rad/s is 0.01 rad of heading, more than the mocap's own
        noise that a pose likelihood weighs it with."""
        self._realtime_step()
        self._publish_truth()

    def _publish_truth(self, t=None):
        stamp = seconds_to_stamp(t) if t is not None else self.get_clock().now().to_msg()
        m = self.plant.model
        q, z = self.plant.q, self.plant.z
        x1, y1, th1 = m.leader_pose(q)
        v1, w1 = m.leader_velocity(q, z)
        q_dot = m.qdot(q, z)
        v2 = q_dot[0] * math.cos(q[2]) + q_dot[1] * math.sin(q[2])
        for pub, child, (x, y, yaw), (v, w) in (
            (self.pub_leader, "leader", (x1, y1, th1), (v1, w1)),
            (self.pub_follower, "follower", (q[0], q[1], q[2]), (v2, q_dot[2])),
        ):
            twist = Twist(Vector3(x=float(v)), Vector3(z=float(w)))  # body frame (REP-105)
            pub.publish(
                Odometry(
                    Header(stamp, WORLD_FRAME), child, PoseWithCovariance(pose_msg(x, y, yaw, cdr.message_type)), TwistWithCovariance(twist)
                )
            )

    def diagnostics(self):
        hitch = abs(math.remainder(self.plant.q[3] - self.plant.q[2], 2 * math.pi))
        lag = getattr(self.emulator, "lag", 0.0)
        if lag > AVR_LAG_LIMIT and not self._lag_reported:
            self._lag_reported = True  # once: it says the machine is too slow, not what happens next
            self.get_logger().warn(f"{AVR_LAGGING}: {lag:.2f} s behind the wall clock (simavr needs a core of its own)")
        return status(
            "dmr_sim: plant",
            "simulating" if self._started.is_set() or not self.cfg["lockstep"] else "waiting for /dmr/start",
            OK if hitch < 1.2 else WARN,
            hardware_id=self.port.path,
            sim_time=f"{self.plant.t:.2f}",
            frames=self.frames,
            watchdog_stops=getattr(self.emulator, "watchdog_stops", "n/a"),
            frames_lost=getattr(self.emulator, "lost", "n/a"),
            frames_corrupted=getattr(self.emulator, "corrupted", "n/a"),
            corrupted_frames_applied=getattr(self.emulator, "corrupted_applied", "n/a"),
            unplugged=self.unplugged or any(f.active(self.fault_time()) for f in self.cuts),
            avr_lag=f"{lag:.3f}",
            hitch_angle=f"{hitch:.3f}",
            applied_voltage=str(self.emulator.applied_voltage),
        )

    def on_shutdown(self):
        self._stopping.set()
        with self._word:
            self._word.notify_all()  # a kill's period waiting for the launcher
        if hasattr(self, "_link"):
            self._link.join(timeout=2.0)
        self.port.close()


main = DMRSim.main

if __name__ == "__main__":
    raise SystemExit(main())
