"""`viewer`: the running graph, live in Foxglove, and its scene for RViz and bags.

A Foxglove WebSocket server (foxglove-sdk) on `host`:`port` (127.0.0.1 by default: only this
machine; 0.0.0.0 opens it to the lab network, to anyone who can reach the port, unauthenticated)
re-serves every graph topic as it is on DDS: message encoding `cdr`, schema encoding `ros2msg`
with the full schema text the recorder writes, the subscription's raw bytes, never re-encoded, so
Foxglove decodes them exactly as from a bag. Every topic is advertised; the node subscribes on DDS
to what the scene needs (SCENE_INPUTS) and to the rest only while a client subscribes to it
(as foxglove_bridge does: no client, no cost). A slow or stalled client loses its oldest messages
beyond `client_backlog` (the SDK drops for that client); logging never blocks the graph.

The scene's periodic inputs are taken in batches, every `poll_period` of wall time, from
subscriptions outside the executor (on a node of their own, `viewer_inputs`, that nobody spins;
the viewer reports them in the start handshake as its own), not one wake per
message: a wake of a process costs here about 0.3 ms of CPU whatever its callback does (a raw
subscription with an empty callback, 100 Hz, on this host), and the viewer had three per period,
beside the graph's critical path on the same two cores. The view lags by up to `poll_period`.

The robots are drawn where the controller sees them: the estimator's /dmr/tracked_poses (both
poses in one message, each as measured where the innovation gate accepted it, else predicted),
one DDS reader where the two mocap poses took two. Per tracked pose (with the reference of its
stamp under `sync_stamps`; in real time the newest one, carried to the pose's stamp as the
controller does) it draws dmr_bringup.scene and publishes it twice: on DDS as /dmr/markers (MarkerArray, frame
`world`; every `markers_period` of stamp time, 5 Hz by default) with /dmr/tracking_error (every
pose), and /dmr/path (the plan, once, transient-local), so that the recorder keeps them; on the
WebSocket as /dmr/scene (foxglove.SceneUpdate, every pose) and /tf (foxglove.FrameTransforms:
world -> leader, world -> follower, leader -> hitch).
"""

from __future__ import annotations

import functools
import itertools
import queue
import struct
from collections import Counter

import foxglove
from dmr_common import cdr
from dmr_common.conversions import pose_tuple, seconds_to_stamp, stamp_seconds, yaw_to_quaternion
from dmr_common.node import NO_SUBSCRIPTION_EVENTS, OK, DMRNode, Param, ParameterError, PolledInputs, non_negative, positive, status
from dmr_common.rate import RateSchedule
from dmr_common.stamp_sync import StampSync
from dmr_common.topics import (
    MARKERS,
    PATH,
    REFERENCE,
    TOPICS,
    TRACKED_POSES,
    TRACKING_ERROR,
    TRAJECTORY,
    WORLD_FRAME,
    WRITER_HISTORY,
)
from foxglove import messages as fg
from geometry_msgs.msg import Point, PoseStamped
from nav_msgs.msg import Path
from rclpy.serialization import deserialize_message
from visualization_msgs.msg import Marker, MarkerArray

from dmr_dynamics.model import DMRParams

from .bag import message_definition
from .graph import BY_NAME
from .scene import Scene

Vector3Stamped, Vector3 = cdr.message_type(TRACKING_ERROR.type), cdr.message_type("geometry_msgs/msg/Vector3")
Header = cdr.message_type("std_msgs/msg/Header")
SCENE_INPUTS = BY_NAME["viewer"].subscribes  # tracked poses, reference, plan
# messages a polled input holds between two batches, as many as a writer keeps (a viewer stalled
# beyond that skips; the graph never waits)
POLLED_DEPTH = WRITER_HISTORY
SCENE_CHANNEL = "/dmr/scene"
TRANSFORMS_CHANNEL = "/tf"
VIEW_REQUEST_POLL = 0.1  # s between looks at what the clients want (their subscribe / unsubscribe)
_DECODED = {TRACKED_POSES.name: "poses", REFERENCE.name: "reference", TRAJECTORY.name: "plan"}
_IDENTITY = fg.Pose(position=fg.Vector3(x=0.0, y=0.0, z=0.0), orientation=fg.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0))
_MARKER_TYPES = {"arrow": Marker.ARROW, "cube": Marker.CUBE, "sphere": Marker.SPHERE, "line": Marker.LINE_STRIP}


class Viewer(DMRNode):
    PARAMS = [
        Param("host", "127.0.0.1", "address the WebSocket server listens on (0.0.0.0: every interface, the lab network)"),
        Param(
            "port", 8765, "WebSocket port (0: a free one; the node prints the address)", lambda v: non_negative(v) and v < 65536, "0..65535"
        ),
        Param(
            "client_backlog", 256, "messages buffered per client: a slower client loses the oldest, the graph never waits", positive, "> 0"
        ),
        Param(
            "markers_period", 0.2, "s of stamp time between two /dmr/markers (RViz, the bag; 0: one per leader pose)", non_negative, ">= 0"
        ),
        Param(
            "poll_period",
            0.05,
            "s of wall time between two batches of the scene's inputs (the view's lag; 0: a wake per message)",
            non_negative,
            ">= 0",
        ),
        Param("trail_length", 100, "positions in each robot's trail", positive, "> 0"),
        Param("polar_origin", [0.0, 0.0], "the trajectory's polar origin (x, y), m", lambda v: len(v) == 2, "two numbers"),
        Param("sync_stamps", False, "pair each tracked pose with the reference of its own stamp (lockstep)"),
        Param("stale_timeout", 0.3, "s: real time, a reference this far from the tracked poses' stamp is left out", positive, "> 0"),
    ]

    def __init__(self):
        super().__init__("viewer")
        cfg = self.cfg
        self.scene = Scene(self.declare_section("model", DMRParams), cfg["polar_origin"], int(cfg["trail_length"]))
        stale = cfg["stale_timeout"]
        self.sync = StampSync("poses", ("reference",), exact=cfg["sync_stamps"], timeouts={"reference": stale})
        self._view_requests = queue.SimpleQueue()  # (topic, +1 | -1) from the server's thread
        self._watchers = Counter()  # topic -> clients subscribed
        self._view_relays = {}  # topic -> the DDS subscription serving the clients (beyond SCENE_INPUTS)
        # a poll, not a guard condition: rclpy's EventsExecutor (dmr_common.node) has none
        self.create_timer(VIEW_REQUEST_POLL, self._update_relays, clock=self.steady_clock)
        try:
            self.server = foxglove.start_server(
                name="dmr",
                host=cfg["host"],
                port=int(cfg["port"]),
                message_backlog_size=int(cfg["client_backlog"]),
                server_listener=_Wanted(self._view_requests),
            )
        except Exception as exc:  # the SDK's own error type; a port in use, an address not ours
            raise ParameterError(f"parameters 'host', 'port': cannot serve ws://{cfg['host']}:{cfg['port']}: {exc}") from exc
        self.address = f"ws://{cfg['host']}:{self.server.port}"
        self.markers_pub = self.publisher(MARKERS)
        self.path_pub = self.publisher(PATH)
        self.error_pub = self.publisher(TRACKING_ERROR, as_cdr=True)
        self.scene_channel = foxglove.channels.SceneUpdateChannel(SCENE_CHANNEL)
        self.transforms_channel = foxglove.channels.FrameTransformsChannel(TRANSFORMS_CHANNEL)
        self.relayed = 0
        period = cfg["markers_period"]
        self._markers = RateSchedule(1.0 / period) if period > 0 else None  # None: every pose
        self.channels = {}
        for topic in TOPICS.values():
            schema = foxglove.Schema(name=topic.type, encoding="ros2msg", data=message_definition(topic.type).encode())
            self.channels[topic.name] = foxglove.Channel(topic.name, schema=schema, message_encoding="cdr")
        self._inputs_polled = PolledInputs(self) if cfg["poll_period"] > 0 else None  # taken by _poll
        for topic in SCENE_INPUTS:
            if self._inputs_polled is not None and topic.periodic:
                self._inputs_polled.add(topic, POLLED_DEPTH)
            else:
                self.subscribe(topic, lambda data, t=topic: self._on(t, data), raw=True, depth=50)
        if self._inputs_polled is not None:
            self.create_timer(cfg["poll_period"], self._poll, clock=self.steady_clock)
        print(f"{BY_NAME['viewer'].ready_line}{self.address}", flush=True)  # the launcher reads the address here
        print(f"viewer: in the Foxglove app: {self.server.app_url()}", flush=True)

    def _update_relays(self):
        """Subscribe on DDS what some client wants, drop what none wants any more (executor thread)."""
        if self._view_requests.empty():
            return
        while not self._view_requests.empty():
            topic, change = self._view_requests.get()
            self._watchers[topic] += change
        for name, n in self._watchers.items():
            if name not in TOPICS or any(t.name == name for t in SCENE_INPUTS):
                continue  # our own channels (/dmr/scene, /tf), or subscribed anyway
            if n > 0 and name not in self._view_relays:
                topic = TOPICS[name]
                self._view_relays[name] = self.create_subscription(
                    topic.msg_class, name, lambda data, t=topic: self._relay(t, data), topic.qos(50), raw=True,
                    event_callbacks=NO_SUBSCRIPTION_EVENTS,
                )  # fmt: skip
            elif n <= 0 and name in self._view_relays:
                self.destroy_subscription(self._view_relays.pop(name))

    def _poll(self):
        """What came in on the polled inputs since the last batch, in the order it was sent."""
        batch = self._inputs_polled.take()
        batch.sort(key=lambda item: item[0]["source_timestamp"])
        for _, topic, data in batch:
            self._on(topic, data)

    def _relay(self, topic, data: bytes):
        channel = self.channels[topic.name]
        if channel.has_sinks():  # a client wants it (the clock read and the log were a tenth of the viewer's time)
            channel.log(data, log_time=self.get_clock().now().nanoseconds)
            self.relayed += 1

    def _on(self, topic, data: bytes):
        self._relay(topic, data)
        role = _DECODED.get(topic.name)
        if role == "plan":
            self._on_plan(deserialize_message(data, topic.msg_class))
        elif role is not None:
            message = self.decoded(topic, data)  # not rclpy's message: a tenth of the viewer's time
            if message is None:
                return
            for step in self.sync.add(role, stamp_seconds(message.header.stamp), message):
                self._draw(step.trigger, step.inputs["reference"])

    def _on_plan(self, plan):
        points = [p.transforms[0].translation for p in plan.points if p.transforms]
        self.scene.set_plan([(q.x, q.y) for q in points])
        path = Path()
        path.header.stamp, path.header.frame_id = plan.header.stamp, WORLD_FRAME
        t0 = stamp_seconds(plan.header.stamp)
        for p in plan.points:
            if not p.transforms:
                continue
            pose = PoseStamped()
            pose.header.frame_id = WORLD_FRAME  # on every pose, as RViz and Foxglove want
            pose.header.stamp = seconds_to_stamp(t0 + p.time_from_start.sec + p.time_from_start.nanosec * 1e-9)
            pose.pose.position.x, pose.pose.position.y = p.transforms[0].translation.x, p.transforms[0].translation.y
            pose.pose.orientation = p.transforms[0].rotation
            path.poses.append(pose)
        self.path_pub.publish(path)

    def _draw(self, tracked, reference):
        if len(tracked.poses) != 2:
            return  # the estimator is not tracking (or rejected its input): nothing new to draw
        self.scene.set_poses(*(pose_tuple(p) for p in tracked.poses))
        stamp = tracked.header.stamp
        if reference is not None and reference.points:
            self.scene.set_reference_point(reference.points[0], stamp_seconds(stamp) - stamp_seconds(reference.header.stamp))
        shapes = None
        # every markers_period of stamp time (the trails carry what lies between; the markers were
        # a quarter of the viewer's cost in the loop)
        if self._markers is None or self._markers.take(stamp_seconds(stamp)):
            shapes = self.scene.shapes()
            self.markers_pub.publish(_marker_array_cdr(shapes, stamp))
        error = self.scene.tracking_error()
        if error is not None:
            self.error_pub.publish(Vector3Stamped(Header(stamp, WORLD_FRAME), Vector3(*error)))
        if not (self.scene_channel.has_sinks() or self.transforms_channel.has_sinks()):
            return  # nobody watches: no Foxglove scene to build
        shapes = shapes or self.scene.shapes()
        now = self.get_clock().now().nanoseconds
        when = fg.Timestamp(stamp.sec, stamp.nanosec)
        self.scene_channel.log(_scene_update(shapes, when), log_time=now)
        transforms = [
            fg.FrameTransform(
                timestamp=when,
                parent_frame_id=parent,
                child_frame_id=child,
                translation=fg.Vector3(x=x, y=y, z=0.0),
                rotation=_quaternion(yaw),
            )
            for parent, child, x, y, yaw in self.scene.frames()
        ]
        self.transforms_channel.log(fg.FrameTransforms(transforms=transforms), log_time=now)

    def diagnostics(self):
        watched = sorted(t for t, n in self._watchers.items() if n > 0)
        return status(
            "viewer: live view", f"serving {self.address}", OK, relayed=self.relayed, address=self.address, watched=" ".join(watched)
        )

    def on_shutdown(self):
        if self._inputs_polled is not None:
            # what came in since the last batch: a lockstep run's last poses come in after it, and
            # their scene and tracking errors were missing from one composed run's bag in four
            self._poll()
            self._inputs_polled.destroy()
        self.server.stop()


# a point of the plan or a trail is drawn in many messages: made once (most of a scene's cost)
@functools.lru_cache(maxsize=8192)
def _point3(x, y, z) -> fg.Point3:
    return fg.Point3(x=float(x), y=float(y), z=float(z))


class _Wanted(foxglove.websocket.ServerListener):
    """The server's subscribe / unsubscribe events, handed to the executor's thread."""

    def __init__(self, wanted: queue.SimpleQueue):
        self.wanted = wanted

    def on_subscribe(self, client, channel):
        self.wanted.put((channel.topic, 1))

    def on_unsubscribe(self, client, channel):
        self.wanted.put((channel.topic, -1))


def _quaternion(yaw):
    x, y, z, w = yaw_to_quaternion(yaw)
    return fg.Quaternion(x=x, y=y, z=z, w=w)


def _numbered(shapes) -> list:
    """(marker id, shape) of the shapes in a period's markers, numbered within each namespace; not
    the plan: /dmr/path draws it (latched, once)."""
    ids = Counter()
    out = []
    for s in shapes:
        if s.ns != "plan":
            out.append((ids[s.ns], s))
            ids[s.ns] += 1
    return out


def _marker_array(shapes, stamp) -> MarkerArray:
    """The shapes but the plan as markers in `world`, after a DELETEALL (a shape that is gone
    leaves no ghost). The reference for _marker_array_cdr, which the viewer publishes."""
    clear = Marker(action=Marker.DELETEALL)
    clear.header.frame_id = WORLD_FRAME
    out = MarkerArray(markers=[clear])
    for marker_id, s in _numbered(shapes):
        m = Marker(ns=s.ns, id=marker_id, action=Marker.ADD, type=_MARKER_TYPES[s.kind])
        m.header.frame_id, m.header.stamp = WORLD_FRAME, stamp
        m.pose.position.x, m.pose.position.y, m.pose.position.z = float(s.x), float(s.y), float(s.z)
        o = m.pose.orientation
        o.x, o.y, o.z, o.w = yaw_to_quaternion(s.yaw)
        m.scale.x, m.scale.y, m.scale.z = (float(v) for v in s.size)
        m.color.r, m.color.g, m.color.b, m.color.a = (float(v) for v in s.color)
        m.points = [Point(x=float(x), y=float(y), z=float(s.z)) for x, y in s.points]
        out.markers.append(m)
    return out


def _marker_tail() -> bytes:
    """A Marker's CDR after its points, all empty: the same bytes from any 4-aligned offset (its
    fields align to 4 at most), written once (12 small writes per marker were a third of
    _marker_array_cdr's time)."""
    out = bytearray()

    def align(n):
        out.extend(b"\x00" * (-len(out) % n))

    def string(text):
        align(4)
        out.extend(struct.pack("<I", len(text) + 1) + text.encode() + b"\x00")

    out.extend(struct.pack("<I", 0))  # colors
    string("")  # texture_resource
    align(4)
    out.extend(struct.pack("<iI", 0, 0))  # texture: header stamp
    string("")  # texture frame_id
    string("")  # texture format
    align(4)
    out.extend(struct.pack("<II", 0, 0))  # texture data, uv_coordinates
    string("")  # text
    string("")  # mesh_resource
    string("")  # mesh_file filename
    align(4)
    out.extend(struct.pack("<I?", 0, False))  # mesh_file data, mesh_use_embedded_materials
    return bytes(out)


_MARKER_TAIL = _marker_tail()


def _marker_array_cdr(shapes, stamp) -> bytes:
    """_marker_array(shapes, stamp) as its CDR bytes (what rclpy would publish), written with
    struct: rclpy's conversion of the Python message (a Point object per trail position) took
    2.5 ms per period here, most of the viewer's cost in a --fast run. The tests read it back
    with rclpy beside rclpy's own serialization (not byte for byte: rclpy leaves the alignment
    padding unset; ours is zeros)."""
    out = bytearray(b"\x00\x01\x00\x00")  # CDR, little endian; alignment counts from after it

    def align(n):
        out.extend(b"\x00" * (-(len(out) - 4) % n))

    def string(text):
        data = text.encode()
        align(4)
        out.extend(struct.pack("<I", len(data) + 1) + data + b"\x00")

    def marker(ns, marker_id, kind, action, when, pose=(0.0,) * 6 + (1.0,), scale=(0.0,) * 3, color=(0.0,) * 4, points=(), z=0.0):
        align(4)
        out.extend(struct.pack("<iI", *when))
        string(WORLD_FRAME)
        string(ns)
        align(4)
        out.extend(struct.pack("<iii", marker_id, kind, action))
        align(8)
        out.extend(struct.pack("<10d", *pose, *scale))
        out.extend(struct.pack("<4fiI?", *color, 0, 0, False))  # color, lifetime 0, frame_locked
        align(4)
        out.extend(struct.pack("<I", len(points)))
        if points:
            align(8)
            out.extend(_points_cdr(points, z))
        align(4)
        out.extend(_MARKER_TAIL)

    drawn = _numbered(shapes)
    out.extend(struct.pack("<I", len(drawn) + 1))
    marker("", 0, Marker.ARROW, Marker.DELETEALL, (0, 0))  # the DELETEALL first, unstamped as _marker_array's
    for marker_id, s in drawn:
        pose = (float(s.x), float(s.y), float(s.z), *yaw_to_quaternion(s.yaw))
        marker(s.ns, marker_id, _MARKER_TYPES[s.kind], Marker.ADD, (stamp.sec, stamp.nanosec), pose, s.size, s.color, s.points, s.z)
    return bytes(out)


# the plan's line is the same in every message: packed once (the trails change, and are packed anew)
@functools.lru_cache(maxsize=8)
def _points_cdr(points, z) -> bytes:
    """A line's points (x, y) at height z as CDR geometry_msgs/Point doubles."""
    return struct.pack(f"<{3 * len(points)}d", *itertools.chain.from_iterable((x, y, z) for x, y in points))


def _scene_update(shapes, when) -> fg.SceneUpdate:
    """The shapes as Foxglove scene entities, one per namespace, in `world`."""
    entities = {}
    for s in shapes:
        e = entities.setdefault(s.ns, {"cubes": [], "spheres": [], "arrows": [], "lines": []})
        pose = fg.Pose(position=fg.Vector3(x=s.x, y=s.y, z=s.z), orientation=_quaternion(s.yaw))
        color = fg.Color(r=s.color[0], g=s.color[1], b=s.color[2], a=s.color[3])
        size = fg.Vector3(x=float(s.size[0]), y=float(s.size[1]), z=float(s.size[2]))
        if s.kind == "cube":
            e["cubes"].append(fg.CubePrimitive(pose=pose, size=size, color=color))
        elif s.kind == "sphere":
            e["spheres"].append(fg.SpherePrimitive(pose=pose, size=size, color=color))
        elif s.kind == "arrow":
            length, shaft, head = s.size
            e["arrows"].append(
                fg.ArrowPrimitive(
                    pose=pose, shaft_length=0.75 * length, shaft_diameter=shaft, head_length=0.25 * length, head_diameter=head, color=color
                )
            )
        else:
            points = [_point3(x, y, s.z) for x, y in s.points]
            e["lines"].append(
                fg.LinePrimitive(
                    type=fg.LinePrimitiveLineType.LineStrip, pose=_IDENTITY, thickness=float(s.size[0]), points=points, color=color
                )
            )
    return fg.SceneUpdate(entities=[fg.SceneEntity(timestamp=when, frame_id=WORLD_FRAME, id=ns, **kinds) for ns, kinds in entities.items()])


main = Viewer.main

if __name__ == "__main__":
    raise SystemExit(main())
