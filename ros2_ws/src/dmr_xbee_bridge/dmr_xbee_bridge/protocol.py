"""The serial link to the leader robot: Digi XBee API frames and the DMR command payload.

API frame (Digi XBee API mode 1; API mode 2 additionally escapes)::

    0x7E | length (u16, big-endian, of the frame data) | frame data | checksum

checksum = 0xFF - (sum of the frame data bytes & 0xFF). In API mode 2 every byte after the
start delimiter (length and checksum included) that is 0x7E, 0x7D, 0x11 or 0x13 is sent as 0x7D
followed by the byte XOR 0x20.

Frame types used:

* 0x10 Transmit Request: ``0x10 | frame id | 64-bit destination | 0xFFFE | radius 0 | options 0 |
  RF data``. A frame id of 0 asks for no Transmit Status.
* 0x8B Transmit Status: ``0x8B | frame id | 16-bit address | retry count | delivery status |
  discovery status``; delivery status 0 is success.
* 0x90 Receive Packet: ``0x90 | 64-bit source | 16-bit source | options | RF data``.

DMR command payload (the RF data of a 0x10 frame, 7 bytes, little-endian)::

    byte 0     version      u8   = 1
    byte 1     sequence     u8   increments by one per command, wraps at 255
    byte 2     flags        u8   bit 0 = motors enabled (0: the robot must stop)
    bytes 3-4  u_R          i16  right wheel voltage in millivolts, [-5000, 5000]
    bytes 5-6  u_L          i16  left wheel voltage in millivolts, [-5000, 5000]

Transparent (AT) mode radios pass bytes through and may split them anywhere, so the payload gets
a small framing of its own: ``0xA5 | length u8 | payload | checksum`` with the same checksum
rule as API frames, computed over the payload.

The `FrameParser` takes bytes in chunks of any size and never raises on bad input: it
resynchronises on the next start byte and counts what it dropped.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field

START = 0x7E
ESCAPE = 0x7D
XON, XOFF = 0x11, 0x13
ESCAPED = frozenset((START, ESCAPE, XON, XOFF))
TRANSPARENT_START = 0xA5

TX_REQUEST = 0x10
TX_STATUS = 0x8B
RX_PACKET = 0x90
KNOWN_TYPES = {TX_REQUEST: 14, TX_STATUS: 7, RX_PACKET: 12}  # minimum frame-data length

BROADCAST_16 = 0xFFFE
PAYLOAD_VERSION = 1
PAYLOAD_SIZE = 7
FLAG_MOTORS_ENABLED = 0x01
MILLIVOLT_LIMIT = 5000
MAX_FRAME_DATA = 512  # longer "frames" are garbage: resynchronise instead of waiting for them

API_MODES = ("1", "2", "transparent")
DEFAULT_LEADER_ADDRESS = 0x0013A200400A0127  # 64-bit address of the leader's radio, unless configured
FIRMWARE_WATCHDOG = 0.5  # s: the robot stops its motors when no valid frame came for this long


def checksum(data: bytes) -> int:
    return 0xFF - (sum(data) & 0xFF)


def escape(data: bytes) -> bytes:
    out = bytearray()
    for byte in data:
        if byte in ESCAPED:
            out += bytes((ESCAPE, byte ^ 0x20))
        else:
            out.append(byte)
    return bytes(out)


def build_frame(frame_data: bytes, escaped: bool = False) -> bytes:
    """Wrap frame data into an API frame (mode 2 escaping when `escaped`)."""
    if not 0 < len(frame_data) <= 0xFFFF:
        raise ValueError(f"frame data must be 1..65535 bytes, got {len(frame_data)}")
    body = struct.pack(">H", len(frame_data)) + frame_data + bytes((checksum(frame_data),))
    return bytes((START,)) + (escape(body) if escaped else body)


def transmit_request(dest64: int, rf_data: bytes, frame_id: int = 1, dest16: int = BROADCAST_16) -> bytes:
    """Frame data of a 0x10 Transmit Request."""
    return struct.pack(">BBQHBB", TX_REQUEST, frame_id & 0xFF, dest64, dest16, 0, 0) + rf_data


def transmit_status(frame_id: int, delivery_status: int = 0, dest16: int = BROADCAST_16, retries: int = 0) -> bytes:
    """Frame data of a 0x8B Transmit Status (delivery status 0 = success)."""
    return struct.pack(">BBHBBB", TX_STATUS, frame_id & 0xFF, dest16, retries, delivery_status, 0)


def receive_packet(source64: int, rf_data: bytes, source16: int = BROADCAST_16, options: int = 0x01) -> bytes:
    """Frame data of a 0x90 Receive Packet."""
    return struct.pack(">BQHB", RX_PACKET, source64, source16, options) + rf_data


@dataclass(frozen=True)
class Command:
    """Wheel voltage command of the DMR payload."""

    sequence: int
    enabled: bool
    u_right: float  # V
    u_left: float  # V

    def encode(self) -> bytes:
        mv = [round(max(-5.0, min(5.0, u)) * 1000) for u in (self.u_right, self.u_left)]
        flags = FLAG_MOTORS_ENABLED if self.enabled else 0
        return struct.pack("<BBBhh", PAYLOAD_VERSION, self.sequence & 0xFF, flags, *mv)

    @classmethod
    def decode(cls, payload: bytes) -> Command:
        """Parse a payload; ValueError (with the reason) if it is not a valid DMR command."""
        if len(payload) != PAYLOAD_SIZE:
            raise ValueError(f"command payload must be {PAYLOAD_SIZE} bytes, got {len(payload)}")
        version, seq, flags, u_r, u_l = struct.unpack("<BBBhh", payload)
        if version != PAYLOAD_VERSION:
            raise ValueError(f"unsupported payload version {version}")
        if abs(u_r) > MILLIVOLT_LIMIT or abs(u_l) > MILLIVOLT_LIMIT:
            raise ValueError(f"voltage out of range: {u_r} mV, {u_l} mV")
        return cls(seq, bool(flags & FLAG_MOTORS_ENABLED), u_r / 1000.0, u_l / 1000.0)


def build_transparent(payload: bytes) -> bytes:
    if len(payload) > 0xFF:
        raise ValueError("transparent payload must be at most 255 bytes")
    return bytes((TRANSPARENT_START, len(payload))) + payload + bytes((checksum(payload),))


@dataclass
class Frame:
    """A parsed frame: its type and its data (the type byte included for API frames)."""

    frame_type: int
    data: bytes

    @property
    def rf_data(self) -> bytes:
        """The RF payload of a 0x10 or 0x90 frame; the payload itself in transparent mode."""
        if self.frame_type == TX_REQUEST:
            return self.data[14:]
        if self.frame_type == RX_PACKET:
            return self.data[12:]
        return self.data

    @property
    def frame_id(self) -> int:
        return self.data[1] if self.frame_type in (TX_REQUEST, TX_STATUS) else 0

    @property
    def address64(self) -> int:
        if self.frame_type == TX_REQUEST:
            return int.from_bytes(self.data[2:10], "big")
        if self.frame_type == RX_PACKET:
            return int.from_bytes(self.data[1:9], "big")
        return 0

    @property
    def delivery_status(self) -> int:
        return self.data[5] if self.frame_type == TX_STATUS else 0


TRANSPARENT = -1  # frame_type of payloads from the transparent-mode framing


@dataclass
class ParserStats:
    frames: int = 0
    bad_checksum: int = 0
    bad_length: int = 0
    unknown_type: int = 0
    garbage_bytes: int = 0

    def errors(self) -> int:
        return self.bad_checksum + self.bad_length + self.unknown_type


@dataclass
class FrameParser:
    """Streaming parser for API mode 1, API mode 2 or the transparent framing.

    feed(chunk) returns the complete, valid frames found so far. Bad frames are dropped and
    counted in `stats`; the parser then resynchronises on the next start byte.
    """

    mode: str = "2"
    stats: ParserStats = field(default_factory=ParserStats)

    def __post_init__(self):
        if self.mode not in API_MODES:
            raise ValueError(f"api_mode must be one of {', '.join(API_MODES)}, got {self.mode!r}")
        self._buffer = bytearray()  # unescaped bytes of the frame being read, from the start byte
        self._pending_escape = False
        self._start = TRANSPARENT_START if self.mode == "transparent" else START
        self._todo = bytearray()  # input being scanned by feed(); _resync() puts bytes back
        self._pos = 0

    def feed(self, chunk: bytes) -> list[Frame]:
        frames = []
        self._todo = bytearray(chunk)
        self._pos = 0
        while self._pos < len(self._todo):
            byte = self._todo[self._pos]
            self._pos += 1
            frame = self._push(byte)
            if frame is not None:
                frames.append(frame)
        self._todo = bytearray()
        return frames

    def _push(self, byte: int) -> Frame | None:
        buf = self._buffer
        if self.mode == "2":
            if byte == START:  # an unescaped delimiter always starts a new frame
                if buf:
                    self.stats.bad_length += 1  # the previous frame was cut short
                buf.clear()
                buf.append(byte)
                self._pending_escape = False
                return None
            if not buf:
                self.stats.garbage_bytes += 1
                return None
            if byte == ESCAPE:
                self._pending_escape = True
                return None
            if self._pending_escape:
                byte ^= 0x20
                self._pending_escape = False
        elif not buf:
            if byte == self._start:
                buf.append(byte)
            else:
                self.stats.garbage_bytes += 1
            return None
        buf.append(byte)
        return self._complete()

    def _complete(self) -> Frame | None:
        buf = self._buffer
        if self.mode == "transparent":
            if len(buf) < 2:
                return None
            need = 2 + buf[1] + 1
        else:
            if len(buf) < 3:
                return None
            length = (buf[1] << 8) | buf[2]
            if length == 0 or length > MAX_FRAME_DATA:
                self.stats.bad_length += 1
                self._resync()
                return None
            need = 3 + length + 1
        if len(buf) < need:
            return None
        header = 2 if self.mode == "transparent" else 3
        data = bytes(buf[header:-1])
        if checksum(data) != buf[-1]:
            self.stats.bad_checksum += 1
            self._resync()
            return None
        buf.clear()
        if self.mode == "transparent":
            self.stats.frames += 1
            return Frame(TRANSPARENT, data)
        minimum = KNOWN_TYPES.get(data[0])
        if minimum is None:
            self.stats.unknown_type += 1
            return None
        if len(data) < minimum:
            self.stats.bad_length += 1
            return None
        self.stats.frames += 1
        return Frame(data[0], data)

    def _resync(self):
        """Drop the start byte of what was not a frame and rescan the bytes after it: a real
        frame may begin among them. (In mode 2 only an unescaped 0x7E starts a frame, and the
        buffer holds none, so there is nothing to rescan.)"""
        rest = self._buffer[1:]
        self._buffer.clear()
        self._pending_escape = False
        if self.mode != "2":
            self._todo[: self._pos] = b""
            self._todo[:0] = rest
            self._pos = 0


def lockstep_sequence(t: float, rate_hz: float) -> int:
    """The sequence number of the frame answering the lockstep period at time t: its index mod
    256 (simulation only; on a real link the sequence just counts frames)."""
    return round(t * rate_hz) & 0xFF


class LinkEncoder:
    """Turns wheel voltages into bytes for the configured link mode."""

    def __init__(self, mode: str = "2", dest64: int = 0x000000000000FFFF, want_status: bool = True):
        if mode not in API_MODES:
            raise ValueError(f"api_mode must be one of {', '.join(API_MODES)}, got {mode!r}")
        self.mode = mode
        self.dest64 = dest64
        self.want_status = want_status
        self.sequence = 0
        self._frame_id = 0

    def encode(self, u_right: float, u_left: float, enabled: bool = True, sequence: int | None = None) -> tuple[bytes, Command, int]:
        """Bytes to write, the command they carry, and the frame id (0 when none is asked).
        `sequence`: this frame's sequence number instead of the running count (lockstep: the
        period it answers)."""
        if sequence is not None:
            self.sequence = sequence & 0xFF
        command = Command(self.sequence, enabled, u_right, u_left)
        self.sequence = (self.sequence + 1) & 0xFF
        payload = command.encode()
        if self.mode == "transparent":
            return build_transparent(payload), command, 0
        frame_id = 0
        if self.want_status:
            self._frame_id = self._frame_id % 255 + 1  # 1..255; 0 would suppress the status
            frame_id = self._frame_id
        data = transmit_request(self.dest64, payload, frame_id)
        return build_frame(data, escaped=self.mode == "2"), command, frame_id
