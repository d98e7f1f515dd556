"""The base of every DMR node: a table of declared, described, validated parameters, dataclass
sections, 1 Hz diagnostics with a values hook, a steady clock, and a main() that shuts down
cleanly on Ctrl-C / SIGTERM with the node's safe stop in `finally`.

    class Estimator(DMRNode):
        PARAMS = [Param("rate_hz", 10.0, "filter steps per second", positive, "> 0"), ...]

        def __init__(self):
            super().__init__("estimator")       # declares PARAMS into self.cfg
            ...

        def diagnostics(self):                  # published at 1 Hz
            return status("estimator: particle filter", "estimating", OK, steps=self.steps)

    main = Estimator.main

A bad value stops start-up with a message naming the parameter (exit status 2).
"""

from __future__ import annotations

import math
import os
import signal
import sys
from collections.abc import Callable
from dataclasses import dataclass, fields

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.clock import Clock, ClockType
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from rclpy.signals import SignalHandlerOptions
from rosgraph_msgs.msg import Clock as ClockMsg

from . import cdr, handshake
from .topics import CLOCK, DIAGNOSTICS, READY, Topic

OK, WARN, ERROR = DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR
# ROS parameters cannot hold inf: a parameter of this value or more means "no limit"
INFINITY = 1e300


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


def to_parameter(value):
    """A Python value as a ROS parameter can hold it: tuples as float lists, inf as INFINITY."""
    if isinstance(value, tuple):
        return [float(v) for v in value]
    if isinstance(value, float) and math.isinf(value):
        return math.copysign(INFINITY, value)
    return value


def from_parameter(value):
    if isinstance(value, (list, tuple)):
        return tuple(value)
    if isinstance(value, float) and abs(value) >= INFINITY:
        return math.copysign(math.inf, value)
    return value


REPORT_FAST, REPORT_SLOW = 0.05, 1.0  # s between checks of the matched counts (the start handshake)
NO_PUBLISHER_EVENTS = PublisherEventCallbacks(use_default_callbacks=False)
NO_SUBSCRIPTION_EVENTS = SubscriptionEventCallbacks(use_default_callbacks=False)


class DMRNode(Node):
    """rclpy Node with the DMR conventions; subclasses set PARAMS and override diagnostics()."""

    PARAMS: list[Param] = []

    def __init__(self, name: str, **kwargs):
        super().__init__(name, **kwargs)
        self.cfg = declare_params(self, self.PARAMS)
        self.steady_clock = Clock(clock_type=ClockType.STEADY_TIME)
        self._polled: list[PolledInputs] = []
        self._diagnostics_pub = self.publisher(DIAGNOSTICS)
        self.create_timer(1.0, self._publish_diagnostics)
        # the start handshake: matched counts on /dmr/ready when they change (on the steady clock:
        # a sim-time node reports before there is a /clock)
        self._ready_pub = self.publisher(READY)
        self._reported, self._unchanged = None, 0
        self._report_timer = self.create_timer(REPORT_FAST, self._report_matching, clock=self.steady_clock)

    # ------------------------------------------------------------------ parameters
    def declare_section(self, prefix: str, cls, defaults=None, skip=()):
        """One parameter per field of the config dataclass `cls` (`prefix.field`), typed by the
        default; returns the dataclass built from them. Its own errors name the field and become a
        ParameterError naming the parameters."""
        defaults = defaults if defaults is not None else cls()
        values = {}
        for f in fields(defaults):
            if f.name.startswith("_") or f.name in skip:
                continue
            name = f"{prefix}.{f.name}"
            try:
                value = self.declare_parameter(
                    name, to_parameter(getattr(defaults, f.name)), ParameterDescriptor(description=f"{prefix} field {f.name}")
                )
            except Exception as exc:
                raise ParameterError(f"parameter '{name}': {exc}") from exc
            values[f.name] = from_parameter(value.value)
        try:
            return cls(**values)
        except (TypeError, ValueError) as exc:
            raise ParameterError(f"parameters '{prefix}.*': {exc}") from exc

    # ------------------------------------------------------------------ topics and time
    # No QoS event handlers (rclpy adds two per publisher and subscription, and the executor walks
    # them on every wake: without them a lockstep period took 15 % less here). A QoS mismatch shows
    # as a topic the start handshake names as unmatched instead.
    def publisher(self, topic: Topic, as_cdr: bool = False):
        """The publisher of `topic`; `as_cdr`: one that publishes dmr_common.cdr's named tuples
        (their CDR bytes, no rclpy message made)."""
        publisher = self.create_publisher(topic.msg_class, topic.name, topic.qos(writer=True), event_callbacks=NO_PUBLISHER_EVENTS)
        return CdrPublisher(publisher, topic.type) if as_cdr else publisher

    def subscribe(self, topic: Topic, callback, name: str | None = None, raw: bool = False, depth: int | None = None, as_cdr: bool = False):
        """Subscribe `topic` (under `name` when remapped by a parameter; `raw`: the CDR bytes;
        `as_cdr`: the message read from them as dmr_common.cdr's named tuples, which have the
        message's fields; bytes that are not one are logged and dropped).
        A node that reads /clock on simulated time sets its clock from that reader (clock_setter)."""
        if as_cdr:
            cdr.message_type(topic.type)  # its reader made now, not on the first message (a period's time)
            act_on = callback

            def callback(data):
                msg = self.decoded(topic, data, name)
                if msg is not None:
                    act_on(msg)

            raw = True
        if topic is CLOCK and self.get_parameter("use_sim_time").value:
            set_clock, act = self.clock_setter(), callback

            def callback(msg):
                set_clock(msg)  # before acting: now() is the new time
                act(msg)

        subscription = self.create_subscription(
            topic.msg_class, name or topic.name, callback, topic.qos(depth), event_callbacks=NO_SUBSCRIPTION_EVENTS, raw=raw
        )
        self._inputs = [*getattr(self, "_inputs", []), subscription]
        return subscription

    def decoded(self, topic: Topic, data: bytes, name: str | None = None):
        """`topic`'s message from its CDR bytes as dmr_common.cdr's named tuples; None, with an
        error logged, when they are not one (a garbled message drives nothing)."""
        try:
            return cdr.deserialize(data, topic.type)
        except ValueError as exc:
            self.get_logger().error(f"{name or topic.name}: dropped, {exc}", throttle_duration_sec=2.0)
            return None

    def clock_setter(self) -> Callable:
        """What sets this node's simulated clock from a rosgraph_msgs Clock or its CDR bytes, in
        place of rclpy's TimeSource, whose own /clock reader this removes: for a node that reads
        /clock itself (subscribe(CLOCK), the recorder's batches). Why: every reader is a delivery
        that dmr_sim makes at the start of each lockstep period (a publish took 25-55 us more a
        reader here over UDP), and a node with two readers had its clock and its callback from
        two of them, in either order. Call it from the executor's thread, as rclpy's reader
        does: dmr_sim once set its clock so from its link thread, and a CI run then had a
        corrupted message in a composed run's bag and a run that diverged (reverted)."""
        source = self._time_source  # rclpy's; no public way to share its reader
        if source._clock_sub is not None:
            self.destroy_subscription(source._clock_sub)
            source._clock_sub = None

        def set_clock(msg):
            source.clock_callback(deserialize_message(msg, ClockMsg) if isinstance(msg, bytes) else msg)

        return set_clock

    def inputs_matched(self) -> bool:
        """Every subscription has a publisher matched (once true, it stays true). A node that
        acts on several inputs waits for this: after a respawn its subscriptions match one by one,
        and a step with one input not yet heard would act on a guess (0 V applied, say)."""
        if not getattr(self, "_matched", False):
            self._matched = not self.unmatched_inputs()
        return self._matched

    def polled_inputs(self) -> list:
        """Subscriptions this node takes from itself, outside the executor (its PolledInputs):
        reported in the start handshake as its own."""
        return [subscription for polled in self._polled for _, subscription in polled.subscriptions]

    def unmatched_inputs(self) -> list[str]:
        return [s.topic_name for s in getattr(self, "_inputs", []) if s.get_publisher_count() == 0]

    def _report_matching(self):
        """Check at REPORT_FAST while the counts change, at REPORT_SLOW once they have held for a
        second (every wake of a node costs the loop time: this one is not on its path)."""
        matched = handshake.counts(self.publishers, [*self.subscriptions, *self.polled_inputs()])
        if matched != self._reported:
            self._reported, self._unchanged = matched, 0
            self._ready_pub.publish(handshake.report(self.get_name(), matched))
            self._report_timer.timer_period_ns = int(REPORT_FAST * 1e9)
        else:
            self._unchanged += 1
            if self._unchanged * REPORT_FAST >= 1.0:
                self._report_timer.timer_period_ns = int(REPORT_SLOW * 1e9)

    def now(self) -> float:
        """The node clock in seconds (simulated time when use_sim_time is on)."""
        return self.get_clock().now().nanoseconds * 1e-9

    # ------------------------------------------------------------------ diagnostics
    def diagnostics(self) -> DiagnosticStatus:
        """This node's health for /diagnostics, published at 1 Hz (build it with status())."""
        return status(self.get_name(), "running")

    def _publish_diagnostics(self):
        msg = DiagnosticArray(status=[self.diagnostics()])
        msg.header.stamp = self.get_clock().now().to_msg()
        self._diagnostics_pub.publish(msg)

    # ------------------------------------------------------------------ life cycle
    def on_shutdown(self):
        """Runs in main()'s finally, before the node is destroyed: the safe stop goes here."""

    @classmethod
    def main(cls, args=None) -> int:
        """rclpy boilerplate: init, construct, spin until Ctrl-C / SIGTERM, then on_shutdown()."""
        return spin_nodes([cls], args)


class CdrPublisher:
    """An rclpy publisher of dmr_common.cdr's named tuples: writes their CDR, publishes the bytes."""

    def __init__(self, publisher, type_name: str):
        self.publisher, self.type_name = publisher, type_name
        cdr.message_type(type_name)  # its writer made now, not on the first publish

    def publish(self, msg):
        self.publisher.publish(cdr.serialize(msg, self.type_name))


class PolledInputs:
    """Raw subscriptions on a node of their own (`OWNER_inputs`) that no executor spins, taken in
    batches by take(): a burst of messages costs the owner one wake, not one each (a wake of a
    process costs here about 0.3 ms of CPU whatever its callback does). The owner reports them
    in the start handshake as its own (DMRNode.polled_inputs)."""

    def __init__(self, owner: DMRNode):
        self.node = rclpy.create_node(f"{owner.get_name()}_inputs", context=owner.context, use_global_arguments=False)
        self.subscriptions: list[tuple[Topic, object]] = []
        owner._polled.append(self)

    def add(self, topic: Topic, depth: int):
        subscription = self.node.create_subscription(
            topic.msg_class, topic.name, _never_called, topic.qos(depth), raw=True, event_callbacks=NO_SUBSCRIPTION_EVENTS
        )
        self.subscriptions.append((topic, subscription))

    def take(self) -> list[tuple[dict, Topic, bytes]]:
        """What came in since the last take: (message info, topic, CDR bytes), topic by topic."""
        batch = []
        for topic, subscription in self.subscriptions:
            # rclpy's own way to take a message (Executor._take_subscription, wait_for_message)
            while (taken := subscription.handle.take_message(subscription.msg_type, True)) is not None:
                batch.append((taken[1], topic, taken[0]))
        return batch

    def destroy(self):
        self.node.destroy_node()


def _never_called(_data):
    """A polled subscription's callback: nobody spins its node."""


EXECUTORS = ("events", "single")


def make_executor():
    """rclpy's EventsExecutor (experimental in Jazzy; its event queue is C++): a lockstep run here
    took about half the wall time of one on the SingleThreadedExecutor, which builds its wait set anew
    from every entity of its nodes on each wake, about a millisecond each time. It has no guard
    conditions (no node here uses one). DMR_EXECUTOR=single: rclpy's default executor instead."""
    choice = os.environ.get("DMR_EXECUTOR", "events")
    if choice not in EXECUTORS:
        raise SystemExit(f"DMR_EXECUTOR={choice!r}: one of {', '.join(EXECUTORS)}")
    return EventsExecutor() if choice == "events" else SingleThreadedExecutor()


def spin_nodes(classes, args=None) -> int:
    """Construct the nodes `classes` in order and spin them on one executor until Ctrl-C /
    SIGTERM; then each one's on_shutdown() in reverse order (the last started stops first, as the
    launcher stops processes). One class: a node's own process; several: a composed process
    (dmr_bringup.compose). Exit status 2, naming the node, when its parameters are invalid.

    Ctrl-C (SIGINT, as the launcher stops a node) and SIGTERM stop the spin between two callbacks,
    with the context still up: the callback running when the signal came finishes, its publishes
    included, and on_shutdown() can still publish. rclpy's own handlers raised a KeyboardInterrupt
    wherever Python was, and shut the context down at once: inside the recorder's poll that
    dropped the batch in hand (the run's last messages missing from the bag), and the bridge's
    voltage for a frame it had just written failed to publish. The signal cuts the executor's 1 s
    wait short: an idle node exits 0.16-0.25 s after it, on either executor."""
    stop = []
    previous = {s: signal.signal(s, lambda *_: stop.append(True)) for s in (signal.SIGINT, signal.SIGTERM)}
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    executor = make_executor()
    nodes = []
    code = 0
    cls = None
    try:
        for cls in classes:
            nodes.append(cls())
            executor.add_node(nodes[-1])
        while rclpy.ok() and not stop:  # not executor.spin(): the EventsExecutor's never runs a callback in this rclpy
            executor.spin_once(timeout_sec=1.0)
    except ParameterError as exc:
        print(f"[{cls.__name__}] invalid configuration: {exc}", file=sys.stderr, flush=True)
        code = 2
    except ExternalShutdownException:
        pass
    finally:
        for node in reversed(nodes):
            node.on_shutdown()
            node.destroy_node()
        executor.shutdown(timeout_sec=0.0)
        rclpy.try_shutdown()
        for number, handler in previous.items():
            signal.signal(number, handler)
    return code


def status(name: str, message: str, level=OK, hardware_id: str = "", **values) -> DiagnosticStatus:
    out = DiagnosticStatus(level=level, name=name, message=message, hardware_id=hardware_id)
    out.values = [KeyValue(key=k, value=str(v)) for k, v in values.items()]
    return out
