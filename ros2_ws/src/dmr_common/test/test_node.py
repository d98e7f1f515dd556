"""The node base on a real rclpy node: dataclass sections with infinity, named errors, diagnostics."""

import math
from dataclasses import dataclass

import pytest
import rclpy
from dmr_common.node import INFINITY, DMRNode, Param, ParameterError, positive, status
from rclpy.parameter import Parameter


@dataclass(frozen=True)
class Limits:
    gain: float = 1.0
    cap: float = math.inf
    pair: tuple = (1.0, 2.0)

    def __post_init__(self):
        if self.gain <= 0:
            raise ValueError(f"gain must be > 0, got {self.gain}")


class Probe(DMRNode):
    PARAMS = [Param("rate_hz", 10.0, "a rate", positive, "> 0")]

    def __init__(self, **kwargs):
        super().__init__("probe", **kwargs)
        self.limits = self.declare_section("limits", Limits)

    def diagnostics(self):
        return status("probe: test", "fine", rate=self.cfg["rate_hz"])


def make(**overrides):
    context = rclpy.Context()
    context.init()
    try:
        node = Probe(context=context, parameter_overrides=[Parameter(k, value=v) for k, v in overrides.items()])
        values = node.cfg, node.limits, {p.name: p.value for p in node.get_parameters(["limits.cap"])}
        node.destroy_node()
        return values
    finally:
        context.shutdown()


def test_infinity_is_declared_as_a_large_number_and_read_back_as_inf():
    cfg, limits, declared = make()
    assert declared["limits.cap"] == INFINITY and limits.cap == math.inf and limits.pair == (1.0, 2.0)
    _, limits, _ = make(**{"limits.cap": 3.0, "limits.pair": [4.0, 5.0]})
    assert limits.cap == 3.0 and limits.pair == (4.0, 5.0)


def test_errors_name_the_parameter():
    with pytest.raises(ParameterError, match="'rate_hz'.*> 0"):
        make(rate_hz=-1.0)
    with pytest.raises(ParameterError, match="'limits.\\*'.*gain must be > 0"):
        make(**{"limits.gain": 0.0})
    with pytest.raises(ParameterError, match="'limits.gain'"):
        make(**{"limits.gain": "high"})


TICKER = """
from dmr_common.node import DMRNode, spin_nodes

class Ticker(DMRNode):
    def __init__(self):
        super().__init__("ticker")
        self.create_timer(0.05, lambda: print("tick", flush=True), clock=self.steady_clock)

    def on_shutdown(self):
        print("stopped", flush=True)

raise SystemExit(spin_nodes([Ticker]))
"""


@pytest.mark.parametrize("executor", ["events", "single"])
def test_a_node_runs_its_callbacks_and_stops_cleanly_on_either_executor(executor):
    """DMR_EXECUTOR picks rclpy's EventsExecutor (default) or SingleThreadedExecutor; on both the
    timers fire (the EventsExecutor's own spin() runs none in this rclpy: spin_nodes loops
    spin_once) and SIGINT ends the spin with on_shutdown()."""
    import os
    import signal
    import subprocess
    import sys
    import threading

    env = {**os.environ, "DMR_EXECUTOR": executor}
    proc = subprocess.Popen([sys.executable, "-u", "-c", TICKER], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
    watchdog = threading.Timer(30.0, proc.kill)  # a node that never ticks fails the test, not hangs it
    watchdog.start()
    try:
        lines = [proc.stdout.readline() for _ in range(3)]
        assert lines == ["tick\n"] * 3, lines
    finally:
        watchdog.cancel()
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=20)
    assert proc.returncode == 0 and out.rstrip().endswith("stopped"), out


WORKER = """
import time
from std_msgs.msg import Empty
from dmr_common.node import DMRNode, spin_nodes

class Worker(DMRNode):
    def __init__(self):
        super().__init__("worker")
        self.out = self.create_publisher(Empty, "worker_out", 1)
        self.create_timer(0.05, self.work, clock=self.steady_clock)

    def work(self):
        print("begin", flush=True)
        end = time.monotonic() + 0.5
        while time.monotonic() < end:  # Python code, where a KeyboardInterrupt would land
            pass
        self.out.publish(Empty())  # fails on a context already shut down
        print("end", flush=True)

    def on_shutdown(self):
        self.out.publish(Empty())
        print("stopped", flush=True)

raise SystemExit(spin_nodes([Worker]))
"""


@pytest.mark.parametrize("executor, signal_name", [("events", "SIGINT"), ("single", "SIGINT"), ("events", "SIGTERM")])
def test_a_stop_signal_in_the_middle_of_a_callback_lets_it_finish_then_stops(executor, signal_name):
    """SIGINT or SIGTERM arrives while a callback runs: the callback ends as it would, its
    publish included, then on_shutdown() runs (and can publish) and the process exits 0 (the
    recorder's batch in hand is written, not cut short; the bridge's voltage for its last frame
    is published)."""
    import os
    import signal
    import subprocess
    import sys

    env = {**os.environ, "DMR_EXECUTOR": executor}
    proc = subprocess.Popen([sys.executable, "-u", "-c", WORKER], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
    try:
        first = proc.stdout.readline()
        assert first == "begin\n", first + proc.stdout.read()[-2000:]
        proc.send_signal(getattr(signal, signal_name))
        out, _ = proc.communicate(timeout=20)
    finally:
        proc.kill()
    assert proc.returncode == 0, out
    assert out.split() == ["end", "stopped"], out


def test_an_unknown_executor_is_refused_by_name():
    import os
    import subprocess
    import sys

    env = {**os.environ, "DMR_EXECUTOR": "multi"}
    result = subprocess.run([sys.executable, "-c", TICKER], capture_output=True, text=True, env=env, timeout=60)
    assert result.returncode != 0 and "DMR_EXECUTOR='multi': one of events, single" in result.stderr


@pytest.mark.parametrize("raw", [False, True])
def test_a_sim_time_node_that_reads_clock_has_one_reader_and_its_clock_is_set_before_its_callback(raw):
    """rclpy's TimeSource reads /clock with a reader of its own: a node that reads /clock too
    had two (two deliveries for the publisher, in either order). subscribe(CLOCK) keeps one,
    which sets the node's clock first; a sim-time node that does not read /clock keeps rclpy's
    until it takes the clock over (clock_setter)."""
    from builtin_interfaces.msg import Time
    from dmr_common.topics import CLOCK
    from rclpy.executors import SingleThreadedExecutor
    from rosgraph_msgs.msg import Clock

    context = rclpy.Context()
    context.init()
    sim_time = [Parameter("use_sim_time", value=True)]
    try:
        reader = Probe(context=context, parameter_overrides=sim_time)
        seen = []
        reader.subscribe(CLOCK, lambda msg: seen.append((reader.now(), msg)), raw=raw)
        follower = DMRNode("follower", context=context, parameter_overrides=sim_time)
        source = rclpy.create_node("source", context=context)
        pub = source.create_publisher(Clock, CLOCK.name, CLOCK.qos(writer=True))
        executor = SingleThreadedExecutor(context=context)
        for node in (reader, follower, source):
            executor.add_node(node)
        for t in (5, 6):
            for _ in range(200):  # until both readers are matched and have it
                pub.publish(Clock(clock=Time(sec=t)))
                executor.spin_once(timeout_sec=0.01)
                if seen and seen[-1][0] == t and follower.now() == t:
                    break
        assert [now for now, _ in seen][-1] == 6.0 and all(now in (5.0, 6.0) for now, _ in seen)
        assert isinstance(seen[-1][1], bytes if raw else Clock)
        assert [s.topic_name for s in reader.subscriptions].count(CLOCK.name) == 1
        assert [s.topic_name for s in follower.subscriptions].count(CLOCK.name) == 1 and follower.now() == 6.0
        # a node that takes its clock over has no reader left, and its clock follows what it is given
        set_own = follower.clock_setter()
        set_own(Clock(clock=Time(sec=7)))
        assert CLOCK.name not in [s.topic_name for s in follower.subscriptions] and follower.now() == 7.0
        executor.shutdown()
        for node in (reader, follower, source):
            node.destroy_node()
    finally:
        context.shutdown()


def test_a_cdr_subscription_gets_named_tuples_drops_what_is_not_one_and_a_cdr_publisher_is_read_by_rclpy():
    """subscribe(as_cdr=True): each message as dmr_common.cdr's named tuples; bytes that are not
    one (a short message, a big-endian one) are dropped with an error logged, and the node goes
    on to the next. publisher(as_cdr=True): what it writes, an rclpy subscriber reads as the message."""
    from dmr_common import cdr
    from dmr_common.topics import FOLLOWER_POSE, LEADER_POSE
    from geometry_msgs.msg import PoseStamped
    from rclpy.executors import SingleThreadedExecutor

    context = rclpy.Context()
    context.init()
    try:
        reader = Probe(context=context)
        seen, heard = [], []
        reader.subscribe(LEADER_POSE, seen.append, as_cdr=True)
        writer = DMRNode("writer", context=context)
        raw = writer.publisher(LEADER_POSE)  # one writer: what it sends comes in order
        pub = writer.publisher(FOLLOWER_POSE, as_cdr=True)
        listener = rclpy.create_node("listener", context=context)
        listener.create_subscription(PoseStamped, FOLLOWER_POSE.name, heard.append, FOLLOWER_POSE.qos())
        executor = SingleThreadedExecutor(context=context)
        for node in (reader, writer, listener):
            executor.add_node(node)
        Pose, Header = cdr.message_type(LEADER_POSE.type), cdr.message_type("std_msgs/msg/Header")
        pose = Pose().pose
        good = Pose(Header(frame_id="world"), pose._replace(position=pose.position._replace(x=1.5)))
        for _ in range(300):  # until both readers are matched
            if raw.get_subscription_count() and pub.publisher.get_subscription_count():
                break
            executor.spin_once(timeout_sec=0.01)
        raw.publish(b"\x00\x01\x00\x00\x05")  # too short for a stamp
        raw.publish(b"\x00\x00\x00\x00" + bytes(60))  # big endian
        raw.publish(cdr.serialize(good, LEADER_POSE.type))
        pub.publish(good)
        for _ in range(300):
            executor.spin_once(timeout_sec=0.01)
            if seen and heard:
                break
        assert seen == [good] and isinstance(seen[0], Pose)
        assert [(m.header.frame_id, m.pose.position.x, m.pose.orientation.w) for m in heard] == [("world", 1.5, 1.0)]
        executor.shutdown()
        for node in (reader, writer, listener):
            node.destroy_node()
    finally:
        context.shutdown()
