"""ROS 2 messages as CDR bytes and named tuples, without rclpy's Python messages.

rclpy turns every message a node takes into a tree of Python objects, each field set through a
checking property, and back again on every publish. In the lockstep graph that is a large share
of each node's CPU: the graph's floor (`./dmr bench graph --floor-only`: the nodes doing nothing
but their deliveries) ran a 60 s run in 2.07 s with rclpy's messages and in 1.41 s with CDR bytes
throughout. A node that subscribes with `DMRNode.subscribe(..., as_cdr=True)` gets each message as
named tuples with the message's own field names and rclpy's defaults (`msg.header.stamp.sec`,
`msg.pose.position.x`; a sequence or an array is a tuple, an octet an int), read from the CDR
bytes with struct; a publisher from `DMRNode.publisher(topic, as_cdr=True)` writes them. Code that
reads a message reads either kind; a message is built as a named tuple instead, by keyword or in
field order (`Header(stamp, "world")`). An rclpy message inside one is written too.

The encoding is XCDR1 as rmw_fastrtps writes it: a 4-byte encapsulation header (little endian:
00 01 00 00), then the fields in order, each primitive aligned to its size (at most 8) from the
end of that header; a string is a uint32 length (with its NUL), its bytes and the NUL; a sequence
a uint32 count, then its elements; a fixed array its elements only. A message without fields
(std_msgs/Empty) is one uint8. Readers accept trailing bytes (rclpy's own writer leaves some).
The tests hold both directions against rclpy.serialization for every DMR topic's type.
"""

from __future__ import annotations

import functools
import importlib
import operator
import re
import struct
from collections import namedtuple
from collections.abc import Callable
from typing import NamedTuple

PRIMITIVES = {  # an octet is not one: rclpy's is bytes of one (_field)
    "boolean": "?",
    "char": "B",
    "uint8": "B",
    "int8": "b",
    "uint16": "H",
    "int16": "h",
    "uint32": "I",
    "int32": "i",
    "uint64": "Q",
    "int64": "q",
    "float": "f",
    "double": "d",
}
_U32 = struct.Struct("<I")


class Codec(NamedTuple):
    cls: type  # the named tuple, with the message's fields and defaults
    read: Callable  # (bytes, offset) -> (message, offset after it)
    write: Callable  # (message, bytearray) -> None, appending at the bytearray's end


def _pad(offset: int, size: int) -> int:
    return -(offset - 4) % size  # alignment counts from the end of the encapsulation header


def _full_name(name: str) -> str:
    pkg, *_, leaf = name.split("/")  # "pkg/Name" (introspection) or "pkg/msg/Name"
    return f"{pkg}/msg/{leaf}"


@functools.lru_cache(maxsize=512)
def _primitive(code: str, count: int | None):
    """Reader and writer of one primitive (count None) or of `count` of them, as a tuple."""
    one = struct.Struct("<" + code)
    size = one.size
    if count is None:

        def read(data, offset):
            offset += _pad(offset, size)
            return one.unpack_from(data, offset)[0], offset + size

        def write(value, out):
            out.extend(bytes(_pad(len(out), size)))
            out.extend(one.pack(value))

        return read, write
    many = struct.Struct(f"<{count}{code}")

    def read_many(data, offset):
        offset += _pad(offset, size)
        return many.unpack_from(data, offset), offset + many.size

    def write_many(values, out):
        if len(values) != count:
            raise ValueError(f"an array of {count} needs {count} values, not {len(values)}")
        out.extend(bytes(_pad(len(out), size)))
        out.extend(many.pack(*values))

    return read_many, write_many


def _read_count(data, offset):
    offset += _pad(offset, 4)
    return _U32.unpack_from(data, offset)[0], offset + 4


def _write_count(n, out):
    out.extend(bytes(_pad(len(out), 4)))
    out.extend(_U32.pack(n))


def _read_string(data, offset):
    n, offset = _read_count(data, offset)
    if n == 0 or offset + n > len(data):
        raise ValueError("CDR: a string's length runs past the message")
    return data[offset : offset + n - 1].decode(), offset + n


def _write_string(value, out):
    encoded = value.encode()
    _write_count(len(encoded) + 1, out)
    out.extend(encoded)
    out.append(0)


def _read_each(read_one, n: int, data, offset):
    values = []
    for _ in range(n):
        value, offset = read_one(data, offset)
        values.append(value)
    return tuple(values), offset


def _field(type_text: str):
    """(reader, writer, default) of a field of the introspected type `type_text`."""
    found = re.fullmatch(r"sequence<(.+?)(?:, \d+)?>", type_text)
    if found:
        read_one, write_one, _ = _field(found.group(1))
        code = PRIMITIVES.get(found.group(1))

        def read_sequence(data, offset):
            n, offset = _read_count(data, offset)
            if n > len(data) - offset:  # every element takes a byte at least
                raise ValueError("CDR: a sequence's count runs past the message")
            if code is not None:
                if n == 0:
                    return (), offset
                return _primitive(code, n)[0](data, offset)
            return _read_each(read_one, n, data, offset)

        def write_sequence(values, out):
            _write_count(len(values), out)
            if code is not None:
                if len(values):
                    _primitive(code, len(values))[1](values, out)
                return
            for value in values:
                write_one(value, out)

        return read_sequence, write_sequence, ()
    found = re.fullmatch(r"(.+)\[(\d+)\]", type_text)
    if found:
        inner, count = found.group(1), int(found.group(2))
        if inner in PRIMITIVES:
            read, write = _primitive(PRIMITIVES[inner], count)
            return read, write, (0.0 if inner in ("float", "double") else 0,) * count
        read_one, write_one, default = _field(inner)

        def read_array(data, offset):
            return _read_each(read_one, count, data, offset)

        def write_array(values, out):
            if len(values) != count:
                raise ValueError(f"an array of {count} needs {count} values, not {len(values)}")
            for value in values:
                write_one(value, out)

        return read_array, write_array, (default,) * count
    if type_text == "octet":  # an int here; rclpy's is bytes of one
        read, write = _primitive("B", None)
        return read, lambda value, out: write(value[0] if isinstance(value, bytes) else value, out), 0
    if type_text in PRIMITIVES:
        read, write = _primitive(PRIMITIVES[type_text], None)
        return read, write, 0.0 if type_text in ("float", "double") else (False if type_text == "boolean" else 0)
    if re.fullmatch(r"string(<=\d+)?", type_text):
        return _read_string, _write_string, ""
    codec = _codec(_full_name(type_text))
    return codec.read, codec.write, codec.cls()


@functools.cache
def _codec(name: str) -> Codec:
    pkg, _, leaf = name.split("/")
    rclpy_class = getattr(importlib.import_module(f"{pkg}.msg"), leaf)
    fields = rclpy_class.get_fields_and_field_types()
    if not fields:  # an empty structure carries one uint8
        cls = namedtuple(rclpy_class.__name__, ())
        read_byte, write_byte = _primitive("B", None)
        return Codec(cls, lambda data, offset: (cls(), read_byte(data, offset)[1]), lambda _msg, out: write_byte(0, out))
    parts = [_field(t) for t in fields.values()]
    instance = rclpy_class()
    defaults = [_default(getattr(instance, f), t, d) for (f, t), (_, _, d) in zip(fields.items(), parts)]
    cls = namedtuple(rclpy_class.__name__, list(fields), defaults=defaults)
    values_of = operator.attrgetter(*fields) if len(fields) > 1 else lambda msg: (getattr(msg, next(iter(fields))),)
    # consecutive scalars of one size are one struct (a Point's x, y, z; a Time's sec, nanosec):
    # (struct, their size, how many) or (None, reader, writer) of any other field
    steps, kinds, k = [], list(fields.values()), 0
    while k < len(kinds):
        size = struct.calcsize(PRIMITIVES[kinds[k]]) if kinds[k] in PRIMITIVES else None
        end = k + 1
        while size and end < len(kinds) and kinds[end] in PRIMITIVES:
            if struct.calcsize(PRIMITIVES[kinds[end]]) != size:
                break
            end += 1
        if size:
            steps.append((struct.Struct("<" + "".join(PRIMITIVES[t] for t in kinds[k:end])), size, end - k))
        else:
            steps.append((None, parts[k][0], parts[k][1]))
        k = end

    def read(data, offset):
        values = []
        for run, a, _ in steps:
            if run is None:
                value, offset = a(data, offset)
                values.append(value)
            else:
                offset += _pad(offset, a)
                values.extend(run.unpack_from(data, offset))
                offset += run.size
        return cls(*values), offset

    def write(msg, out):
        values, k = values_of(msg), 0
        for run, a, b in steps:
            if run is None:
                b(values[k], out)
                k += 1
            else:
                out.extend(bytes(_pad(len(out), a)))
                out.extend(run.pack(*values[k : k + b]))
                k += b

    return Codec(cls, read, write)


def _default(value, type_text: str, fallback):
    """A field's default `value` as rclpy has it (a Quaternion's w is 1), in this module's types."""
    if hasattr(value, "get_fields_and_field_types"):
        return fallback  # a nested message: its own named tuple's defaults
    if type_text == "octet":
        return value[0]
    if isinstance(value, (str, bool, int, float)):
        return value
    return tuple(value.tolist() if hasattr(value, "tolist") else value)


def message_type(type_name: str) -> type:
    """The named tuple of `pkg/msg/Type` (or `pkg/Type`), with the message's fields and defaults."""
    return _codec(_full_name(type_name)).cls


def deserialize(data: bytes, type_name: str):
    """A `pkg/msg/Type` message from its CDR bytes (ValueError if they are not one)."""
    if len(data) < 4 or data[0] != 0 or data[1] != 1:
        raise ValueError(f"{type_name}: not little-endian CDR")
    try:
        return _codec(_full_name(type_name)).read(data, 4)[0]
    except struct.error as exc:
        raise ValueError(f"{type_name}: CDR shorter than its message ({exc})") from exc


def serialize(msg, type_name: str) -> bytes:
    """The CDR bytes of a `pkg/msg/Type` message: this module's named tuples, or any object with
    the message's fields as attributes (an rclpy message too)."""
    out = bytearray(b"\x00\x01\x00\x00")
    _codec(_full_name(type_name)).write(msg, out)
    return bytes(out)
