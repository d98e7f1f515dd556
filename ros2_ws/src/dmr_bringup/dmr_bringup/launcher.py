"""`./dmr launch sim|hardware|replay`: the DMR graph as child processes, one per node.

Simulation: every node of dmr_bringup.graph. Hardware: the same without the simulation nodes;
the bridge opens the XBee adapter and the poses come from a motion-capture driver (vrpn_mocap
topic names by default). Replay: the estimator and/or controller again, on a bag's inputs.

What each node gets is run_config.node_parameters (the ros2 launch file reads it too); the
processes are run_config's Supervisor's. The launcher waits until the graph is connected (the
start handshake, dmr_common.handshake: every node has matched every other on each topic, as each
node reports) before it publishes /dmr/start, stops after
the duration or on Ctrl-C, prints where the bag is and a short metrics summary, and exits
non-zero naming the node when a node dies.

--fast: simulated time in lockstep (dmr_sim publishes /clock and waits for each command), as
fast as the graph goes; every node uses stamps, not arrival order, so runs repeat. Its processes
run under SCHED_BATCH (`lockstep_policy`).

--respawn NODE,...: those nodes are started again `--respawn-delay` s after they die (a
respawned recorder writes a new file beside the first, `BAG.respawnN.mcap`); a death of any other
node ends the run. The scenario's `kill` faults are the launcher's: it SIGKILLs the named node
at that time of the run; in lockstep on that period exactly: dmr_sim holds the period after its
/clock, before its truth, until the launcher has killed and publishes /dmr/start again, and the
next period until the respawned nodes are matched both ways and it publishes it once more
(Handshake.rejoined): the dead are dead for that one period, on every run. A respawned node
that dies unkilled is told to dmr_sim the same way, from the period it is in when the death is
seen (which one is the crash's timing, not the run's). Every death, kill and respawn goes on
/diagnostics as `launcher: supervisor`, so the bag holds it.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import rclpy
import yaml
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from dmr_common.conversions import stamp_seconds
from dmr_common.handshake import Handshake
from dmr_common.topics import CLOCK, DIAGNOSTICS, FINISHED, FOLLOWER_POSE, LEADER_POSE, START, VELOCITY_ESTIMATE
from geometry_msgs.msg import PoseStamped, TwistWithCovarianceStamped
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Empty

from dmr_estimator.particle_filter import PFConfig

from .analysis import bag_metrics
from .bag import check_bag, read_metadata
from .firmware_robot import build_firmware
from .graph import BY_NAME, NODES, nodes_for, outputs
from .replay import load_plan, play
from .run_config import Hardware, View, node_parameters
from .scenario import PROCESS_FAULTS, Scenario, load_scenario
from .supervisor import LaunchError, Supervisor, ros_environment, say

DEFAULT_SCENARIO = "trial1_sinusoid"
REPLAYABLE = [n.name for n in NODES if n.replayable]
DEFAULT_VIEW = View()


@dataclass(frozen=True)
class StartChecks:
    """Hardware: what must hold before the robot is driven."""

    pose_timeout: float = 15.0  # s to wait for both pose topics and a converged estimate
    converged_std: float = PFConfig.converged_std_v  # m/s: std of v1 under which the estimate counts as converged
    ask: bool = True  # on a terminal, ask before the start


@dataclass(frozen=True)
class Respawn:
    """Which nodes come back when they die, and after how long (ros2 launch's convention)."""

    nodes: tuple = ()
    delay: float = 1.0


LOCKSTEP_POLICIES = {"batch": os.SCHED_BATCH, "normal": os.SCHED_OTHER}


def lockstep_policy() -> int:
    """--fast: the scheduling policy of the launcher's main thread (and so of the threads it
    starts and the node processes it forks, which inherit it), SCHED_BATCH.
    A node woken by a message then does not preempt the one that sent it, which ends its publish
    to every reader and goes back to waiting first: lockstep is bound by throughput, not by any
    one message's latency. A 60 s run took 0.86x the wall time of one under SCHED_OTHER (16
    alternated rounds on 2 cores, 14 faster). Real time keeps SCHED_OTHER, where a woken node
    should run at once (pose to voltage p99 the same either way, 6 rounds); so does hardware.
    DMR_FAST_SCHED=normal: SCHED_OTHER in --fast too (`./dmr bench graph` compares them)."""
    choice = os.environ.get("DMR_FAST_SCHED", "batch")
    if choice not in LOCKSTEP_POLICIES:
        raise ValueError(f"DMR_FAST_SCHED={choice!r}: one of {', '.join(LOCKSTEP_POLICIES)}")
    return LOCKSTEP_POLICIES[choice]


def _respawned(name: str, params: dict, count: int) -> dict:
    """A respawned node's parameters: the recorder writes a new file (the killed one stays as it
    is, for `bag recover`); the estimator does not report tracking before it has converged (the
    robots are moving: its first guess is no start)."""
    if name == "estimator":
        return {**params, "pf.converge_first": True}
    if name != "recorder":
        return params
    first = Path(params["output"])
    return {**params, "output": str(first.with_name(f"{first.stem}.respawn{count}{first.suffix}"))}


def run(scenario: Scenario, fast: bool, run_dir: Path, record: bool, domain_id: int | None, settle: float,
        hardware: Hardware | None = None, checks: StartChecks = StartChecks(), robot: str = "emulator",
        respawn: Respawn = Respawn(), view: View | None = DEFAULT_VIEW, compose: tuple | str = ()) -> int:  # fmt: skip
    """One run in `run_dir` (its bag there unless not `record`); 0 when it ran to its end. robot
    "firmware": the leader firmware in simavr at the far end of the link instead of the emulator.
    `compose`: these nodes in one process ("all": every node of the run)."""
    run_dir = run_dir.resolve()
    stamp = f"{time.strftime('%Y%m%d_%H%M%S')}_{os.getpid()}"
    bag = str(run_dir / f"dmr_{scenario.name}_{stamp}.mcap") if record else None
    work = run_dir / f".run_{stamp}"
    fast = fast and hardware is None
    policy = lockstep_policy() if fast else None
    firmware = build_firmware(work / "firmware") if robot == "firmware" and hardware is None else None
    params = node_parameters(scenario, fast, str(work / "robot"), bag, hardware, firmware, view)  # a bad scenario stops here
    unknown = sorted(set(respawn.nodes) - set(params))
    if unknown:
        raise ValueError(f"--respawn: {', '.join(unknown)} not in this run (its nodes: {', '.join(params)})")
    kills = list(scenario.faults_of(PROCESS_FAULTS))
    absent = sorted({k.node for k in kills} - set(params))
    if absent:
        raise ValueError(f"fault 'kill': {', '.join(absent)} not in this run (its nodes: {', '.join(params)})")
    compose = _composed(compose, params, respawn, kills)
    if fast:  # the node that publishes /clock there is the lockstep's clock and plant
        clock = sorted({s.name for s in BY_NAME.values() if CLOCK in s.publishes} & ({k.node for k in kills} | set(respawn.nodes)))
        if clock:
            raise ValueError(
                f"--fast: {', '.join(clock)} is killed by a fault or respawned, but it is the lockstep's clock and plant: "
                "started again, it would start the run again at t = 0; kill it in real time, or leave it out"
            )
    run_dir.mkdir(parents=True, exist_ok=True)
    events = []  # (level, text) of deaths and respawns, published on /diagnostics from the loop
    supervisor = Supervisor(
        work,
        ros_environment(domain_id),
        respawn.nodes,
        respawn.delay,
        _respawned,
        on_event=lambda level, text: events.append((level, text)),
    )
    if "recorder" in params:
        params["recorder"]["run_config"] = yaml.safe_dump({n: p for n, p in params.items() if n != "recorder"})

    code = 0
    previous_policy = os.sched_getscheduler(0), os.sched_getparam(0)
    if policy is not None:
        os.sched_setscheduler(0, policy, os.sched_param(0))
    rclpy.init()
    node = rclpy.create_node(f"dmr_launcher_{os.getpid()}")
    sim_now = [0.0]
    tty = sys.stdout.isatty()
    if fast and (kills or tty):
        # depth 1: the run loop below reads the newest tick 20 times a second, not every period;
        # only for a kill's time or the progress line (one reader fewer of dmr_sim's /clock)
        node.create_subscription(Clock, CLOCK.name, lambda m: sim_now.__setitem__(0, stamp_seconds(m.clock)), 1)
    # --fast: dmr_sim has run the last period, on the bridge's frame for it, which the bridge has
    # published as it wrote it: the run's messages are out; the recorder, stopped last, takes them
    finished = threading.Event()
    if fast:
        node.create_subscription(Empty, FINISHED.name, lambda _: finished.set(), FINISHED.qos())
    start_pub = node.create_publisher(Empty, START.name, START.qos())
    diagnostics_pub = node.create_publisher(DiagnosticArray, DIAGNOSTICS.name, DIAGNOSTICS.qos())
    handshake = Handshake(node)  # the launcher's own publishers and subscriptions are a party's

    def tell():
        """Print and publish what the supervisor saw (the bag keeps it)."""
        while events:
            level, text = events.pop(0)
            say(f"dmr: {text}")
            array = DiagnosticArray()
            array.header.stamp = node.get_clock().now().to_msg()
            code = {"warn": DiagnosticStatus.WARN, "error": DiagnosticStatus.ERROR}.get(level, DiagnosticStatus.OK)
            array.status.append(DiagnosticStatus(level=code, name="launcher: supervisor", message=text, hardware_id=scenario.name))
            diagnostics_pub.publish(array)

    interrupted = threading.Event()
    previous = signal.signal(signal.SIGINT, lambda *_: interrupted.set())
    signal.signal(signal.SIGTERM, lambda *_: interrupted.set())
    try:
        specs = nodes_for(hardware is not None, record=bag is not None, view=view is not None)
        composed = [s for s in specs if s.name in compose]
        for spec in specs:
            if spec not in composed:
                supervisor.start(spec, params[spec.name])
            elif spec is composed[-1]:  # when the nodes before it (and what they need) have started
                supervisor.start_composed(composed, params)
        t_up = time.monotonic()
        _wait_for_graph(node, supervisor, handshake, interrupted)
        connected = time.monotonic() - t_up
        if hardware:
            _wait_for_poses(node, hardware, checks, interrupted)
        time.sleep(settle)
        start_pub.publish(Empty())
        t_start = time.monotonic()
        mode = "lockstep" if fast else "real time"
        say(f"dmr: graph connected {connected:.1f} s after its processes started")
        if view is not None:
            supervisor.children[supervisor.process_of["viewer"]].announce_view("dmr")
        say(f"dmr: started {scenario.name} ({scenario.controller}, {mode}, {scenario.duration:g} s)")
        rejoining, gone, went = [], "", 0.0  # --fast: nodes killed or dead and respawned, for which dmr_sim holds; how and when they went

        def hold(names, how):
            """--fast: `names` are dead; the first dead of a hold is dmr_sim's word to hold."""
            nonlocal gone, went
            if not rejoining:
                start_pub.publish(Empty())
                gone, went = how, time.monotonic()
            rejoining.extend(names)

        while not interrupted.is_set():
            # 20 times a second, the newest /clock: spinning on every tick cost the launcher 3 ms
            # of CPU per period of a --fast run (a kill is exact anyway: dmr_sim holds its period)
            interrupted.wait(0.05)
            for _ in range(20 if rejoining else 2):  # one callback a call: in --fast, the newest /clock and the end
                rclpy.spin_once(node, timeout_sec=0)
            elapsed = sim_now[0] if fast else time.monotonic() - t_start
            due = [k for k in kills if elapsed >= k.at]
            if due and fast:
                handshake.forget([k.node for k in due])  # the peers' counts with the dead still in them
            for kill in due:
                kills.remove(kill)
                supervisor.kill(kill.node, wait=2.0 if fast else 0.0)
            if due and fast:
                hold([k.node for k in due], "the kill")  # dmr_sim holds the kill's period until it hears this again
            elif rejoining and not handshake.rejoined(rejoining):
                start_pub.publish(Empty())  # and the next period until the respawned nodes hear it
                events.append(
                    ("info", f"{', '.join(rejoining)} matched again {time.monotonic() - went:.1f} s after {gone}: the run goes on")
                )
                rejoining.clear()
            try:
                supervisor.check_alive()
                died = supervisor.take_unplanned_deaths()
                if died and fast:  # dmr_sim holds as for a kill, from the period it is in (a death's is no one's choice)
                    handshake.forget(died)
                    hold(died, "its death")
                tell()
            except LaunchError:
                # let the rest of the graph react as it must (the bridge: 0 V after its timeout), on record
                grace = time.monotonic() + 1.0
                while time.monotonic() < grace:
                    rclpy.spin_once(node, timeout_sec=0.05)
                raise
            if tty:
                print(f"\r  t = {elapsed:6.1f} / {scenario.duration:g} s", end="", flush=True)
            over = finished.is_set() if fast else elapsed >= scenario.duration
            if over:
                break
        if tty:
            print()
        wall = time.monotonic() - t_start
        say(f"dmr: {'interrupted' if interrupted.is_set() else 'done'} after {wall:.1f} s wall")
    except LaunchError as exc:
        say(f"dmr: {exc}", file=sys.stderr)
        code = 1
    finally:
        supervisor.stop_all()
        signal.signal(signal.SIGINT, previous)
        node.destroy_node()
        rclpy.try_shutdown()
        os.sched_setscheduler(0, *previous_policy)
    supervisor.tidy(code)
    if bag and Path(bag).exists():
        parts = [_respawned("recorder", {"output": bag}, n)["output"] for n in range(1, supervisor.respawns["recorder"] + 1)]
        print(f"dmr: bag {bag}")
        for part in parts:  # the recorder was respawned: the run goes on in these
            print(f"dmr: bag (after a recorder respawn) {part}")
        _summary(bag, min(scenario.transient, scenario.duration / 2))
    return code


def _composed(compose, params: dict, respawn: Respawn, kills) -> tuple:
    """The nodes to run in one process (none, or two or more), checked against the run."""
    names = tuple(params) if compose == "all" else tuple(compose)
    unknown = sorted(set(names) - set(params))
    if unknown:
        raise ValueError(f"--compose: {', '.join(unknown)} not in this run (its nodes: {', '.join(params)})")
    # a composed node cannot die alone: its process holds the others
    clash = sorted(set(names) & ({k.node for k in kills} | set(respawn.nodes)))
    if clash:
        raise ValueError(
            f"--compose: {', '.join(clash)} is killed by a fault or respawned, and a composed node dies with the others; leave it out"
        )
    return names if len(names) > 1 else ()


def _summary(bag: str, transient: float):
    try:
        m = bag_metrics(bag, transient=transient)
    except Exception as exc:  # a summary is a courtesy: never turn a run into a failure
        print(f"dmr: no metrics summary ({exc})")
        return
    e = m["e_rms"]
    print(
        f"dmr: e_rms x {e['x'] * 100:.2f} cm, y {e['y'] * 100:.2f} cm, theta {e['theta']:.3f} rad; "
        f"voltage std right {m['voltage_std']['right']:.2f} V, left {m['voltage_std']['left']:.2f} V"
    )


def _wait_for_graph(node, supervisor: Supervisor, handshake: Handshake, interrupted, timeout=60.0):
    """Until the start handshake says every running node has matched every other."""
    names = sorted(supervisor.nodes())
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and not interrupted.is_set():
        rclpy.spin_once(node, timeout_sec=0.02)
        supervisor.check_alive(" during start-up")
        if not handshake.unmatched(names):
            return
    if interrupted.is_set():
        raise LaunchError("interrupted during start-up")
    raise LaunchError(f"graph not connected within {timeout:.0f} s: " + "; ".join(handshake.unmatched(names)))


def _wait_for_poses(node, hardware: Hardware, checks: StartChecks, interrupted):
    """Hardware: refuse to start unless both pose topics speak and the estimate has settled."""
    seen = {hardware.leader_pose_topic: 0, hardware.follower_pose_topic: 0}
    settled = []
    subs = [node.create_subscription(PoseStamped, t, lambda _m, t=t: seen.__setitem__(t, seen[t] + 1), 10) for t in seen]
    subs.append(
        node.create_subscription(
            TwistWithCovarianceStamped,
            VELOCITY_ESTIMATE.name,
            lambda m: settled.append(m.twist.covariance[0] < checks.converged_std**2),
            10,
        )
    )
    deadline = time.monotonic() + checks.pose_timeout
    while time.monotonic() < deadline and not interrupted.is_set():
        rclpy.spin_once(node, timeout_sec=0.1)
        if all(seen.values()) and len(settled) >= 5 and all(settled[-5:]):
            break
    for s in subs:
        node.destroy_subscription(s)
    silent = [t for t, n in seen.items() if n == 0]
    if silent:
        raise LaunchError(f"no pose on {', '.join(silent)} within {checks.pose_timeout:g} s: is the mocap driver running?")
    if not (len(settled) >= 5 and all(settled[-5:])):
        raise LaunchError(
            f"the velocity estimate did not converge (std v < {checks.converged_std} m/s) within "
            f"{checks.pose_timeout:g} s; the bridge kept sending 0 V"
        )
    if checks.ask and sys.stdin.isatty():
        input("dmr: poses and estimate are fine; press Enter to start the robot (Ctrl-C aborts) ")


def run_replay(bag: Path, nodes: list[str], overrides: dict, rate: float, domain_id: int | None, settle: float) -> int:
    """The chosen nodes, with the parameters the bag was recorded with (or `overrides`: {node:
    {param: value}}), on the bag's simulated time; their new outputs go into a new bag beside the
    old one."""
    meta = read_metadata(bag, "dmr_run")
    if not meta:
        raise ValueError(f"{bag} holds no run configuration (metadata 'dmr_run'): was it recorded by ./dmr launch?")
    config = yaml.safe_load(meta["nodes"])
    stamp = f"{time.strftime('%Y%m%d_%H%M%S')}_{os.getpid()}"
    out = bag.with_name(f"{bag.stem}.replay_{'_'.join(nodes)}_{stamp}.mcap")
    new_outputs = [t for n in nodes for t in outputs(n)]
    params = {n: {**config[n], **overrides.get(n, {}), "use_sim_time": True} for n in nodes}
    recorder = {
        "use_sim_time": True,
        "output": str(out),
        "topics": new_outputs,
        "run_config": yaml.safe_dump({**config, **params}),
    }
    # what the nodes answer to, at the bag's pace; /clock comes from the bag's time instead
    plan = load_plan(bag, exclude={*new_outputs, DIAGNOSTICS.name, CLOCK.name})
    supervisor = Supervisor(bag.parent / f".replay_{stamp}", ros_environment(domain_id))
    code = 0
    try:
        supervisor.start(BY_NAME["recorder"], recorder)
        for name in nodes:
            supervisor.start(BY_NAME[name], params[name])
        time.sleep(settle)
        play(plan, rate, clock=True, nodes=["recorder", *nodes], delay=60.0)
        supervisor.check_alive(" during the replay")
        time.sleep(1.0)
    except LaunchError as exc:
        say(f"dmr: {exc}", file=sys.stderr)
        code = 1
    finally:
        supervisor.stop_all()
    supervisor.tidy(code)
    print(f"dmr: new outputs of {', '.join(nodes)} in {out}")
    return code


def _overrides(items, nodes) -> dict:
    out = {}
    for item in items or []:
        key, _, value = item.partition(":=")
        node_name, _, param = key.partition(".")
        if node_name not in nodes or not param:
            raise ValueError(f"--set NODE.PARAM:=VALUE for one of {', '.join(nodes)}, got {item!r}")
        out.setdefault(node_name, {})[param] = yaml.safe_load(value)
    return out


def add_arguments(parser: argparse.ArgumentParser):
    parser.add_argument("mode", choices=["sim", "hardware", "replay"])
    parser.add_argument(
        "scenario_or_bag", nargs="?", metavar="SCENARIO|BAG", help="sim, hardware: the scenario (as --scenario); replay: the bag"
    )
    parser.add_argument("--nodes", help=f"replay: nodes to run again on the recorded inputs ({', '.join(REPLAYABLE)})")
    parser.add_argument("--set", nargs="+", metavar="NODE.PARAM:=VALUE", help="replay: override a parameter")
    parser.add_argument("--rate", type=float, default=1.0, help="replay: playback speed factor")
    parser.add_argument("--scenario", help=f"sim, hardware: a shipped scenario name or a YAML file (default {DEFAULT_SCENARIO})")
    parser.add_argument("--controller", help="override the scenario's controller")
    parser.add_argument("--duration", type=float, help="seconds to run")
    parser.add_argument("--seed", type=int)
    parser.add_argument("--fast", action="store_true", help="sim: simulated time in lockstep, as fast as the graph goes")
    parser.add_argument(
        "--robot", choices=["emulator", "firmware"], default="emulator", help="sim: the far end of the link (firmware: simavr, real time)"
    )
    parser.add_argument("--record", metavar="DIR", help="folder for the MCAP bag (default ./bags)")
    parser.add_argument("--no-record", action="store_true")
    parser.add_argument("--domain-id", type=int, help="ROS_DOMAIN_ID for the graph (isolation)")
    parser.add_argument("--port", help="hardware: serial device of the XBee adapter")
    parser.add_argument("--baud", type=int, default=Hardware.baud)
    parser.add_argument("--leader-pose-topic", default=LEADER_POSE.name)
    parser.add_argument("--follower-pose-topic", default=FOLLOWER_POSE.name)
    parser.add_argument("--pose-timeout", type=float, default=StartChecks.pose_timeout, help="hardware: seconds to wait for poses")
    parser.add_argument("--converged-std", type=float, default=StartChecks.converged_std, help="hardware: estimate std of v1 to start, m/s")
    parser.add_argument("--yes", action="store_true", help="hardware: start without asking")
    parser.add_argument("--settle", type=float, default=0.0, help="extra seconds between a connected graph and the start")
    parser.add_argument("--no-view", action="store_true", help="sim, hardware: no viewer (no live view, no scene in the bag)")
    parser.add_argument("--view-port", type=int, default=View.port, help="sim, hardware: the viewer's WebSocket port (0: a free one)")
    parser.add_argument(
        "--view-host", default=View.host, help="sim, hardware: the address the viewer listens on (0.0.0.0: the lab network; see README)"
    )
    parser.add_argument(
        "--compose",
        nargs="?",
        const="all",
        metavar="NODE,...",
        help="sim, hardware: run these nodes (default: all) in one process on one executor, each with its own name, parameters and topics",
    )
    parser.add_argument("--respawn", metavar="NODE,...", help="sim, hardware: nodes to start again when they die")
    parser.add_argument("--respawn-delay", type=float, default=Respawn.delay, help="seconds between a death and the respawn")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="dmr launch", description="Start the DMR graph: sim, hardware, or replay of a bag's inputs.")
    add_arguments(parser)
    args = parser.parse_intermixed_args(argv)
    prog = f"dmr launch {args.mode}"
    try:
        replay_only = {"--nodes": args.nodes, "--set": args.set, "--rate": args.rate != 1.0}
        other_modes = {  # options another mode takes, given: an error, not ignored
            "sim": {**replay_only, "--port": args.port},
            "hardware": {**replay_only, "--fast": args.fast},
            "replay": {
                "--fast": args.fast,
                "--scenario": args.scenario,
                "--respawn": args.respawn,
                "--compose": args.compose,
                "--port": args.port,
            },
        }[args.mode]
        wrong = [flag for flag, given in other_modes.items() if given]
        if wrong:
            raise ValueError(f"{', '.join(wrong)}: not for {args.mode} (see dmr launch --help: each option says its modes)")
        if args.mode == "replay":
            if not args.scenario_or_bag:
                raise ValueError("BAG is required")
            nodes = [n for n in (args.nodes or "").split(",") if n]
            if not nodes or set(nodes) - set(REPLAYABLE):
                raise ValueError(f"--nodes takes {', '.join(REPLAYABLE)} (comma-separated)")
            bag = Path(args.scenario_or_bag).resolve()
            check_bag(bag)
            return run_replay(bag, nodes, _overrides(args.set, nodes), args.rate, args.domain_id, args.settle)
        if args.scenario and args.scenario_or_bag and args.scenario != args.scenario_or_bag:
            raise ValueError(f"two scenarios given ({args.scenario_or_bag} and --scenario {args.scenario}): give one")
        if args.robot == "firmware" and (args.fast or args.mode != "sim"):
            raise ValueError("--robot firmware runs the AVR in wall-clock time: a real-time simulation only (not --fast)")
        if args.mode == "hardware" and not args.port:
            raise ValueError("--port DEV is required (the XBee adapter, e.g. /dev/ttyUSB0)")
        if args.mode == "hardware" and not Path(args.port).exists():
            # at start a missing device is a wrong name, not an adapter to wait for (the bridge
            # waits, with backoff, for one unplugged during a run)
            from serial.tools.list_ports import comports

            here = ", ".join(sorted(p.device for p in comports())) or "none found"
            raise ValueError(f"--port {args.port}: no such device (serial ports on this machine: {here})")
        scenario = load_scenario(args.scenario or args.scenario_or_bag or DEFAULT_SCENARIO)
        changes = {"controller": args.controller, "seed": args.seed, "duration": args.duration}
        scenario = scenario.with_(**{k: v for k, v in changes.items() if v is not None})
        hardware = None
        if args.mode == "hardware":
            hardware = Hardware(args.port, args.baud, args.leader_pose_topic, args.follower_pose_topic)
        checks = StartChecks(args.pose_timeout, args.converged_std, ask=not args.yes)
        record_dir = Path(args.record or "bags")
        if not args.respawn_delay >= 0:
            raise ValueError(f"--respawn-delay must be >= 0 s, got {args.respawn_delay}")
        respawn = Respawn(tuple(n for n in (args.respawn or "").split(",") if n), args.respawn_delay)
        if not 0 <= args.view_port < 65536:
            raise ValueError(f"--view-port must be 0..65535, got {args.view_port}")
        view = None if args.no_view else View(args.view_host, args.view_port)
        compose = "all" if args.compose == "all" else tuple(n for n in (args.compose or "").split(",") if n)
        return run(
            scenario, args.fast, record_dir, not args.no_record, args.domain_id, args.settle, hardware, checks, args.robot, respawn, view,
            compose,
        )  # fmt: skip
    except (OSError, ValueError, RuntimeError) as exc:
        print(f"{prog}: {exc}", file=sys.stderr)
        return 2
