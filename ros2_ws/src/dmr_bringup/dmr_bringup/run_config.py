"""What describes a run of the graph: every node's parameters, from a scenario's RunSetup (the
path the library loop takes too). `./dmr launch` and the ros2 launch file both call
node_parameters, so they cannot drift apart.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import yaml
from dmr_common.node import to_parameter
from dmr_common.topics import FOLLOWER_POSE, LEADER_POSE

from dmr_dynamics.faults import faults_to_json
from dmr_dynamics.mocap import MOCAP_FAULTS
from dmr_dynamics.model import DMRParams
from dmr_dynamics.plant import PLANT_FAULTS
from dmr_xbee_bridge.robot_emulator import LINK_FAULTS

from .graph import nodes_for
from .scenario import PROCESS_FAULTS, Scenario, pf_config, run_setup


@dataclass(frozen=True)
class Hardware:
    """The two ends a hardware run changes: the XBee adapter and the mocap driver's topics."""

    port: str
    baud: int = 57600
    leader_pose_topic: str = LEADER_POSE.name
    follower_pose_topic: str = FOLLOWER_POSE.name


@dataclass(frozen=True)
class View:
    """Where the viewer's Foxglove WebSocket listens (port 0: a free one)."""

    host: str = "127.0.0.1"
    port: int = 8765


def _model(params: DMRParams) -> dict:
    return {f"model.{f.name}": float(getattr(params, f.name)) for f in fields(DMRParams)}


def _section(prefix: str, values: dict) -> dict:
    return {f"{prefix}.{k}": to_parameter(v) for k, v in values.items()}


def node_parameters(
    scenario: Scenario,
    fast: bool,
    port: str,
    bag: str | None,
    hardware: Hardware | None = None,
    firmware: tuple | None = None,
    view: View | None = View(),
) -> dict:
    """{node name: {parameter: value}} for a run of `scenario`: in simulation (the bridge's serial
        port `port` is dmr_sim's pty link; `firmware` = (ELF, harness) puts the real firmware at the
        far end instead of the emulator) or on `hardware`; with a recorder writing `bag` unless None,
    with a viewer serving `view` unless None."""
    if scenario.estimator != "particle_filter":  # the graph's velocities are the estimator node's
        raise ValueError(
            f"scenario key 'estimator': the graph runs the particle filter (the estimator node); "
            f"{scenario.estimator!r} is the library loop's (./dmr simulate)"
        )
    setup = run_setup(scenario)
    lockstep = bool(fast) and hardware is None
    sim_time = {"use_sim_time": lockstep}
    noise, nominal = scenario.noise, setup.nominal
    leader_topic = hardware.leader_pose_topic if hardware else LEADER_POSE.name
    follower_topic = hardware.follower_pose_topic if hardware else FOLLOWER_POSE.name
    motor = setup.motor
    every = {
        "dmr_sim": {
            "pty_link": port,
            "lockstep": lockstep,
            "control_rate_hz": scenario.rate_hz,
            "end_time": scenario.duration if lockstep else 0.0,
            "initial_pose": list(setup.initial_pose),
            "firmware_elf": str(firmware[0]) if firmware else "",
            "firmware_harness": str(firmware[1]) if firmware else "",
            # in lockstep the kills too: dmr_sim holds each one's period for the launcher (sim_node)
            "faults": faults_to_json(scenario.faults, {**PLANT_FAULTS, **LINK_FAULTS, **(PROCESS_FAULTS if lockstep else {})}),
            "seed": scenario.seed,
            **_model(setup.true),
            **_section("plant", setup.effects.to_dict()),
        },
        "vicon_sim": {
            "rate_hz": scenario.rate_hz,
            "position_noise": noise.position,
            "heading_noise": noise.heading,
            "velocity_noise": noise.velocity,
            "yaw_rate_noise": noise.yaw_rate,
            "seed": setup.mocap_seed,
            "lockstep": lockstep,
            "faults": faults_to_json(scenario.faults, MOCAP_FAULTS),
        },
        "estimator": {
            "rate_hz": scenario.rate_hz,
            "sync_stamps": lockstep,
            "seed": setup.filter_seed,
            # a mocap driver's twist is not the paper's delta_k: on hardware the filter differentiates poses
            "use_twist": hardware is None,
            "leader_pose_topic": leader_topic,
            "follower_pose_topic": follower_topic,
            **_model(nominal),
            **_section("pf", (pf_config(scenario, levers=True) if hardware else setup.pf).__dict__),
        },
        "trajectory_planner": {
            "trajectory": yaml.safe_dump(scenario.trajectory, default_flow_style=True).strip(),
            "duration": scenario.duration,
            "rate_hz": scenario.rate_hz,
            "h1": nominal.h1,
            "h2": nominal.h2,
            "lockstep": lockstep,
        },
        "controller": {
            "controller": scenario.controller,
            "polar_origin": list(setup.trajectory.origin),
            "rate_hz": scenario.rate_hz,
            "sync_stamps": lockstep,
            **_model(nominal),
            **_section("gains", setup.controller().config.to_dict()),
        },
        "xbee_bridge": {
            "port": hardware.port if hardware else port,
            "baud": hardware.baud if hardware else 57600,
            "rate_hz": scenario.rate_hz,
            "motor_gain": motor.motor_gain,
            "motor_damping": motor.motor_damping,
            "wheel_radius": motor.wheel_radius,
            "half_track": motor.half_track,
            "voltage_limit": motor.voltage_limit,
            "keepalive": not lockstep,
            "sync_stamps": lockstep,
        },
        "recorder": {"output": bag or "/dev/null"},
        "viewer": {
            "host": view.host if view else "",
            "port": view.port if view else 0,
            "polar_origin": list(setup.trajectory.origin),
            "sync_stamps": lockstep,
            **_model(nominal),
        },
    }
    running = nodes_for(hardware is not None, record=bag is not None, view=view is not None)
    return {n.name: {**sim_time, **every[n.name]} for n in running}
