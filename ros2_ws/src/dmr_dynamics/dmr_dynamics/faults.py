"""Faults as data: what goes wrong in a lab, when, for how long. No rclpy.

A fault is `{type, at, duration, ...}` (s of the run's clock; `at` >= 0, `duration` >= 0). Each
layer defines the faults that happen in it, as a `Fault` subclass with its own keys, and applies
them where they happen: the mocap (dmr_dynamics.mocap.MOCAP_FAULTS), the robot
(dmr_dynamics.plant.PLANT_FAULTS), the radio link (dmr_xbee_bridge.robot_emulator.LINK_FAULTS),
the processes (dmr_bringup.scenario). `parse_fault` turns one mapping into one of them, refusing
an unknown type or key by name, as a scenario does elsewhere.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, fields

from .model import check_fields


@dataclass(frozen=True)
class Fault:
    at: float  # s: when it starts
    duration: float = 0.0  # s: how long it lasts (0: an instant, or the type's own default)

    TYPE = ""  # the `type:` that names it in a scenario

    def __post_init__(self):
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or f.type not in ("float", "int"):
                continue
            if not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ValueError(f"fault '{self.TYPE}': '{f.name}' must be a finite number, got {value!r}")
            if value < 0:
                raise ValueError(f"fault '{self.TYPE}': '{f.name}' must be >= 0, got {value!r}")

    def active(self, t: float) -> bool:
        return self.at - 1e-9 <= t < self.at + self.duration - 1e-9

    def to_dict(self) -> dict:
        return {"type": self.TYPE, **asdict(self)}

    def _choice(self, name: str, options):
        if getattr(self, name) not in options:
            raise ValueError(f"fault '{self.TYPE}': '{name}' must be one of {', '.join(options)}, got {getattr(self, name)!r}")

    def _at_most(self, name: str, limit: float):
        if getattr(self, name) > limit:
            raise ValueError(f"fault '{self.TYPE}': '{name}' must be <= {limit}, got {getattr(self, name)!r}")


def parse_fault(spec, types: dict) -> Fault:
    """One fault mapping -> its Fault, from `types` (type name -> class)."""
    if not isinstance(spec, dict):
        raise ValueError(f"a fault must be a mapping with a 'type', got {spec!r}")
    kind = spec.get("type")
    if kind not in types:
        raise ValueError(f"unknown fault type {kind!r}; known: {', '.join(sorted(types))}")
    cls = types[kind]
    values = {k: v for k, v in spec.items() if k != "type"}
    check_fields(cls, values, f"unknown key(s) in fault '{kind}'")
    if "at" not in values:
        raise ValueError(f"fault '{kind}' needs 'at' (s)")
    defaults = {f.name: f.default for f in fields(cls) if f.name in values and isinstance(f.default, (int, float))}
    for k, v in values.items():  # integers where a float is wanted are fine; strings where a number is are not
        if k in defaults and not isinstance(defaults[k], bool) and (isinstance(v, bool) or not isinstance(v, (int, float))):
            raise ValueError(f"fault '{kind}': '{k}' must be a number, got {v!r}")
    return cls(**values)


def parse_faults(specs, types: dict) -> tuple:
    """A list of fault mappings -> Faults of the given types (others are some other layer's)."""
    return tuple(parse_fault(s, types) for s in specs or () if isinstance(s, dict) and s.get("type") in types)


def faults_from_json(text: str, types: dict) -> tuple:
    """A node's `faults` parameter (a JSON list of fault mappings, all of `types`) -> Faults."""
    try:
        specs = json.loads(text or "[]")
    except json.JSONDecodeError as exc:
        raise ValueError(f"not a JSON list of faults: {exc}") from exc
    if not isinstance(specs, list):
        raise ValueError(f"must be a JSON list of fault mappings, got {text!r}")
    return tuple(parse_fault(s, types) for s in specs)


def faults_to_json(specs, types: dict) -> str:
    """The mappings among `specs` of the given types, as a node's `faults` parameter."""
    return json.dumps([s for s in specs if s.get("type") in types])
