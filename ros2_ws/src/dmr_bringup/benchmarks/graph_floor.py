"""The floor of the lockstep graph, one process per node: `./dmr bench graph --floor-only`.

Each node of dmr_bringup.graph is a process of its own again, with its name, its topics and
their QoS, its /clock reader (rclpy's TimeSource, or its own where the node reads /clock), its
diagnostics and start handshake (DMRNode), but none of its work: a node publishes on its
periodic outputs the message each carried 10 s into a real run's bag (as its bytes or as the
message they make) as soon as it has this period's periodic inputs (and the last
period's WHEEL_VOLTAGE). dmr_sim publishes /clock and the truth, then waits for the bridge's
"frame" (a byte on a pipe, where the real one is a pty); the recorder and the viewer take their
inputs in batches every poll_period, as theirs do, and write nothing (the viewer publishes the
tracking error and the markers as often as its own). What such a graph takes for a 60 s run is
what DDS and rclpy's deliveries cost on this machine: the real graph's nodes can come down to it,
not below.

`how`: "message", every input of the other nodes taken as rclpy's Python message and every output
published from one, as the nodes did before dmr_common.cdr (the recorder and the viewer take CDR
and write it, as theirs do); "raw", every input taken as CDR bytes and every output published as
CDR bytes (what no decoding and no encoding at all would leave).
"""

import os
import sys
import threading
import time

FEEDBACK = "/dmr/wheel_voltage_cmd"  # read a period late: the voltage the bridge sent for the last period
HOWS = ("message", "raw")


def periods() -> tuple[int, float]:
    """(periods, s each) of a 60 s run of the default scenario (t = 0 to 60 inclusive, as dmr_sim runs)."""
    from dmr_bringup.scenario import Scenario

    rate = Scenario.__dataclass_fields__["rate_hz"].default
    return round(60.0 * rate) + 1, 1.0 / rate


def payloads(bag, topics, at: float = 10.0) -> dict[str, bytes]:
    """{topic: the CDR bytes of its first message sent `at` s or later into the run} from `bag`."""
    from dmr_bringup.bag import read_messages

    out, first = {}, None
    for topic, _schema, data, log_time in read_messages(bag):
        first = log_time if first is None else first
        if topic in topics and topic not in out and log_time - first >= at * 1e9:
            out[topic] = data
            if len(out) == len(topics):
                break
    missing = set(topics) - set(out)
    if missing:
        raise SystemExit(f"bench graph --floor-only: {bag} has nothing {at:g} s in on {', '.join(sorted(missing))}")
    return out


def node_main(name: str, how: str, link_fd: int, bag: str) -> int:
    """One node of the floor graph, until SIGINT / SIGTERM (dmr_sim: prints its loop's wall time)."""
    from dmr_common.conversions import seconds_to_stamp
    from dmr_common.node import DMRNode, PolledInputs, spin_nodes
    from dmr_common.topics import CLOCK, FINISHED, MARKERS, START, TRACKED_POSES, TRACKING_ERROR, WRITER_HISTORY
    from rclpy.parameter import Parameter
    from rclpy.serialization import deserialize_message, serialize_message

    from dmr_bringup.graph import BY_NAME
    from dmr_bringup.recorder import Recorder
    from dmr_bringup.viewer_node import Viewer

    spec, raw = BY_NAME[name], how == "raw"
    own = {"recorder": Recorder.PARAMS, "viewer": Viewer.PARAMS}.get(name, [])
    defaults = {p.name: p.default for p in own}
    count, period = periods()
    polled = "poll_period" in defaults  # the recorder and the viewer: CDR in batches, CDR out, as theirs

    sent = payloads(bag, [t.name for t in spec.publishes if (t.periodic and t is not CLOCK) or t is MARKERS])

    def payload(topic):
        return sent[topic.name] if raw or polled else deserialize_message(sent[topic.name], topic.msg_class)

    class Floor(DMRNode):
        def __init__(self):
            super().__init__(name, parameter_overrides=[Parameter("use_sim_time", value=True)])
            self.outputs = {t.name: (self.publisher(t), payload(t)) for t in spec.publishes if t.periodic and t is not CLOCK}
            self.sent, self.counts = 0, {}
            periodic = [t for t in spec.subscribes if t.periodic]
            self.now_inputs = [t.name for t in periodic if t.name != FEEDBACK]
            self.late_inputs = [t.name for t in periodic if t.name == FEEDBACK]
            if polled:
                self.polled = PolledInputs(self)
                for topic in spec.subscribes:
                    self.polled.add(topic, WRITER_HISTORY)
                self.set_clock = self.clock_setter() if CLOCK in spec.subscribes else None
                if MARKERS in spec.publishes:  # the viewer's, every markers_period of stamp time
                    self.markers = self.publisher(MARKERS), payload(MARKERS)
                    self.markers_every = max(1, round(defaults["markers_period"] / period))
                self.poses = 0
                self.create_timer(defaults["poll_period"], self.poll, clock=self.steady_clock)
            elif name == "dmr_sim":
                self.clock_pub, self.finished_pub = self.publisher(CLOCK), self.publisher(FINISHED)
                self.started = threading.Event()
                self.subscribe(START, lambda _m: self.started.set())
                threading.Thread(target=self.lockstep, daemon=True).start()
            else:
                for topic in spec.subscribes:
                    self.subscribe(topic, lambda _m, t=topic.name: self.on_input(t), raw=raw)

        def on_input(self, topic):
            self.counts[topic] = self.counts.get(topic, 0) + 1
            while all(self.counts.get(t, 0) > self.sent for t in self.now_inputs) and all(
                self.counts.get(t, 0) >= self.sent for t in self.late_inputs
            ):
                if name == "xbee_bridge":
                    os.write(link_fd, b"f")  # the frame first, then the voltage (as the bridge)
                for pub, msg in self.outputs.values():
                    pub.publish(msg)
                self.sent += 1

        def poll(self):
            for _info, topic, data in self.polled.take():
                if topic is CLOCK and self.set_clock:
                    self.set_clock(data)
                elif topic is TRACKED_POSES and TRACKING_ERROR.name in self.outputs:  # the viewer's tracking error, and its markers
                    pub, msg = self.outputs[TRACKING_ERROR.name]
                    pub.publish(msg)
                    if self.poses % self.markers_every == 0:
                        self.markers[0].publish(self.markers[1])
                    self.poses += 1

        def lockstep(self):
            """dmr_sim's periods: /clock, the truth, then the bridge's frame."""
            self.started.wait()
            start = time.monotonic()
            for k in range(count):
                clock = CLOCK.msg_class(clock=seconds_to_stamp(k * period))
                self.clock_pub.publish(serialize_message(clock) if raw else clock)
                for pub, msg in self.outputs.values():
                    pub.publish(msg)
                if not os.read(link_fd, 1):
                    return
            print(f"floor: {count} periods in {time.monotonic() - start:.3f} s", flush=True)
            self.finished_pub.publish(FINISHED.msg_class())

    return spin_nodes([Floor])


def process_cpu(pid: int) -> float:
    """CPU seconds a process has used so far, its threads included (0 once it is gone)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")  # utime, stime


def run(domain: int, how: str, bag, timeout: float = 120.0) -> tuple[float, dict[str, float]]:
    """One floor run, its messages from `bag`: (wall s of dmr_sim's periods, {node: CPU s in them})."""
    import signal
    import subprocess

    from dmr_common.handshake import Handshake
    from dmr_common.topics import FINISHED, START

    from dmr_bringup.graph import nodes_for
    from dmr_bringup.launcher import lockstep_policy
    from dmr_bringup.supervisor import ros_environment

    env = ros_environment(domain)
    import rclpy

    names = [n.name for n in nodes_for(hardware=False)]
    sim_end, bridge_end = os.pipe()  # the serial link's stand-in: the bridge writes, dmr_sim reads
    policy = os.sched_getscheduler(0), os.sched_getparam(0)
    os.sched_setscheduler(0, lockstep_policy(), os.sched_param(0))  # as the launcher's --fast forks its nodes
    procs = {}
    try:
        for n in names:
            fd = {"dmr_sim": sim_end, "xbee_bridge": bridge_end}.get(n, -1)
            cmd = [sys.executable, __file__, n, how, str(fd), str(bag)]
            procs[n] = subprocess.Popen(cmd, env=env, pass_fds=(fd,) if fd >= 0 else (), stdout=subprocess.PIPE, text=True)
    finally:
        os.sched_setscheduler(0, *policy)
    os.close(sim_end)
    os.close(bridge_end)
    rclpy.init()
    node = rclpy.create_node("dmr_floor")
    try:
        handshake = Handshake(node)
        start_pub = node.create_publisher(START.msg_class, START.name, START.qos(writer=True))
        finished = threading.Event()
        node.create_subscription(FINISHED.msg_class, FINISHED.name, lambda _m: finished.set(), FINISHED.qos())
        deadline = time.monotonic() + timeout
        while handshake.unmatched(names):
            if time.monotonic() > deadline:
                raise SystemExit("bench graph --floor-only: not connected: " + "; ".join(handshake.unmatched(names)))
            rclpy.spin_once(node, timeout_sec=0.05)
        started = {n: process_cpu(p.pid) for n, p in procs.items()}
        start_pub.publish(START.msg_class())
        while not finished.is_set() and time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.05)
        loop_cpu = {n: process_cpu(p.pid) - started[n] for n, p in procs.items()}
        if not finished.is_set():
            raise SystemExit(f"bench graph --floor-only: the {how} floor graph stalled (no /dmr/finished within {timeout:.0f} s)")
    finally:
        node.destroy_node()
        rclpy.shutdown()
        for p in procs.values():
            p.send_signal(signal.SIGINT)
        said = {n: p.communicate(timeout=30)[0] for n, p in procs.items()}
    wall = float(said["dmr_sim"].split(" in ")[1].split()[0])
    return wall, loop_cpu


if __name__ == "__main__":
    sys.exit(node_main(sys.argv[1], sys.argv[2], int(sys.argv[3]), sys.argv[4]))
