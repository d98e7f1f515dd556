"""`./dmr replay BAG`: republish a recorded bag with its original timing, as `ros2 bag play` does.

Messages go out serialized as recorded (no decode, no re-encode), paced by their log times
divided by --rate. --clock publishes /clock from bag time (the recorded /clock is then not
replayed), so nodes with use_sim_time follow the bag. The space bar pauses and resumes when
attached to a terminal. --view starts a viewer on the replay (the live view, see viewer_node),
with the run's model and polar origin from the bag; it draws the scene anew, so the bag's own
scene topics are not replayed.
"""

from __future__ import annotations

import argparse
import os
import select
import sys
import tempfile
import termios
import threading
import time
import tty
from pathlib import Path

import yaml
from dmr_common.topics import Topic

from .bag import check_bag, read_messages, read_metadata
from .graph import BY_NAME, LATCHED, outputs
from .run_config import View
from .supervisor import LaunchError, Supervisor, ros_environment, say


def _parse_remaps(items):
    remaps = {}
    for item in items or []:
        if ":=" not in item:
            raise ValueError(f"--remap needs FROM:=TO, got {item!r}")
        src, dst = item.split(":=", 1)
        remaps[src] = dst
    return remaps


def load_plan(path, topics=None, exclude=(), start_offset=0.0, duration=None):
    """[(log_time ns, topic, type, data)] in log-time order, filtered; ValueError with a clear reason."""
    check_bag(path)
    items = list(read_messages(path))
    if not items:
        raise ValueError(f"{path}: the bag holds no messages")
    available = sorted({t for t, *_ in items})
    if topics:
        missing = sorted(set(topics) - set(available))
        if missing:
            raise ValueError(f"{path}: no topic {', '.join(missing)} in the bag; it has {', '.join(available)}")
    t0 = items[0][3]
    start = t0 + int(start_offset * 1e9)
    end = start + int(duration * 1e9) if duration else None
    return [
        (log, topic, type_name, data)
        for topic, type_name, data, log in items
        if (not topics or topic in topics) and topic not in exclude and log >= start and (end is None or log <= end)
    ]


class Keyboard:
    """Space toggles pause (only when stdin is a terminal)."""

    def __init__(self):
        self.paused = threading.Event()
        self._old = None
        if sys.stdin.isatty():
            self._old = termios.tcgetattr(sys.stdin)
            tty.setcbreak(sys.stdin.fileno())
            threading.Thread(target=self._read, daemon=True).start()
            print("dmr replay: space pauses and resumes", file=sys.stderr)

    def _read(self):
        while True:
            ready, _, _ = select.select([sys.stdin], [], [], 0.2)
            if ready and os.read(sys.stdin.fileno(), 1) == b" ":
                if self.paused.is_set():
                    self.paused.clear()
                else:
                    self.paused.set()
                print("dmr replay: paused" if self.paused.is_set() else "dmr replay: resumed", file=sys.stderr)

    def restore(self):
        if self._old is not None:
            termios.tcsetattr(sys.stdin, termios.TCSADRAIN, self._old)


def play(plan, rate=1.0, clock=False, loop=False, remaps=None, node_name=None, nodes=None, delay=3.0):
    """Publish the plan with its timing, once the subscribers are matched (waiting at most `delay`
    s, then playing anyway and saying what was not). `nodes`: the DMR nodes that must have
    matched the replay, and each other, by the start handshake (dmr_common.handshake); without,
    whoever subscribes: every topic must have a subscriber, and a DMR node among them must have
    matched the replay from its side too."""
    import rclpy
    from dmr_common.handshake import IN, Handshake
    from rosgraph_msgs.msg import Clock

    remaps = remaps or {}
    rclpy.init()
    node = rclpy.create_node(node_name or f"dmr_replay_{os.getpid()}")
    publishers = {}
    for _, topic, type_name, _ in plan:
        if topic not in publishers:
            spec = Topic(topic, type_name, latched=topic in LATCHED)  # a bag may hold topics that are not ours
            publishers[topic] = node.create_publisher(spec.msg_class, remaps.get(topic, topic), spec.qos(100, writer=True))
    clock_pub = node.create_publisher(Clock, "/clock", 10) if clock else None
    handshake = Handshake(node)  # the replay's publishers are a party's

    def listeners(topic):
        """How many reporting nodes subscribe `topic`, and how many of them hear the replay."""
        heard = [m[(IN, topic)] for m in handshake.reports.values() if (IN, topic) in m]
        return len(heard), sum(n >= 1 for n in heard)

    def gaps():
        if nodes is not None:
            return handshake.unmatched(nodes)
        out = []
        for topic, pub in publishers.items():
            name = remaps.get(topic, topic)
            ours, hearing = listeners(name)
            if pub.get_subscription_count() < max(ours, 1) or hearing < ours:
                out.append(f"nobody subscribes to {name}" if not pub.get_subscription_count() else f"{name} not matched yet")
        return out

    keyboard = Keyboard()
    sent = 0
    try:
        deadline = time.monotonic() + delay
        while gaps() and time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.02)
        left = gaps()
        if left:
            say(f"dmr replay: played anyway after {delay:g} s: {'; '.join(left)}", file=sys.stderr)
        if nodes is None and any(p.get_subscription_count() > listeners(remaps.get(t, t))[0] for t, p in publishers.items()):
            time.sleep(1.0)  # a subscriber that is not a DMR node: its side of discovery is not visible from here
        while True:
            t_bag0 = plan[0][0]
            t_wall0 = time.monotonic()
            paused_for = 0.0
            for log, topic, _, data in plan:
                due = t_wall0 + paused_for + (log - t_bag0) * 1e-9 / rate
                while True:
                    if keyboard.paused.is_set():
                        start = time.monotonic()
                        while keyboard.paused.is_set():
                            time.sleep(0.05)
                        paused_for += time.monotonic() - start
                        due = t_wall0 + paused_for + (log - t_bag0) * 1e-9 / rate
                    wait = due - time.monotonic()
                    if wait <= 0:
                        break
                    if clock_pub is not None and wait > 0.02:  # keep /clock moving while waiting
                        now_bag = t_bag0 + int((time.monotonic() - t_wall0 - paused_for) * rate * 1e9)
                        clock_pub.publish(Clock(clock=_stamp(now_bag)))
                    time.sleep(min(wait, 0.01))
                if clock_pub is not None:
                    clock_pub.publish(Clock(clock=_stamp(log)))
                publishers[topic].publish(bytes(data))
                sent += 1
            if not loop:
                break
    except KeyboardInterrupt:
        pass
    finally:
        keyboard.restore()
        time.sleep(0.2)
        node.destroy_node()
        rclpy.try_shutdown()
    return sent


def _stamp(ns):
    from builtin_interfaces.msg import Time

    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def add_arguments(parser):
    parser.add_argument("bag")
    parser.add_argument("--rate", type=float, default=1.0, help="playback speed factor")
    parser.add_argument("--clock", action="store_true", help="publish /clock from bag time")
    parser.add_argument("--topics", nargs="+", help="only these topics")
    parser.add_argument("--exclude-topics", nargs="+", default=[], help="not these topics")
    parser.add_argument("--start-offset", type=float, default=0.0, help="seconds into the bag to start")
    parser.add_argument("--duration", type=float, help="seconds of the bag to play")
    parser.add_argument("--loop", action="store_true")
    parser.add_argument("--remap", nargs="+", metavar="FROM:=TO", help="publish FROM under the name TO")
    parser.add_argument("--domain-id", type=int)
    parser.add_argument("--view", action="store_true", help="start a viewer (Foxglove WebSocket) on the replay")
    parser.add_argument("--view-port", type=int, default=View.port, help="--view: the WebSocket port (0: a free one)")
    parser.add_argument("--view-host", default=View.host, help="--view: the address it listens on")
    parser.add_argument(
        "--delay", type=float, default=3.0, help="at most this many seconds to wait for every topic's subscribers to be matched"
    )


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="dmr replay", description=__doc__)
    add_arguments(parser)
    args = parser.parse_args(argv)
    if not args.rate > 0:
        parser.error("--rate must be > 0")
    environment = ros_environment(args.domain_id)
    try:
        remaps = _parse_remaps(args.remap)
        exclude = set(args.exclude_topics) | ({"/clock"} if args.clock else set())
        if args.view:
            exclude |= set(outputs("viewer"))  # the viewer draws them anew
        plan = load_plan(args.bag, args.topics, exclude, args.start_offset, args.duration)
    except (OSError, ValueError) as exc:
        print(f"dmr replay: {exc}", file=sys.stderr)
        return 2
    if not plan:
        print("dmr replay: nothing to play in that window of the bag", file=sys.stderr)
        return 2
    supervisor = None
    try:
        if args.view:
            supervisor = Supervisor(Path(tempfile.mkdtemp(prefix="dmr_replay_view_")), environment)
            viewer = supervisor.start(BY_NAME["viewer"], _viewer_parameters(args.bag, args.view_host, args.view_port, args.clock))
            viewer.announce_view("dmr replay")
        sent = play(plan, args.rate, args.clock, args.loop, remaps, delay=max(args.delay, 0.0))
    except LaunchError as exc:
        say(f"dmr replay: {exc}", file=sys.stderr)
        return 1
    finally:
        if supervisor is not None:
            supervisor.stop_all()
            supervisor.tidy(0)
    print(f"dmr replay: {sent} messages")
    return 0


def _viewer_parameters(bag, host: str, port: int, sim_time: bool) -> dict:
    """The viewer of the recorded run (its model, polar origin, stamp pairing), serving host:port."""
    meta = read_metadata(bag, "dmr_run")
    config = yaml.safe_load(meta["nodes"]) if meta else {}
    recorded = config.get("viewer") or {
        **{k: v for k, v in config.get("estimator", {}).items() if k.startswith("model.")},
        "polar_origin": config.get("controller", {}).get("polar_origin", [0.0, 0.0]),
    }
    return {**recorded, "host": host, "port": port, "use_sim_time": sim_time}


if __name__ == "__main__":
    sys.exit(main())
