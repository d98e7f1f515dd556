"""`./dmr launch sim|hardware`: the DMR graph as child processes, one per node.

Simulation: recorder, dmr_sim, vicon_sim, estimator, trajectory_planner, controller, xbee_bridge.
Hardware: the same without dmr_sim and vicon_sim; the bridge opens the XBee adapter and the poses
come from a motion-capture driver (vrpn_mocap topic names by default).

Each node gets a parameter file generated here from the scenario (`node_parameters`, which the
`ros2 launch` file reads too, so the two cannot drift apart). The launcher prefixes each node's
output with its name, waits until the graph is connected before it publishes /dmr/start, stops
after the duration or on Ctrl-C in order (the bridge first, so that it sends zero; the recorder
last), prints where the bag is and a short metrics summary, and exits non-zero naming the node
when a node dies.

--fast: simulated time in lockstep (dmr_sim publishes /clock and waits for each command), as
fast as the graph goes; every node uses stamps, not arrival order, so runs repeat.
"""

from __future__ import annotations

import argparse
import math
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from dataclasses import fields
from pathlib import Path

import yaml

from dmr_controller.trajectory import make_trajectory
from dmr_dynamics.model import DMRParams

from .closed_loop import pf_config
from .scenario import Scenario, load_scenario

SIM_NODES = [
    ("recorder", "dmr_bringup.recorder"),
    ("dmr_sim", "dmr_dynamics.sim_node"),
    ("vicon_sim", "dmr_dynamics.vicon_sim_node"),
    ("estimator", "dmr_estimator.estimator_node"),
    ("trajectory_planner", "dmr_controller.planner_node"),
    ("controller", "dmr_controller.controller_node"),
    ("xbee_bridge", "dmr_xbee_bridge.bridge_node"),
]
DEFAULT_SCENARIO = "trial1_sinusoid"
HARDWARE_SKIP = {"dmr_sim", "vicon_sim"}
STOP_ORDER = ["xbee_bridge", "controller", "estimator", "trajectory_planner", "vicon_sim", "dmr_sim", "recorder"]


def _model_params(prefix: str, params: DMRParams) -> dict:
    return {f"{prefix}.{f.name}": float(getattr(params, f.name)) for f in fields(DMRParams)}


def _plain(value):
    if isinstance(value, tuple):
        return [float(v) for v in value]
    if isinstance(value, float) and math.isinf(value):
        return 1e300
    return value


def node_parameters(
    scenario: Scenario,
    fast: bool,
    port: str,
    bag: str | None,
    hardware: bool = False,
    leader_topic: str = "/vrpn_mocap/leader/pose",
    follower_topic: str = "/vrpn_mocap/follower/pose",
    baud: int = 57600,
) -> dict:
    """{node name: {parameter: value}} for a run of `scenario`."""
    true, nominal = scenario.params()
    traj = make_trajectory(scenario.trajectory, scenario.duration, nominal.h1, nominal.h2)
    traj.check_plan()
    ref0 = traj.sample(0.0)
    off = scenario.initial_offset
    effects = scenario.effects()
    sim_time = {"use_sim_time": bool(fast)}
    noise = scenario.noise
    from dmr_controller import make_controller
    from dmr_dynamics.model import DMRModel

    law = make_controller(scenario.controller, DMRModel(nominal), traj.origin, scenario.controller_params)
    out = {
        "dmr_sim": {
            **sim_time,
            "pty_link": port,
            "lockstep": bool(fast),
            "control_rate_hz": scenario.rate_hz,
            "end_time": scenario.duration if fast else 0.0,
            "initial_pose": [ref0.x + off.x, ref0.y + off.y, ref0.th1 + off.theta, ref0.th2 + off.theta],
            **_model_params("model", true),
            **{f"plant.{k}": float(v) for k, v in effects.to_dict().items()},
        },
        "vicon_sim": {
            **sim_time,
            "rate_hz": scenario.rate_hz,
            "position_noise": noise.position,
            "heading_noise": noise.heading,
            "velocity_noise": noise.velocity,
            "yaw_rate_noise": noise.yaw_rate,
            "seed": scenario.seed,
        },
        "estimator": {
            **sim_time,
            "rate_hz": scenario.rate_hz,
            "sync_stamps": bool(fast),
            "seed": scenario.seed + 1,
            "leader_pose_topic": leader_topic,
            "follower_pose_topic": follower_topic,
            **_model_params("model", nominal),
            **{f"pf.{k}": _plain(v) for k, v in pf_config(scenario).__dict__.items()},
        },
        "trajectory_planner": {
            **sim_time,
            "trajectory": yaml.safe_dump(scenario.trajectory, default_flow_style=True).strip(),
            "duration": scenario.duration,
            "rate_hz": scenario.rate_hz,
            "h1": nominal.h1,
            "h2": nominal.h2,
            "lockstep": bool(fast),
        },
        "controller": {
            **sim_time,
            "controller": scenario.controller,
            "polar_origin": list(traj.origin),
            "rate_hz": scenario.rate_hz,
            "sync_stamps": bool(fast),
            "leader_pose_topic": leader_topic,
            "follower_pose_topic": follower_topic,
            **_model_params("model", nominal),
            **{f"gains.{k}": _plain(v) for k, v in law.config.to_dict().items()},
        },
        "xbee_bridge": {
            **sim_time,
            "port": port,
            "baud": baud,
            "rate_hz": scenario.rate_hz,
            "motor_gain": nominal.motor_gain,
            "motor_damping": nominal.motor_damping,
            "wheel_radius": nominal.r,
            "half_track": nominal.b,
            "voltage_limit": nominal.voltage_limit,
            "keepalive": not fast,
            "sync_stamps": bool(fast),
        },
        "recorder": {**sim_time, "output": bag or "/dev/null"},
    }
    if bag is None:
        del out["recorder"]
    if hardware:
        for name in HARDWARE_SKIP:
            out.pop(name, None)
        out["estimator"]["use_twist"] = False  # a mocap driver's twist is not the paper's delta_k; differentiate
    return out


class Child:
    def __init__(self, name, module, params_file, env):
        self.name = name
        self.lines = []
        cmd = [sys.executable, "-u", "-m", module, "--ros-args", "--params-file", str(params_file)]
        self.popen = subprocess.Popen(
            cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env, start_new_session=True
        )  # our Ctrl-C reaches the children through us, in order
        self._thread = threading.Thread(target=self._pump, daemon=True)
        self._thread.start()

    def _pump(self):
        for line in self.popen.stdout:
            line = line.rstrip("\n")
            self.lines.append(line)
            print(f"[{self.name}] {line}", flush=True)

    def alive(self):
        return self.popen.poll() is None

    def stop(self, timeout=8.0):
        if self.alive():
            self.popen.send_signal(signal.SIGINT)
            try:
                self.popen.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                self.popen.kill()
                self.popen.wait()
        self._thread.join(timeout=2.0)


class LaunchError(RuntimeError):
    pass


def _wait_line(child: Child, prefix: str, timeout: float) -> str:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        for line in child.lines:
            if line.startswith(prefix):
                return line
        if not child.alive():
            raise LaunchError(f"node {child.name} died during start-up (exit code {child.popen.returncode})")
        time.sleep(0.05)
    raise LaunchError(f"node {child.name} did not start within {timeout:.0f} s")


def run(args) -> int:
    scenario = load_scenario(args.scenario)
    changes = {k: v for k, v in (("controller", args.controller), ("seed", args.seed), ("duration", args.duration)) if v is not None}
    scenario = scenario.with_(**changes)
    hardware = args.mode == "hardware"
    run_dir = Path(args.record or "bags").resolve()
    stamp = time.strftime("%Y%m%d_%H%M%S")
    run_dir.mkdir(parents=True, exist_ok=True)
    bag = None if args.no_record else str(run_dir / f"dmr_{scenario.name}_{stamp}_{os.getpid()}.mcap")
    work = run_dir / f".run_{stamp}_{os.getpid()}"
    work.mkdir(parents=True, exist_ok=True)
    port = args.port if hardware else str(work / "robot")
    params = node_parameters(
        scenario, args.fast and not hardware, port, bag, hardware, args.leader_pose_topic, args.follower_pose_topic, args.baud
    )
    if "recorder" in params:
        params["recorder"]["run_config"] = yaml.safe_dump({n: p for n, p in params.items() if n != "recorder"})
    env = dict(os.environ)
    if args.domain_id is not None:
        env["ROS_DOMAIN_ID"] = str(args.domain_id)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env["PYTHONUNBUFFERED"] = "1"
    os.environ.update({k: env[k] for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE") if k in env})

    children: dict[str, Child] = {}
    code = 0
    import rclpy
    from rclpy.qos import DurabilityPolicy, QoSProfile
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import Empty

    rclpy.init()
    node = rclpy.create_node(f"dmr_launcher_{os.getpid()}")
    sim_now = [0.0]
    node.create_subscription(Clock, "/clock", lambda m: sim_now.__setitem__(0, m.clock.sec + m.clock.nanosec * 1e-9), 10)
    start_pub = node.create_publisher(Empty, "/dmr/start", QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL))
    interrupted = threading.Event()
    previous = signal.signal(signal.SIGINT, lambda *_: interrupted.set())
    signal.signal(signal.SIGTERM, lambda *_: interrupted.set())
    try:
        for name, module in SIM_NODES:
            if name not in params:
                continue
            file = work / f"{name}.yaml"
            file.write_text(yaml.safe_dump({name: {"ros__parameters": params[name]}}))
            children[name] = Child(name, module, file, env)
            if name == "dmr_sim":
                _wait_line(children[name], "dmr_sim: serial port", 30)
            if name == "recorder":
                _wait_line(children[name], "recorder: writing", 30)
        _wait_for_graph(node, children, hardware, args, interrupted)
        time.sleep(args.settle)  # let discovery between the nodes themselves settle (the launcher sees only its own view)
        start_pub.publish(Empty())
        t_start = time.monotonic()
        print(
            f"dmr: started {scenario.name} ({scenario.controller}, {'lockstep' if args.fast else 'real time'}, {scenario.duration:g} s)",
            flush=True,
        )
        tty = sys.stdout.isatty()
        while not interrupted.is_set():
            rclpy.spin_once(node, timeout_sec=0.05)
            dead = [c for c in children.values() if not c.alive()]
            if dead:
                # let the rest of the graph react as it must (the bridge: 0 V after its timeout), on record
                grace = time.monotonic() + 1.0
                while time.monotonic() < grace:
                    rclpy.spin_once(node, timeout_sec=0.05)
                raise LaunchError(f"node {dead[0].name} died (exit code {dead[0].popen.returncode})")
            elapsed = sim_now[0] if args.fast else time.monotonic() - t_start
            if args.fast and elapsed >= scenario.duration:
                time.sleep(0.5)  # the last period's messages are on their way to the recorder
            if tty:
                print(f"\r  t = {elapsed:6.1f} / {scenario.duration:g} s", end="", flush=True)
            if elapsed >= scenario.duration:
                break
        if tty:
            print()
        wall = time.monotonic() - t_start
        print(f"dmr: {'interrupted' if interrupted.is_set() else 'done'} after {wall:.1f} s wall", flush=True)
    except LaunchError as exc:
        print(f"dmr: {exc}", file=sys.stderr, flush=True)
        code = 1
    finally:
        for name in STOP_ORDER:
            if name in children:
                children[name].stop()
        signal.signal(signal.SIGINT, previous)
        node.destroy_node()
        rclpy.try_shutdown()
    _tidy(work, code)
    if bag and Path(bag).exists():
        print(f"dmr: bag {bag}")
        try:
            from .analysis import bag_metrics

            m = bag_metrics(bag, transient=min(scenario.transient, scenario.duration / 2))
            e = m["e_rms"]
            print(
                f"dmr: e_rms x {e['x'] * 100:.2f} cm, y {e['y'] * 100:.2f} cm, theta {e['theta']:.3f} rad; "
                f"voltage std right {m['voltage_std']['right']:.2f} V, left {m['voltage_std']['left']:.2f} V"
            )
        except Exception as exc:  # a summary is a courtesy: never turn a run into a failure
            print(f"dmr: no metrics summary ({exc})")
    return code


def _wait_for_graph(node, children, hardware, args, interrupted, timeout=60.0):
    expected = set(children)
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and not interrupted.is_set():
        import rclpy

        rclpy.spin_once(node, timeout_sec=0.1)
        for c in children.values():
            if not c.alive():
                raise LaunchError(f"node {c.name} died during start-up (exit code {c.popen.returncode})")
        names = set(node.get_node_names())
        connected = all(
            node.count_publishers(t) >= 1 and node.count_subscribers(t) >= n for t, n in _expected_subscribers(children, hardware).items()
        )
        if expected <= names and connected:
            if hardware:
                _wait_for_poses(node, args, interrupted)
            return
    if interrupted.is_set():
        raise LaunchError("interrupted during start-up")
    missing = sorted(set(children) - set(node.get_node_names()))
    raise LaunchError(f"graph not connected within {timeout:.0f} s" + (f"; missing nodes: {', '.join(missing)}" if missing else ""))


def _expected_subscribers(children, hardware) -> dict:
    """topic -> how many of our nodes subscribe it: all of them must be discovered before the start."""
    subscribers = {
        "/vrpn_mocap/leader/pose": ["estimator", "controller", "recorder"],
        "/vrpn_mocap/follower/pose": ["estimator", "controller", "recorder"],
        "/dmr/reference": ["controller", "recorder"],
        "/dmr/velocity_estimate": ["controller", "xbee_bridge", "recorder"],
        "/dmr/wheel_torque_cmd": ["xbee_bridge", "recorder"],
        "/dmr/wheel_voltage_cmd": ["estimator", "recorder"],
    }
    if hardware:  # the poses come from outside: _wait_for_poses says which topic is silent
        del subscribers["/vrpn_mocap/leader/pose"], subscribers["/vrpn_mocap/follower/pose"]
    else:
        subscribers.update(
            {
                "/vrpn_mocap/leader/twist": ["estimator", "recorder"],
                "/dmr/ground_truth/leader": ["vicon_sim", "recorder"],
                "/dmr/ground_truth/follower": ["vicon_sim", "recorder"],
            }
        )
    return {t: sum(n in children for n in names) for t, names in subscribers.items()}


def _wait_for_poses(node, args, interrupted):
    """Hardware: refuse to start unless both pose topics speak and the estimate has settled."""
    import rclpy
    from geometry_msgs.msg import PoseStamped, TwistWithCovarianceStamped

    seen = {args.leader_pose_topic: 0, args.follower_pose_topic: 0}
    settled = []
    subs = [node.create_subscription(PoseStamped, t, lambda _m, t=t: seen.__setitem__(t, seen[t] + 1), 10) for t in seen]
    subs.append(
        node.create_subscription(
            TwistWithCovarianceStamped,
            "/dmr/velocity_estimate",
            lambda m: settled.append(m.twist.covariance[0] < args.converged_std**2),
            10,
        )
    )
    deadline = time.monotonic() + args.pose_timeout
    while time.monotonic() < deadline and not interrupted.is_set():
        rclpy.spin_once(node, timeout_sec=0.1)
        if all(seen.values()) and len(settled) >= 5 and all(settled[-5:]):
            break
    for s in subs:
        node.destroy_subscription(s)
    silent = [t for t, n in seen.items() if n == 0]
    if silent:
        raise LaunchError(f"no pose on {', '.join(silent)} within {args.pose_timeout:g} s: is the mocap driver running?")
    if not (len(settled) >= 5 and all(settled[-5:])):
        raise LaunchError(
            f"the velocity estimate did not converge (std v < {args.converged_std} m/s) within "
            f"{args.pose_timeout:g} s; the bridge kept sending 0 V"
        )
    if sys.stdin.isatty() and not args.yes:
        input("dmr: poses and estimate are fine; press Enter to start the robot (Ctrl-C aborts) ")


# the topics each replaceable node publishes: replay leaves them out and records the new ones
REPLAY_OUTPUTS = {"estimator": ["/dmr/velocity_estimate"], "controller": ["/dmr/wheel_torque_cmd"]}


def run_replay(args) -> int:
    """`./dmr launch replay BAG --nodes estimator[,controller]`: the chosen nodes, with the
    parameters the bag was recorded with (or overridden), on the bag's simulated time; their new
    outputs go into a new bag beside the old one."""
    from .bag import check_bag, read_metadata

    bag = Path(args.scenario_or_bag).resolve()
    nodes = [n for n in (args.nodes or "").split(",") if n]
    unknown = sorted(set(nodes) - set(REPLAY_OUTPUTS))
    if not nodes or unknown:
        print(f"dmr launch replay: --nodes takes {', '.join(REPLAY_OUTPUTS)} (comma-separated)", file=sys.stderr)
        return 2
    try:
        check_bag(bag)
        meta = read_metadata(bag, "dmr_run")
    except (OSError, ValueError) as exc:
        print(f"dmr launch replay: {exc}", file=sys.stderr)
        return 2
    if not meta:
        print(
            f"dmr launch replay: {bag} holds no run configuration (metadata 'dmr_run'): was it recorded by ./dmr launch?", file=sys.stderr
        )
        return 2
    config = yaml.safe_load(meta["nodes"])
    stamp = time.strftime("%Y%m%d_%H%M%S")
    out = bag.with_name(f"{bag.stem}.replay_{'_'.join(nodes)}_{stamp}.mcap")
    work = bag.parent / f".replay_{stamp}_{os.getpid()}"
    work.mkdir(parents=True, exist_ok=True)
    outputs = [t for n in nodes for t in REPLAY_OUTPUTS[n]]
    params = {n: {**config[n], "use_sim_time": True} for n in nodes}
    for override in args.set or []:
        key, _, value = override.partition(":=")
        node_name, _, param = key.partition(".")
        if node_name not in params or not param:
            print(f"dmr launch replay: --set NODE.PARAM:=VALUE for one of {', '.join(nodes)}, got {override!r}", file=sys.stderr)
            return 2
        params[node_name][param] = yaml.safe_load(value)
    params["recorder"] = {
        "use_sim_time": True,
        "output": str(out),
        "topics": outputs,
        "run_config": yaml.safe_dump({**config, **{n: params[n] for n in nodes}}),
    }
    env = dict(os.environ)
    if args.domain_id is not None:
        env["ROS_DOMAIN_ID"] = str(args.domain_id)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    modules = dict(SIM_NODES)
    children = {}
    code = 0
    try:
        for name in ["recorder", *nodes]:
            file = work / f"{name}.yaml"
            file.write_text(yaml.safe_dump({name: {"ros__parameters": params[name]}}))
            children[name] = Child(name, modules[name], file, env)
        _wait_line(children["recorder"], "recorder: writing", 30)
        time.sleep(args.settle)
        player = subprocess.run(
            [
                sys.executable,
                "-m",
                "dmr_bringup.cli",
                "replay",
                str(bag),
                "--clock",
                "--rate",
                str(args.rate),
                "--delay",
                "2",
                "--exclude-topics",
                *outputs,
                "/diagnostics",
            ],
            env=env,
            text=True,
            capture_output=True,
        )
        if player.returncode != 0:
            raise LaunchError(f"replay failed: {player.stderr.strip()}")
        dead = [c.name for c in children.values() if not c.alive()]
        if dead:
            raise LaunchError(f"node {dead[0]} died during the replay")
        time.sleep(1.0)
    except LaunchError as exc:
        print(f"dmr: {exc}", file=sys.stderr)
        code = 1
    finally:
        for name in [*nodes, "recorder"]:
            if name in children:
                children[name].stop()
    _tidy(work, code)
    print(f"dmr: new outputs of {', '.join(nodes)} in {out}")
    return code


def _tidy(work: Path, code: int):
    """The run's working files (pty link, parameter files) go when the run ended cleanly; after a
    failure they stay, for whoever looks into it."""
    if code == 0:
        shutil.rmtree(work, ignore_errors=True)
    else:
        print(f"dmr: the run's parameter files are kept in {work}", file=sys.stderr, flush=True)


def add_arguments(parser: argparse.ArgumentParser):
    parser.add_argument("mode", choices=["sim", "hardware", "replay"])
    parser.add_argument(
        "scenario_or_bag", nargs="?", metavar="SCENARIO|BAG", help="sim, hardware: the scenario (as --scenario); replay: the bag"
    )
    parser.add_argument("--nodes", help="replay: nodes to run again on the recorded inputs (estimator, controller)")
    parser.add_argument("--set", nargs="+", metavar="NODE.PARAM:=VALUE", help="replay: override a parameter")
    parser.add_argument("--rate", type=float, default=1.0, help="replay: playback speed factor")
    parser.add_argument("--scenario", help=f"a shipped scenario name or a YAML file (default {DEFAULT_SCENARIO})")
    parser.add_argument("--controller", help="override the scenario's controller")
    parser.add_argument("--duration", type=float, help="seconds to run")
    parser.add_argument("--seed", type=int)
    parser.add_argument("--fast", action="store_true", help="simulated time in lockstep, as fast as the graph goes")
    parser.add_argument("--record", metavar="DIR", help="folder for the MCAP bag (default ./bags)")
    parser.add_argument("--no-record", action="store_true")
    parser.add_argument("--domain-id", type=int, help="ROS_DOMAIN_ID for the graph (isolation)")
    parser.add_argument("--port", help="hardware: serial device of the XBee adapter")
    parser.add_argument("--baud", type=int, default=57600)
    parser.add_argument("--leader-pose-topic", default="/vrpn_mocap/leader/pose")
    parser.add_argument("--follower-pose-topic", default="/vrpn_mocap/follower/pose")
    parser.add_argument("--pose-timeout", type=float, default=15.0, help="hardware: seconds to wait for poses")
    parser.add_argument("--converged-std", type=float, default=0.05, help="hardware: estimate std of v1 to start, m/s")
    parser.add_argument("--yes", action="store_true", help="hardware: start without asking")
    parser.add_argument("--settle", type=float, default=3.0, help="seconds between a connected graph and the start")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="dmr launch", description="Start the DMR graph: sim, hardware, or replay of a bag's inputs.")
    add_arguments(parser)
    args = parser.parse_intermixed_args(argv)
    if args.mode == "replay":
        if not args.scenario_or_bag:
            print("dmr launch replay: BAG is required", file=sys.stderr)
            return 2
        return run_replay(args)
    if args.scenario and args.scenario_or_bag and args.scenario != args.scenario_or_bag:
        print(f"dmr launch: two scenarios given ({args.scenario_or_bag} and --scenario {args.scenario}): give one", file=sys.stderr)
        return 2
    args.scenario = args.scenario or args.scenario_or_bag or DEFAULT_SCENARIO
    if args.mode == "hardware" and not args.port:
        print("dmr launch hardware: --port DEV is required (the XBee adapter, e.g. /dev/ttyUSB0)", file=sys.stderr)
        return 2
    try:
        return run(args)
    except (FileNotFoundError, ValueError) as exc:
        print(f"dmr launch: {exc}", file=sys.stderr)
        return 2
