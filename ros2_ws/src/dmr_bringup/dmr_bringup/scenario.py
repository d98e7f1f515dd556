"""Scenario files: one YAML mapping describes a run. Unknown keys and bad values are errors that
name the key.

```yaml
name: trial1_sinusoid
trajectory: {type: sinusoid, speed: 0.15, amplitude: 0.3, frequency: 0.05, polar_origin: [-2.0, 0.0]}
case: measurement_noise        # nominal | measurement_noise | unmodeled_dynamics | parametric_uncertainty
controller: robust             # robust | smc | paper | paper_smc | pid | pd | lyapunov
controller_params: {}          # overrides of the controller's config fields
estimator: particle_filter     # particle_filter | measured | ideal
estimator_params: {}           # overrides of the particle filter's config (PFConfig fields), and
                               # levers: true|false, MODEL_MISMATCH_LEVERS beneath them (default:
                               # false in simulation, true on hardware)
duration: 60.0                 # s
seed: 1
rate_hz: 10.0                  # control and link rate
transient: 10.0                # s excluded from the steady-state metrics
noise: {position: 0.001, heading: 0.005, velocity: 0.1, yaw_rate: 0.3}
initial_offset: {x: -0.05, y: 0.05, theta: 0.1}
plant: {m1: 0.8, coulomb_friction: 0.004, actuation_delay: 0.05}   # the true robot, over the case;
                               # or one of ROBOTS by name: plant: realistic
faults:                        # what goes wrong, when (s), where it happens (dmr_dynamics.faults)
  - {type: outlier, at: 20.0, body: leader, offset: 0.3, flip_heading: true}   # mocap: a marker swap
  - {type: occlusion, at: 30.0, duration: 0.5, body: follower}
  - {type: packet_loss, at: 40.0, duration: 5.0, probability: 0.3}          # radio link (graph only)
  - {type: kill, at: 50.0, node: estimator}                                  # process (graph only)
```

Fault types by layer: mocap (occlusion, outlier, freeze, latency, rate_drop), robot (wheel_slip,
stall, battery_sag, push), link (packet_loss, corruption, link_latency, unplug), process (kill).
The library loop (closed_loop.simulate) runs mocap and robot faults; link and process faults
happen between processes, so only the graph (`./dmr launch sim`) has them.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

import yaml

from dmr_controller import make_controller
from dmr_controller.trajectory import Trajectory, make_trajectory
from dmr_dynamics.faults import Fault, parse_fault, parse_faults
from dmr_dynamics.mocap import MOCAP_FAULTS, MocapNoise
from dmr_dynamics.model import CASES, DMRModel, DMRParams, case_params, check_fields
from dmr_dynamics.plant import PLANT_FAULTS, PlantEffects
from dmr_estimator.particle_filter import MODEL_MISMATCH_LEVERS, PFConfig
from dmr_xbee_bridge.motor import MotorMap
from dmr_xbee_bridge.robot_emulator import LINK_FAULTS

from .graph import BY_NAME

SCENARIO_DIR = Path(__file__).resolve().parent / "scenarios"
ESTIMATORS = ("particle_filter", "measured", "ideal")

# Pose noise of each case (std): the paper adds 0.4 (read: cm, NOTES.md) on x1, y1 and 0.05 rad on
# th1 for the measurement-noise trials; elsewhere the mocap's own ~1 mm / 0.005 rad.
MOCAP_OWN_NOISE = (0.001, 0.005)  # m, rad: what a Vicon system adds by itself
CASE_POSE_NOISE = {
    "nominal": (0.0, 0.0),
    "measurement_noise": (0.004, 0.05),
    "unmodeled_dynamics": MOCAP_OWN_NOISE,
    "parametric_uncertainty": MOCAP_OWN_NOISE,
}
PAPER_VELOCITY_NOISE = (0.1, 0.3)  # m/s on v1, rad/s on w1 (Section V-A)
# the shipped scenarios that stand for the paper's three trials
PAPER_TRIALS = ("trial1_sinusoid", "trial2_lane_change", "trial3_waypoints")
# `plant:` of a robot unlike its model, as real robots are (the tuner's and the tests' second plant)
REALISTIC_ROBOT = {"coulomb_friction": 0.006, "motor_deadband": 0.5, "actuation_delay": 0.05, "m2": 0.8}
HARDER_ROBOT = {**REALISTIC_ROBOT, "motor_gain_spread": 0.1, "tau_d": 0.002}  # and motors 10 % apart, a disturbance torque
# the realistic robot as the real-time graph drives it: its command takes effect 20-30 ms (the
# graph's pose-to-frame latency) after the library loop's would, on top of the robot's own 50 ms
LINKED_ROBOT = {**REALISTIC_ROBOT, "actuation_delay": 0.075}
ROBOTS = {
    "idealised": {},
    "realistic": REALISTIC_ROBOT,
    "harder": HARDER_ROBOT,
    "realistic+link": LINKED_ROBOT,
}  # plants the estimator is measured on; a scenario's `plant:` may name one
LEVERS_KEY = "levers"  # estimator_params.levers: MODEL_MISMATCH_LEVERS on or off (pf_config)


@dataclass(frozen=True)
class Kill(Fault):
    """A node's process is killed (SIGKILL) at `at`; the launcher respawns it if it is marked so."""

    node: str = ""
    TYPE = "kill"

    def __post_init__(self):
        super().__post_init__()
        self._choice("node", tuple(BY_NAME))


PROCESS_FAULTS = {"kill": Kill}
FAULT_TYPES = {**MOCAP_FAULTS, **PLANT_FAULTS, **LINK_FAULTS, **PROCESS_FAULTS}
GRAPH_ONLY_FAULTS = {**LINK_FAULTS, **PROCESS_FAULTS}


@dataclass(frozen=True)
class Offset:
    x: float = 0.0
    y: float = 0.0
    theta: float = 0.0


@dataclass(frozen=True)
class Scenario:
    name: str
    trajectory: dict
    case: str = "measurement_noise"
    controller: str = "robust"
    controller_params: dict = field(default_factory=dict)
    estimator: str = "particle_filter"
    estimator_params: dict = field(default_factory=dict)
    duration: float = 60.0
    seed: int = 0
    rate_hz: float = 10.0
    transient: float = 10.0
    noise: MocapNoise = field(default_factory=MocapNoise)
    initial_offset: Offset = field(default_factory=Offset)
    plant: dict = field(default_factory=dict)
    faults: tuple = ()  # fault mappings, validated and with their defaults filled in

    # ------------------------------------------------------------------ derived
    def faults_of(self, types: dict) -> tuple:
        """The scenario's faults of one layer (its `*_FAULTS` table), as Fault objects."""
        return parse_faults(self.faults, types)

    def params(self) -> tuple[DMRParams, DMRParams]:
        """(true plant parameters, nominal model parameters)."""
        true, nominal = case_params(self.case)
        fields_of_params = {f.name for f in fields(DMRParams)}
        overrides = {k: v for k, v in self.plant.items() if k in fields_of_params}
        return (true.with_(**overrides) if overrides else true), nominal

    def effects(self) -> PlantEffects:
        fields_of_params = {f.name for f in fields(DMRParams)}
        return PlantEffects.from_dict({k: v for k, v in self.plant.items() if k not in fields_of_params})

    def to_dict(self) -> dict:
        """The scenario as the mapping parse_scenario reads (plain data: YAML, JSON, a worker)."""
        return asdict(self)

    def with_(self, **changes) -> Scenario:
        data = {f.name: getattr(self, f.name) for f in fields(self)}
        data.update(changes)
        return Scenario(**data)


def _number(key, value, positive=False, integer=False, non_negative=False):
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ValueError(f"scenario key '{key}' must be a finite number, got {value!r}")
    if integer and int(value) != value:
        raise ValueError(f"scenario key '{key}' must be an integer, got {value!r}")
    if positive and value <= 0:
        raise ValueError(f"scenario key '{key}' must be > 0, got {value!r}")
    if non_negative and value < 0:
        raise ValueError(f"scenario key '{key}' must be >= 0, got {value!r}")
    return int(value) if integer else float(value)


def _sub(cls, key, values):
    if values is None:
        return cls()
    if not isinstance(values, dict):
        raise ValueError(f"scenario key '{key}' must be a mapping, got {values!r}")
    check_fields(cls, values, f"unknown key(s) in '{key}'")
    out = {}
    for k, v in values.items():
        out[k] = _number(f"{key}.{k}", v)
        if key == "noise" and out[k] < 0:
            raise ValueError(f"scenario key '{key}.{k}' must be >= 0, got {v!r}")
    return cls(**out)


def _check_finite(value, key: str):
    """Every number anywhere in the scenario is finite (YAML's .nan and .inf are numbers too):
    the error names the key as the user wrote it, before any model sees the value."""
    if isinstance(value, dict):
        for k, v in value.items():
            _check_finite(v, f"{key}.{k}" if key else str(k))
    elif isinstance(value, (list, tuple)):
        for i, v in enumerate(value):
            _check_finite(v, f"{key}[{i}]")
    elif isinstance(value, float) and not math.isfinite(value):
        raise ValueError(f"scenario key '{key}' must be finite, got {value}")


def parse_scenario(data: dict, name: str = "scenario") -> Scenario:
    """Validate a scenario mapping and fill in the case defaults."""
    if not isinstance(data, dict):
        raise ValueError(f"a scenario must be a YAML mapping, got {'an empty file' if data is None else type(data).__name__}")
    check_fields(Scenario, data, "unknown scenario key(s)")
    _check_finite(data, "")
    if "trajectory" not in data or not isinstance(data["trajectory"], dict):
        raise ValueError("scenario key 'trajectory' is required and must be a mapping with a 'type'")
    case = data.get("case", "measurement_noise")
    if case not in CASES:
        raise ValueError(f"scenario key 'case' must be one of {', '.join(CASES)}, got {case!r}")
    estimator = data.get("estimator", "particle_filter")
    if estimator not in ESTIMATORS:
        raise ValueError(f"scenario key 'estimator' must be one of {', '.join(ESTIMATORS)}, got {estimator!r}")
    pos, head = CASE_POSE_NOISE[case]
    vel = (0.0, 0.0) if case == "nominal" else PAPER_VELOCITY_NOISE
    noise_defaults = {"position": pos, "heading": head, "velocity": vel[0], "yaw_rate": vel[1]}
    noise = _sub(MocapNoise, "noise", {**noise_defaults, **(data.get("noise") or {})})
    plant = data.get("plant") or {}
    if isinstance(plant, str):
        if plant not in ROBOTS:
            raise ValueError(f"scenario key 'plant' must be a mapping or one of {', '.join(ROBOTS)}, got {plant!r}")
        plant = ROBOTS[plant]
    for key, value in (
        ("controller_params", data.get("controller_params")),
        ("estimator_params", data.get("estimator_params")),
        ("plant", plant),
    ):
        if not isinstance(value or {}, dict):
            raise ValueError(f"scenario key '{key}' must be a mapping")
    faults = data.get("faults") or []
    if not isinstance(faults, (list, tuple)):  # a list in YAML, a tuple in Scenario.to_dict()
        raise ValueError("scenario key 'faults' must be a list of mappings, each with a 'type'")
    checked = []
    for i, spec in enumerate(faults):
        try:
            checked.append(parse_fault(spec, FAULT_TYPES).to_dict())
        except (TypeError, ValueError) as exc:
            raise ValueError(f"scenario key 'faults[{i}]': {exc}") from exc
    scenario = Scenario(
        name=str(data.get("name", name)),
        trajectory=dict(data["trajectory"]),
        case=case,
        controller=str(data.get("controller", "robust")),
        controller_params=dict(data.get("controller_params") or {}),
        estimator=estimator,
        estimator_params=dict(data.get("estimator_params") or {}),
        duration=_number("duration", data.get("duration", 60.0), positive=True),
        seed=_number("seed", data.get("seed", 0), integer=True),
        rate_hz=_number("rate_hz", data.get("rate_hz", 10.0), positive=True),
        transient=_number("transient", data.get("transient", 10.0), non_negative=True),
        noise=noise,
        initial_offset=_sub(Offset, "initial_offset", data.get("initial_offset")),
        plant=dict(plant),
        faults=tuple(checked),
    )
    try:
        scenario.params()
        scenario.effects()
    except (TypeError, ValueError) as exc:
        raise ValueError(f"scenario key 'plant': {exc}") from exc
    own = dict(scenario.estimator_params)
    if not isinstance(own.pop(LEVERS_KEY, False), bool):
        raise ValueError(
            f"scenario key 'estimator_params.{LEVERS_KEY}' must be true or false, got {scenario.estimator_params[LEVERS_KEY]!r}"
        )
    check_fields(PFConfig, own, "unknown key(s) in 'estimator_params'")
    return scenario


def load_scenario(name_or_path: str) -> Scenario:
    """A shipped scenario by name (dmr_bringup/scenarios/NAME.yaml) or a YAML file."""
    data, path = scenario_data(name_or_path)
    try:
        return parse_scenario(data, name=path.stem)
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from exc


def scenario_data(name_or_path: str) -> tuple[object, Path]:
    """The mapping a scenario file holds, as written (its case's defaults not filled in), and the
    file's path."""
    path = Path(name_or_path)
    if not path.suffix and not path.exists():
        path = SCENARIO_DIR / f"{name_or_path}.yaml"
    if not path.is_file():
        shipped = ", ".join(sorted(p.stem for p in SCENARIO_DIR.glob("*.yaml")))
        raise FileNotFoundError(f"no scenario {name_or_path!r}; shipped: {shipped}")
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except UnicodeDecodeError as exc:
        raise ValueError(f"{path}: not a UTF-8 text file (byte {exc.start}): a scenario is a YAML file") from exc
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        raise ValueError(f"{path}: not valid YAML{where}: {getattr(exc, 'problem', None) or exc}") from exc
    return data, path


@dataclass(frozen=True)
class RunSetup:
    """What a run of a scenario starts from: the one path from a Scenario to a run, used by the
    library loop (closed_loop.simulate) and by the graph's node parameters (launcher), so that the
    two start the same robots from the same state with the same seeds."""

    scenario: Scenario
    true: DMRParams  # the robot
    nominal: DMRParams  # the model the estimator and controller use
    effects: PlantEffects
    trajectory: Trajectory  # plan checked against the assumptions
    initial_pose: tuple  # (x1, y1, th1, th2) of the true robots at t = 0: reference + initial_offset
    mocap_seed: int
    filter_seed: int  # its own stream, so that the filter's draws never shift the mocap's
    pf: PFConfig
    motor: MotorMap  # torque to voltage on the nominal motor constants

    @property
    def q0(self) -> tuple:
        return DMRModel(self.true).q_from_leader_pose(*self.initial_pose)

    def controller(self):
        """A fresh control law of the scenario (its state starts at zero)."""
        return make_controller(self.scenario.controller, DMRModel(self.nominal), self.trajectory.origin, self.scenario.controller_params)


def run_setup(scenario: Scenario) -> RunSetup:
    if scenario.seed < 0:  # numpy's generators take none
        raise ValueError(f"scenario key 'seed' must be >= 0, got {scenario.seed}")
    if round(scenario.duration * scenario.rate_hz) < 1:  # the library loop's count of periods
        raise ValueError(
            f"scenario key 'duration' ({scenario.duration:g} s) is shorter than one control period "
            f"({1 / scenario.rate_hz:g} s at rate_hz {scenario.rate_hz:g})"
        )
    true, nominal = scenario.params()
    trajectory = make_trajectory(scenario.trajectory, scenario.duration, nominal.h1, nominal.h2)
    trajectory.check_plan()
    ref0, off = trajectory.sample(0.0), scenario.initial_offset
    return RunSetup(
        scenario=scenario,
        true=true,
        nominal=nominal,
        effects=scenario.effects(),
        trajectory=trajectory,
        initial_pose=(ref0.x + off.x, ref0.y + off.y, ref0.th1 + off.theta, ref0.th2 + off.theta),
        mocap_seed=scenario.seed,
        filter_seed=scenario.seed + 1,
        pf=pf_config(scenario),
        motor=MotorMap.from_params(nominal),
    )


def pf_config(scenario: Scenario, levers: bool = False) -> PFConfig:
    """The filter's noise model from the scenario's noise, plus its `estimator_params` overrides;
    with `levers`, MODEL_MISMATCH_LEVERS beneath those overrides (what `./dmr launch hardware`
    runs: a real robot is never its model, and on robots unlike it the paper's filter claims a
    certainty it does not have; the figures: README, "The velocity estimator"). The scenario's
    own `estimator_params.levers`, where it says, wins over `levers`."""
    own = dict(scenario.estimator_params)
    levers = own.pop(LEVERS_KEY, levers)
    n = scenario.noise
    base = {
        "sigma_v": max(n.velocity, 1e-3),
        "sigma_w": max(n.yaw_rate, 1e-3),
        "sigma_position": max(n.position, 5e-4),
        "sigma_heading": max(n.heading, 2e-3),
    }
    return PFConfig(**{**base, **(MODEL_MISMATCH_LEVERS if levers else {}), **own})


def shipped_scenarios() -> list[str]:
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.yaml"))
