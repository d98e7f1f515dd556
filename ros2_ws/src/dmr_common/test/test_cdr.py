"""dmr_common.cdr against rclpy.serialization, both ways, on every DMR topic's type."""

import array
import random

import numpy as np
import pytest
from dmr_common import cdr
from dmr_common.topics import READY, TOPICS, message_class
from rclpy.serialization import deserialize_message, serialize_message

TYPES = sorted({t.type for t in (*TOPICS.values(), READY)})


def _random(msg, rng):
    """`msg` (rclpy) with every field random: odd string lengths and sequences of 0-3 elements,
    so that every alignment case comes up."""
    for name, kind in msg.get_fields_and_field_types().items():
        current = getattr(msg, name)
        if hasattr(current, "get_fields_and_field_types"):
            _random(current, rng)
            continue
        sequence = kind.startswith("sequence<")
        base = kind[len("sequence<") : -1].split(",")[0] if sequence else kind.split("[")[0]
        count = rng.randint(0, 3) if sequence else (int(kind.split("[")[1][:-1]) if "[" in kind else None)

        if count is None:
            value = bytes([_value(base, rng)]) if base == "octet" else _value(base, rng)  # rclpy's octet is bytes of one
        else:
            value = [_value(base, rng) for _ in range(count)]
            if base == "octet" or (base == "uint8" and sequence):
                value = bytes(value)
        setattr(msg, name, value)
    return msg


def _value(base: str, rng):
    if base == "double":
        return rng.uniform(-5, 5)
    if base == "float":
        return float(np.float32(rng.uniform(-5, 5)))
    if base == "boolean":
        return rng.random() < 0.5
    if base.startswith("string"):
        return "ab" * rng.randint(0, 3) + "c" * rng.randint(0, 1)
    if base in ("uint8", "octet", "char") or base.startswith(("int", "uint")):
        return rng.randint(0, 127)
    return _random(message_class(base if base.count("/") == 2 else base.replace("/", "/msg/"))(), rng)


def _same(ours, theirs) -> bool:
    if hasattr(theirs, "get_fields_and_field_types"):
        return all(_same(getattr(ours, f), getattr(theirs, f)) for f in theirs.get_fields_and_field_types())
    if isinstance(theirs, bytes) and isinstance(ours, int):
        return theirs == bytes([ours])
    if isinstance(theirs, (bytes, array.array, list, tuple, np.ndarray)):
        return len(ours) == len(theirs) and all(_same(a, b) for a, b in zip(ours, theirs))
    return ours == theirs


@pytest.mark.parametrize("type_name", TYPES)
def test_reads_what_rclpy_writes_and_writes_what_rclpy_reads(type_name):
    rng = random.Random(type_name)
    cls = message_class(type_name)
    for _ in range(15):
        theirs = _random(cls(), rng)
        ours = cdr.deserialize(serialize_message(theirs), type_name)
        assert isinstance(ours, cdr.message_type(type_name))
        assert _same(ours, theirs)
        assert deserialize_message(cdr.serialize(ours, type_name), cls) == theirs
        assert cdr.serialize(theirs, type_name) == cdr.serialize(ours, type_name)  # an rclpy message writes the same


@pytest.mark.parametrize("type_name", TYPES)
def test_defaults_are_rclpys(type_name):
    cls = message_class(type_name)
    assert _same(cdr.message_type(type_name)(), cls())
    assert deserialize_message(cdr.serialize(cdr.message_type(type_name)(), type_name), cls) == cls()


def test_bad_bytes_are_a_value_error_and_trailing_bytes_are_not():
    pose = cdr.message_type("geometry_msgs/msg/PoseStamped")
    header = cdr.message_type("std_msgs/msg/Header")
    data = cdr.serialize(pose(header=header(frame_id="world")), "geometry_msgs/msg/PoseStamped")
    assert cdr.deserialize(data + bytes(8), "geometry_msgs/msg/PoseStamped").header.frame_id == "world"  # rclpy leaves some
    with pytest.raises(ValueError, match="shorter"):
        cdr.deserialize(data[:-8], "geometry_msgs/msg/PoseStamped")
    with pytest.raises(ValueError, match="little-endian"):
        cdr.deserialize(b"\x00\x00" + data[2:], "geometry_msgs/msg/PoseStamped")
    with pytest.raises(ValueError, match="string's length runs past the message"):
        cdr.deserialize(data[:14] + bytes([200]) + data[15:], "geometry_msgs/msg/PoseStamped")  # frame_id's length
    poses = cdr.serialize(cdr.message_type("geometry_msgs/msg/PoseArray")(), "geometry_msgs/msg/PoseArray")
    with pytest.raises(ValueError, match="sequence's count runs past the message"):
        cdr.deserialize(poses[:-4] + (2**31).to_bytes(4, "little"), "geometry_msgs/msg/PoseArray")
