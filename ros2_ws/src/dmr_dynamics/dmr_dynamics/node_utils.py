"""Small helpers shared by the DMR nodes (rclpy): validated parameters, diagnostics, main().

Every node declares its parameters from a table of `Param`s: a default (which fixes the type),
a description, and a check. A bad value stops start-up with a message naming the parameter.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Callable
from dataclasses import dataclass, fields

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.executors import ExternalShutdownException


class ParameterError(ValueError):
    """A parameter failed validation; the message names it."""


@dataclass(frozen=True)
class Param:
    name: str
    default: object
    description: str
    check: Callable[[object], bool] | None = None
    requirement: str = ""  # what check() demands, for the error message
    # accept any ROS type and convert (e.g. str, so that `-p api_mode:=2`, an INTEGER on the
    # command line, means the same as '2')
    coerce: Callable[[object], object] | None = None


def positive(value) -> bool:
    return isinstance(value, (int, float)) and math.isfinite(value) and value > 0


def non_negative(value) -> bool:
    return isinstance(value, (int, float)) and math.isfinite(value) and value >= 0


def one_of(*choices):
    return lambda value: value in choices


def declare_params(node, params: list[Param]) -> dict:
    """Declare and validate; returns {name: value}. Raises ParameterError naming the parameter."""
    values = {}
    for p in params:
        descriptor = ParameterDescriptor(
            description=f"{p.description}" + (f" ({p.requirement})" if p.requirement else ""), dynamic_typing=p.coerce is not None
        )
        try:
            value = node.declare_parameter(p.name, p.default, descriptor).value
        except Exception as exc:  # rclpy raises InvalidParameterTypeException and friends
            raise ParameterError(f"parameter '{p.name}': {exc}") from exc
        if p.coerce is not None:
            value = p.coerce(value)
        if p.check is not None and not p.check(value):
            raise ParameterError(f"parameter '{p.name}' = {value!r} is invalid: must be {p.requirement or 'valid'}")
        values[p.name] = value
    return values


def diagnostic(node_name: str, message: str, level=DiagnosticStatus.OK, hardware_id: str = "", **values):
    status = DiagnosticStatus(level=level, name=node_name, message=message, hardware_id=hardware_id)
    status.values = [KeyValue(key=k, value=str(v)) for k, v in values.items()]
    return status


def publish_diagnostics(node, publisher, *statuses):
    msg = DiagnosticArray()
    msg.header.stamp = node.get_clock().now().to_msg()
    msg.status = list(statuses)
    publisher.publish(msg)


def run_node(node_class, args=None, on_exit: Callable | None = None) -> int:
    """rclpy boilerplate: init, construct, spin until Ctrl-C / SIGTERM, then clean up.

    `on_exit(node)` runs in `finally` (a safe zero command goes there). Parameter errors print
    one clear line and exit with status 2.
    """
    rclpy.init(args=args)
    node = None
    code = 0
    try:
        node = node_class()
        rclpy.spin(node)
    except ParameterError as exc:
        print(f"[{node_class.__name__}] invalid configuration: {exc}", file=sys.stderr, flush=True)
        code = 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            if on_exit is not None:
                on_exit(node)
            node.destroy_node()
        rclpy.try_shutdown()
    return code


def declare_dataclass(node, prefix: str, instance, skip=()) -> dict:
    """Declare one parameter per field of a config dataclass (`prefix.field`), typed by its
    default; returns the values (tuples for arrays). The dataclass validates them: its errors
    name the field, and become a ParameterError naming the parameter."""
    values = {}
    for f in fields(instance):
        if f.name.startswith("_") or f.name in skip:
            continue
        default = getattr(instance, f.name)
        if isinstance(default, tuple):
            default = [float(v) for v in default]
        elif isinstance(default, float) and math.isinf(default):
            default = 1e300  # ROS parameters cannot hold inf; the dataclass treats 1e300 as no limit
        name = f"{prefix}.{f.name}"
        try:
            value = node.declare_parameter(name, default, ParameterDescriptor(description=f"{prefix} field {f.name}")).value
        except Exception as exc:
            raise ParameterError(f"parameter '{name}': {exc}") from exc
        values[f.name] = tuple(value) if isinstance(value, (list, tuple)) else value
    return values


def build_dataclass(cls, prefix: str, values: dict):
    try:
        return cls(**values)
    except (TypeError, ValueError) as exc:
        raise ParameterError(f"parameters '{prefix}.*': {exc}") from exc


def yaw_to_quaternion(yaw: float):
    """(x, y, z, w) of a rotation by yaw about z (REP-103)."""
    return 0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)


def quaternion_to_yaw(q) -> float:
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def stamp_seconds(stamp) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


def seconds_to_stamp(t: float):
    from builtin_interfaces.msg import Time

    sec, nanosec = divmod(int(round(t * 1e9)), 1_000_000_000)
    return Time(sec=sec, nanosec=nanosec)
