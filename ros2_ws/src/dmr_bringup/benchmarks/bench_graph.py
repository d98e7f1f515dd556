"""The full ROS graph: `./dmr bench graph`.

1. --fast speed: a 60 s scenario in lockstep, as a multiple of real time.
2. The latency budget per hop, p50 / p90 / p99, measured where each event happens (the bag's
   publish time: when the node sent it): in real time, from a pose's stamp to the mocap pose,
   the estimate, the torque and the voltage (sent right after the command frame was written to
   the serial port), each stamped with the pose's stamp; in lockstep, the wall time from a
   period's /clock to each of those.
3. Recorder drops at the graph's full rate: messages per periodic topic against the periods run.
   Each of 1.-3. four times: one process per node on rclpy's SingleThreadedExecutor under
   SCHED_OTHER (the baseline, DMR_EXECUTOR=single DMR_FAST_SCHED=normal), the same on the
   EventsExecutor, then under SCHED_BATCH in --fast (the default: launcher.lockstep_policy),
   and every node composed in one process (`--compose`).
4. The live view's cost: the same --fast run without the viewer (--no-view), with it, with a
   WebSocket client reading every channel, and with one that subscribes to every channel and
   never reads; wall time against the run without the viewer (goal: within 10 %), and the CPU
   time of the whole run (launcher and nodes, start-up included), which a noisy shared host
   moves less than the wall time.
5. Start: the processes up to the graph connected (the launcher's figure; goal: 3 s at most), a
   short --fast run with viewer and recorder, with Fast DDS's own discovery timing (the
   baseline) and with DMR's profile (dmr_bringup/fastdds_profile.xml), interleaved.
6. What one delivery costs (`--delivery-only`): CPU per message of a writer publishing 500 a
   second with no reader and with one, and of that reader (another process, the EventsExecutor),
   which takes each message as rclpy's Python message or as its CDR bytes (`raw`, as the
   recorder and the viewer do), for a small, a middling and the graph's largest periodic type.
7. The floor of one process per node (`--floor-only`, graph_floor.py): the same graph, each node
   doing nothing but take its inputs and publish a real run's messages, every message taken and
   sent as rclpy's Python message, then every one as CDR bytes, against the real graph, per round;
   wall time and each process's CPU a period in the loop.
"""

import argparse
import asyncio
import json
import os
import re
import resource
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
from dmr_common.topics import CLOCK, LEADER_POSE, VELOCITY_ESTIMATE, WHEEL_TORQUE, WHEEL_VOLTAGE
from graph_floor import process_cpu

from dmr_bringup.analysis import send_times
from dmr_bringup.graph import NODES
from dmr_bringup.recorder import PERIODIC_TOPICS


def launch(out, *args, client=None, env=None):
    """One run: (loop wall time s, bag, graph connected s, CPU s of the launcher and its nodes,
    {process: CPU s in the loop}, from "dmr: started" to "done after");
    `client`: "reading" or "stalled", a WebSocket client on the viewer meanwhile (in this process:
    not counted); `env`: environment variables for it."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    cmd = [sys.executable, "-m", "dmr_bringup.cli", "launch", "sim", "--record", str(out), "--domain-id", "97", "--view-port", "0", *args]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env={**os.environ, **(env or {})})
    lines, loop_cpu = [], {}
    for line in proc.stdout:
        lines.append(line)
        if line.startswith("dmr: started") or line.startswith("dmr: done after"):
            for name, used in node_cpu(proc.pid).items():
                loop_cpu[name] = used - loop_cpu.get(name, 0.0)
        found = re.search(r"viewer: serving (ws://\S+)", line)
        if found and client:
            threading.Thread(target=asyncio.run, args=(_client(found.group(1), client),), daemon=True).start()
    proc.wait()
    after = resource.getrusage(resource.RUSAGE_CHILDREN)  # the launcher has waited for its nodes
    cpu = (after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime)
    out_text = "".join(lines)
    if proc.returncode != 0:
        raise SystemExit(f"launch failed:\n{out_text[-3000:]}")
    wall = float(re.search(r"done after ([0-9.]+) s wall", out_text).group(1))
    connected = float(re.search(r"graph connected ([0-9.]+) s", out_text).group(1))
    return wall, sorted(Path(out).glob("*.mcap"))[0], connected, cpu, loop_cpu


def node_cpu(launcher: int) -> dict[str, float]:
    """{process: CPU s so far} of the launcher and its node processes (a composed one: "composed")."""
    modules = {n.module: n.name for n in NODES}
    out = {"launcher": process_cpu(launcher)}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            if int(stat.read_text().rsplit(")", 1)[1].split()[1]) != launcher:  # its parent
                continue
            argv = (stat.parent / "cmdline").read_bytes().split(b"\0")
        except OSError:
            continue  # gone meanwhile
        module = argv[argv.index(b"-m") + 1].decode() if b"-m" in argv else ""
        out[modules.get(module, "composed" if module == "dmr_bringup.compose" else module)] = process_cpu(int(stat.parent.name))
    return out


async def _client(address, kind):
    import websockets

    async with websockets.connect(address, subprotocols=["foxglove.sdk.v1"], max_queue=1 if kind == "stalled" else 64) as ws:
        await ws.recv()  # serverInfo
        channels = {}
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and len(channels) < 19:
            msg = await asyncio.wait_for(ws.recv(), 10)
            if isinstance(msg, str) and json.loads(msg)["op"] == "advertise":
                channels.update({c["id"]: c for c in json.loads(msg)["channels"]})
        subscribe = [{"id": i, "channelId": c} for i, c in enumerate(channels)]
        await ws.send(json.dumps({"op": "subscribe", "subscriptions": subscribe}))
        try:
            while True:
                if kind == "stalled":
                    await asyncio.sleep(3600)
                await ws.recv()
        except websockets.ConnectionClosed:
            pass


VIEW_CASES = (
    ("no viewer", ("--no-view",), None),
    ("viewer", (), None),
    ("viewer + reading client", (), "reading"),
    ("viewer + stalled client", (), "stalled"),
)


def main(argv=None):
    parser = argparse.ArgumentParser(prog="dmr bench graph", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--view-only", action="store_true", help="only the live view's cost (4.)")
    parser.add_argument("--no-view-cost", action="store_true", help="leave out the live view's cost (4.)")
    parser.add_argument("--start-only", action="store_true", help="only the start (5.)")
    parser.add_argument("--delivery-only", action="store_true", help="only what one delivery costs (6.)")
    parser.add_argument("--floor-only", action="store_true", help="only the floor of one process per node (7.)")
    parser.add_argument("--delivery-reader", nargs=2, metavar=("TYPE", "HOW"), help=argparse.SUPPRESS)  # 6.'s reader process
    parser.add_argument("--starts", type=int, default=5, help="launches per case for the start (5.); 0 leaves it out")
    parser.add_argument(
        "--rounds",
        type=int,
        default=1,
        help="rounds of the view cost (4.) or the floor (7.), the cases interleaved in each (a shared host's slow drift cancels in them)",
    )
    args = parser.parse_args(argv)
    if args.delivery_reader:
        return delivery_reader(*args.delivery_reader)
    if args.delivery_only:
        return delivery_costs()
    if args.rounds < 1:
        parser.error("--rounds must be >= 1")
    with tempfile.TemporaryDirectory() as tmp:
        if args.start_only:
            return start_times(Path(tmp), max(args.starts, 1))
        if args.floor_only:
            return floors(Path(tmp), args.rounds)
        if not args.view_only:
            speeds = {}
            for k, (mode, extra, env) in enumerate(PROCESS_MODES):
                print(f"== {mode}")
                speeds[mode] = latency_and_drops(Path(tmp) / f"mode{k}", extra, env)
            base = speeds[PROCESS_MODES[0][0]]
            print("--fast 60 s scenario, wall time against the baseline: " + "; ".join(f"{m} {w / base:.2f}x" for m, w in speeds.items()))
            if args.starts > 0:
                start_times(Path(tmp), args.starts)
        if args.no_view_cost:
            return 0
        walls, cpus = ({name: [] for name, _, _ in VIEW_CASES} for _ in range(2))
        for k in range(args.rounds):
            # the order reversed every other round: a host's drift within a round then cancels too
            for name, extra, client in VIEW_CASES if k % 2 == 0 else VIEW_CASES[::-1]:
                out = Path(tmp) / f"{name.replace(' ', '_')}_{k}"
                wall, _, _, cpu, _ = launch(out, "--fast", "--duration", "60", *extra, client=client)
                walls[name].append(wall)
                cpus[name].append(cpu)
        print(
            f"live view cost, --fast 60 s scenario, {args.rounds} round(s): median; the median of the per-round ratios to no"
            " viewer (their range); wall time of the loop, then CPU time of the whole run"
        )
        for name in walls:
            figures = []
            for table, unit in ((walls, "s wall"), (cpus, "s CPU")):
                values, base = np.array(table[name]), np.array(table["no viewer"])
                ratios = values / base
                figures.append(f"{np.median(values):6.1f} {unit} {np.median(ratios):5.2f}x ({ratios.min():.2f}-{ratios.max():.2f})")
            print(f"  {name:26s} " + "   ".join(figures))
    return 0


PROCESS_MODES = (
    ("one process per node, SingleThreadedExecutor, SCHED_OTHER (baseline)", (), {"DMR_EXECUTOR": "single", "DMR_FAST_SCHED": "normal"}),
    ("one process per node, EventsExecutor, SCHED_OTHER", (), {"DMR_FAST_SCHED": "normal"}),
    ("one process per node, EventsExecutor, SCHED_BATCH (default)", (), {}),
    ("composed, EventsExecutor", ("--compose",), {}),
)


def start_times(tmp: Path, runs: int) -> int:
    """5.: seconds from the processes up to the graph connected, per discovery profile."""
    from dmr_bringup.supervisor import FASTDDS_PROFILE

    defaults = tmp / "fastdds_defaults.xml"  # the same transport, Fast DDS's own discovery timing
    defaults.write_text(re.sub(r"\s*<discovery_config>.*?</discovery_config>", "", FASTDDS_PROFILE.read_text(), flags=re.S))
    cases = {"Fast DDS's discovery timing (baseline)": defaults, "DMR's profile (fastdds_profile.xml)": FASTDDS_PROFILE}
    times = {name: [] for name in cases}
    for k in range(runs):
        for j, (name, profile) in enumerate(cases.items()):
            env = {"FASTRTPS_DEFAULT_PROFILES_FILE": str(profile), "ROS_AUTOMATIC_DISCOVERY_RANGE": "SYSTEM_DEFAULT"}
            times[name].append(launch(tmp / f"start_{j}_{k}", "--fast", "--duration", "2", env=env)[2])
    print(f"start, processes up to graph connected, {runs} launch(es) each (viewer and recorder on):")
    for name, t in times.items():
        print(f"  {name:40s} median {np.median(t):.1f} s, range {min(t):.1f}-{max(t):.1f} s")
    return 0


def latency_and_drops(tmp, extra=(), env=None) -> float:
    """1.-3. for one layout; returns the --fast run's wall time."""
    wall, bag, *_ = launch(Path(tmp) / "fast", "--fast", "--duration", "60", *extra, env=env)
    fast_wall = wall
    print(f"--fast, 60 s scenario: {wall:.1f} s wall, {60.0 / wall:.1f}x real time")
    sent = send_times(bag, PERIODIC_TOPICS)
    expected = 601
    # periods, not messages: dmr_sim's start-up /clock(0) may be recorded beside period 0's own
    drops = {t: expected - len(stamps) for t, stamps in sent.items()}
    print(f"recorder, lockstep: periods {expected}, missing per topic: {drops}")
    clock = sent[CLOCK.name]
    stamps = sorted(clock)[5:-5]  # the start and the end are not the run's pace
    print("lockstep, wall time from a period's /clock to each event (sent by its node, the bag's publish time):")
    print_hops({s: clock[s] for s in stamps}, {t: sent[t] for t in HOPS})
    period = np.diff([clock[s] for s in stamps]) * 1e-6
    print(f"  period: p50 {np.percentile(period, 50):.1f} ms, p90 {np.percentile(period, 90):.1f} ms")

    wall, bag, *_ = launch(Path(tmp) / "rt", "--duration", "20", *extra, env=env)
    sent = send_times(bag, HOPS)
    print("real time, latency budget per hop, from the mocap pose's stamp to each event (sent by its node):")
    print_hops({s: s for s in sent[LEADER_POSE.name]}, sent)  # a pose's stamp is its origin
    return fast_wall


FLOOR_DOMAIN = 96


def floors(tmp: Path, rounds: int) -> int:
    """7.: the real graph against its floor, the three interleaved in each round (the floor's
    messages from the first round's bag)."""
    import graph_floor

    walls, cpus, payloads = {}, {}, None
    for k in range(rounds):
        wall, bag, _, _, loop_cpu = launch(tmp / f"floor_real_{k}", "--fast", "--duration", "60")
        payloads = payloads or bag
        cases = [("the graph", wall, loop_cpu)]
        for how in graph_floor.HOWS:
            cases.append((f"floor, {how}", *graph_floor.run(FLOOR_DOMAIN, how, payloads)))
        for name, w, c in cases:
            walls.setdefault(name, []).append(w)
            for node, used in c.items():
                cpus.setdefault(name, {}).setdefault(node, []).append(used)
    periods, _ = graph_floor.periods()
    print(f"one process per node, --fast 60 s ({periods} periods), {rounds} round(s), medians; CPU ms a period in the loop:")
    nodes = sorted(cpus["the graph"], key=lambda n: -np.median(cpus["the graph"][n]))
    print(f"  {'':18s} {'wall':>7s} {'x real':>7s} {'CPU':>6s} " + " ".join(f"{n[:10]:>10s}" for n in nodes))
    for name, w in walls.items():
        per = {n: 1e3 * np.median(cpus[name].get(n, [0.0])) / periods for n in nodes}
        wall = np.median(w)
        print(f"  {name:18s} {wall:6.2f}s {60 / wall:6.1f}x {sum(per.values()):6.2f} " + " ".join(f"{per[n]:10.2f}" for n in nodes))
    return 0


DELIVERY_TYPES = ("rosgraph_msgs/msg/Clock", "geometry_msgs/msg/PoseStamped", "nav_msgs/msg/Odometry")
DELIVERY_PERIOD, DELIVERY_MESSAGES, DELIVERY_DOMAIN = 0.002, 2500, 98
DELIVERY_TOPIC = "/dmr_bench/delivery"  # the writer's and its reader's


def _cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


def _ros(domain: int):
    from dmr_bringup.supervisor import ros_environment

    ros_environment(domain)  # DMR's transport and discovery, a domain of its own
    import rclpy

    rclpy.init()
    return rclpy


def delivery_reader(type_name: str, how: str) -> int:
    """6.'s reader: prints the CPU per message it took (after the first), until the writer stops."""
    from dmr_common.topics import Topic

    rclpy = _ros(DELIVERY_DOMAIN)
    from rclpy.experimental import EventsExecutor

    topic = Topic(DELIVERY_TOPIC, type_name)
    node = rclpy.create_node("dmr_bench_reader")
    taken = [0, 0.0]

    def on(_msg):
        taken[0] += 1
        if taken[0] == 1:
            taken[1] = _cpu()

    node.create_subscription(topic.msg_class, topic.name, on, topic.qos(), raw=how == "raw")
    executor = EventsExecutor()
    executor.add_node(node)
    quiet_since = time.monotonic()
    while time.monotonic() - quiet_since < 2.0:  # the writer has stopped (or never came)
        before = taken[0]
        executor.spin_once(timeout_sec=0.1)
        if taken[0] != before:
            quiet_since = time.monotonic()
    print(f"{taken[0]} {1e6 * (_cpu() - taken[1]) / max(taken[0] - 1, 1):.0f}", flush=True)
    return 0


def _write(type_name: str, how: str | None):
    """6.'s writer, in this process: (us of CPU per publish, the reader's messages and us per
    message), `how` None: no reader; the loop's own cost (its sleeps) taken off."""
    from dmr_common.topics import Topic

    reader = None
    if how:
        cmd = [sys.executable, __file__, "--delivery-reader", type_name, how]
        reader = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True)
    rclpy = _ros(DELIVERY_DOMAIN)
    topic = Topic(DELIVERY_TOPIC, type_name)
    node = rclpy.create_node("dmr_bench_writer")
    pub = node.create_publisher(topic.msg_class, topic.name, topic.qos(writer=True))
    deadline = time.monotonic() + 15.0
    while how and pub.get_subscription_count() < 1 and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(0.5)
    msg = topic.msg_class()

    def loop(publish):
        start, due = _cpu(), time.monotonic()
        for _ in range(DELIVERY_MESSAGES):
            publish(msg)
            due += DELIVERY_PERIOD
            time.sleep(max(0.0, due - time.monotonic()))
        return (_cpu() - start) / DELIVERY_MESSAGES

    per_publish = loop(pub.publish) - loop(lambda _m: None)
    node.destroy_node()
    rclpy.shutdown()
    if reader is None:
        return 1e6 * per_publish, 0, float("nan")
    said = reader.communicate(timeout=60)[0].split()
    if reader.returncode != 0 or len(said) != 2:
        raise SystemExit(f"bench graph --delivery-only: the {how} reader of {type_name} failed (exit code {reader.returncode})")
    return 1e6 * per_publish, int(said[0]), float(said[1])


def delivery_costs() -> int:
    """6.: the table of what one delivery costs, writer and reader."""
    print(
        f"one delivery, CPU us per message ({DELIVERY_MESSAGES} messages, {1 / DELIVERY_PERIOD:.0f} a second; the writer's loop taken off):"
    )
    print(f"  {'type':32s} {'writer, no reader':>18s} {'writer, 1 reader':>17s} {'reader, message':>16s} {'reader, CDR':>12s}")
    for type_name in DELIVERY_TYPES:
        alone, _, _ = _write(type_name, None)
        typed_writer, typed_n, typed = _write(type_name, "message")
        _, raw_n, raw = _write(type_name, "raw")
        if min(typed_n, raw_n) < DELIVERY_MESSAGES - 1:
            print(f"  {type_name}: the reader took {typed_n} / {raw_n} of {DELIVERY_MESSAGES}")
        print(f"  {type_name:32s} {alone:18.0f} {typed_writer:17.0f} {typed:16.0f} {raw:12.0f}")
    return 0


HOPS = [LEADER_POSE.name, VELOCITY_ESTIMATE.name, WHEEL_TORQUE.name, WHEEL_VOLTAGE.name]  # along the loop


def print_hops(origin: dict, arrivals: dict):
    """p50 / p90 / p99 of each event after the period's origin, and of each hop after the one before
    (both in ns: {stamp: time}), printed in ms."""
    previous = None
    for topic in HOPS:
        common = [s for s in origin if s in arrivals[topic] and (previous is None or s in arrivals[previous])]
        total = np.array([arrivals[topic][s] - origin[s] for s in common]) * 1e-6
        hop = np.array([arrivals[topic][s] - (arrivals[previous][s] if previous else origin[s]) for s in common]) * 1e-6
        p = lambda x: " / ".join(f"{np.percentile(x, q):5.1f}" for q in (50, 90, 99))  # noqa: E731
        print(f"  {topic:28s} n {len(common):4d}  since origin p50/p90/p99 {p(total)} ms   this hop {p(hop)} ms")
        previous = topic


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
