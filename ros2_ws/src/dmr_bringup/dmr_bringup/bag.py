"""rosbag2-compatible MCAP: writing raw CDR messages, recovering a crashed recording, reading back.

Layout (what rosbag2's MCAP storage plugin writes, so that `ros2 bag`, Foxglove and other
readers open our bags): profile `ros2`; one schema per message type, named `pkg/msg/Type`, with
encoding `ros2msg` and the full .msg text followed by each dependency's text, separated by a line
of 80 `=` and `MSG: pkg/Type` (see message_definition); one channel per topic with message encoding `cdr` and
metadata `offered_qos_profiles` (YAML); messages with log and publish times in nanoseconds.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

from mcap.reader import make_reader
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

SEPARATOR = "=" * 80
# rosbag2's own rules (rosbag2_cpp LocalMessageDefinitionSource): a field type is the first word of
# a line, before any array suffix; primitives are not dependencies
FIELD_TYPE = re.compile(r"(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+")
PRIMITIVES = {
    "bool",
    "byte",
    "char",
    "float32",
    "float64",
    "int8",
    "uint8",
    "int16",
    "uint16",
    "int32",
    "uint32",
    "int64",
    "uint64",
    "string",
}


def _share(package: str) -> Path:
    try:
        from ament_index_python.packages import get_package_share_directory

        return Path(get_package_share_directory(package))
    except Exception:  # not in the ament index: the venv's share folder
        return Path(sys.prefix) / "share" / package


def message_definition(type_name: str) -> str:
    """Full definition of `pkg/msg/Type` with its dependencies, byte for byte as rosbag2 writes it.

    The .msg text of the type, then, depth first and in sorted order at each level, each
    dependency not yet written: a newline, 80 `=`, `MSG: pkg/Type` (the name as the field spells
    it, `pkg/msg/Type` only for the top level) and its .msg text. Foxglove's parser matches the
    `MSG:` names against the field types, so `MSG: std_msgs/msg/Header` is not decodable there.
    """
    seen = set()

    def text_of(name: str) -> str:
        pkg, *_, short = name.split("/")
        text = (_share(pkg) / "msg" / f"{short}.msg").read_text()
        deps = set()
        for field_type in FIELD_TYPE.findall(text):
            if field_type not in PRIMITIVES:
                deps.add(field_type if "/" in field_type else f"{pkg}/{field_type}")
        for dep in sorted(deps):
            if dep not in seen:
                seen.add(dep)
                text += f"\n{SEPARATOR}\nMSG: {dep}\n" + text_of(dep)
        return text

    return text_of(type_name)


def qos_yaml(profiles) -> str:
    """offered_qos_profiles metadata in rosbag2's YAML shape, from rclpy QoSProfiles."""
    if not profiles:
        return ""
    out = []
    for q in profiles:

        def duration(d):
            ns = d.nanoseconds
            return f"{{sec: {ns // 1_000_000_000}, nsec: {ns % 1_000_000_000}}}"

        out.append(
            f"- history: {int(q.history)}\n  depth: {q.depth}\n  reliability: {int(q.reliability)}\n"
            f"  durability: {int(q.durability)}\n  deadline: {duration(q.deadline)}\n  lifespan: {duration(q.lifespan)}\n"
            f"  liveliness: {int(q.liveliness)}\n  liveliness_lease_duration: {duration(q.liveliness_lease_duration)}\n"
            f"  avoid_ros_namespace_conventions: false"
        )
    return "\n".join(out)


class BagWriter:
    """Raw CDR messages into an MCAP file in rosbag2's layout; small chunks for crash safety."""

    def __init__(self, path, chunk_size: int = 64 * 1024):
        self.path = Path(path)
        self._file = open(self.path, "wb")  # noqa: SIM115 (closed in close())
        self._writer = Writer(self._file, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        self._writer.start(profile="ros2", library="dmr_bringup recorder")
        self._writer.add_metadata("rosbag2", {"ros_distro": "jazzy"})
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._sequence: dict[str, int] = {}
        self.messages = 0

    def add_topic(self, topic: str, type_name: str, qos: str = "", definition: str | None = None) -> int:
        if topic in self._channels:
            return self._channels[topic]
        if type_name not in self._schemas:
            text = definition if definition is not None else message_definition(type_name)
            self._schemas[type_name] = self._writer.register_schema(type_name, "ros2msg", text.encode())
        self._channels[topic] = self._writer.register_channel(
            topic, "cdr", self._schemas[type_name], metadata={"offered_qos_profiles": qos}
        )
        self._sequence[topic] = 0
        return self._channels[topic]

    def write(self, topic: str, data: bytes, log_time: int, publish_time: int | None = None):
        self._sequence[topic] += 1
        self._writer.add_message(
            self._channels[topic],
            log_time=log_time,
            data=bytes(data),
            publish_time=log_time if publish_time is None else publish_time,
            sequence=self._sequence[topic],
        )
        self.messages += 1

    def add_metadata(self, name: str, data: dict):
        self._writer.add_metadata(name, data)

    def flush(self):
        self._writer.flush()

    def close(self):
        if self._file.closed:
            return
        self._writer.finish()
        self._file.close()


def _reader(f, path):
    """mcap's reader for an open bag file; a file that is not MCAP is a ValueError naming it."""
    try:
        return make_reader(f)
    except Exception as exc:  # struct.error, EndOfFile, InvalidMagic: all mean "not MCAP"
        size = Path(path).stat().st_size
        what = "an empty file" if size == 0 else f"{size} bytes that do not start with MCAP's magic bytes"
        raise ValueError(f"{path}: not an MCAP file: {what}") from exc


def check_bag(path) -> None:
    """A rosbag2 recording: an MCAP file of profile 'ros2'; ValueError naming the file if not."""
    with open(path, "rb") as f:
        profile = _reader(f, path).get_header().profile
    if profile != "ros2":
        raise ValueError(f"{path}: MCAP profile {profile!r}, not 'ros2': not a rosbag2 recording")


def recover(path, output=None) -> dict:
    """Rewrite a bag whose recorder died (no summary, maybe a torn last chunk) into a complete,
    indexed MCAP. Returns counts; the original is kept unless output is the same path."""
    path = Path(path)
    output = Path(output) if output else path.with_name(path.stem + ".recovered.mcap")
    schemas, channels, messages, error = {}, {}, [], None
    with open(path, "rb") as f:
        _reader(f, path)  # starts as MCAP does
        f.seek(0)
        try:
            for record in StreamReader(f, skip_magic=False, emit_chunks=False).records:
                if isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    channels[record.id] = record
                elif isinstance(record, Message):
                    messages.append(record)
        except Exception as exc:  # the torn end of a killed recording
            error = str(exc) or type(exc).__name__
    if not channels:
        raise ValueError(f"{path}: no readable MCAP records (not an MCAP file, or empty)")
    tmp = output.with_suffix(".tmp")
    writer = BagWriter(tmp)
    for ch in channels.values():
        schema = schemas[ch.schema_id]
        writer.add_topic(ch.topic, schema.name, ch.metadata.get("offered_qos_profiles", ""), schema.data.decode())
    for m in messages:
        ch = channels[m.channel_id]
        writer.write(ch.topic, m.data, m.log_time, m.publish_time)
    writer.close()
    tmp.replace(output)
    return {"output": str(output), "messages": len(messages), "topics": len(channels), "stopped_at": error}


def read_metadata(path, name: str) -> dict | None:
    with open(path, "rb") as f:
        reader = _reader(f, path)
        try:
            for record in reader.iter_metadata():
                if record.name == name:
                    return dict(record.metadata)
        except Exception as exc:
            raise ValueError(f"{path}: not a complete MCAP file ({exc}); try `./dmr bag recover {path}`") from exc
    return None


def read_messages(path, topics=None, publish_time=False):
    """(topic, schema name, CDR bytes, log_time ns) for every message, in log-time order, and
    with `publish_time` its publish time (ns, when its publisher sent it) last.
    A bag without a summary (a crash) is read as a stream."""
    with open(path, "rb") as f:
        reader = _reader(f, path)
        try:
            for schema, channel, message in reader.iter_messages(topics=topics, log_time_order=True):
                if publish_time:
                    yield channel.topic, schema.name, message.data, message.log_time, message.publish_time
                else:
                    yield channel.topic, schema.name, message.data, message.log_time
        except Exception as exc:
            raise ValueError(f"{path}: not a complete MCAP file ({exc}); try `./dmr bag recover {path}`") from exc
