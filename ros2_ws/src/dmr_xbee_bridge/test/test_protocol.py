"""XBee API frames and the DMR payload: Digi's documented examples, Digi's own parser, properties."""

import struct

import pytest
from digi.xbee.models.address import XBee16BitAddress, XBee64BitAddress
from digi.xbee.models.mode import OperatingMode
from digi.xbee.models.status import DiscoveryStatus, TransmitStatus
from digi.xbee.packets.base import XBeePacket
from digi.xbee.packets.common import ReceivePacket, TransmitPacket, TransmitStatusPacket
from digi.xbee.packets.factory import build_frame as digi_build_frame
from hypothesis import given, settings
from hypothesis import strategies as st

from dmr_xbee_bridge import protocol as P

LEADER = 0x0013A200400A0127


def hexbytes(text):
    return bytes.fromhex(text.replace(" ", ""))


def test_known_answer_escaped_example():
    # Digi's API-mode-2 example: frame data 0x23 0x11 is sent as 7E 00 02 23 7D 31 CB.
    assert P.build_frame(bytes([0x23, 0x11]), escaped=True) == hexbytes("7E 00 02 23 7D 31 CB")
    assert P.build_frame(bytes([0x23, 0x11]), escaped=False) == hexbytes("7E 00 02 23 11 CB")


def test_known_answer_transmit_request():
    # Digi's 0x10 example: "TxData0A" to 0013A200400A0127, frame id 1.
    expected = hexbytes("7E 00 16 10 01 00 13 A2 00 40 0A 01 27 FF FE 00 00 54 78 44 61 74 61 30 41 13")
    assert P.build_frame(P.transmit_request(LEADER, b"TxData0A", frame_id=1)) == expected
    frames = P.FrameParser("1").feed(expected)
    assert len(frames) == 1 and frames[0].rf_data == b"TxData0A" and frames[0].address64 == LEADER


def test_known_answer_receive_packet():
    # Digi's 0x90 example (API mode 1), "RxData" from 0013A20040522BAA / 7D84.
    raw = hexbytes("7E 00 12 90 00 13 A2 00 40 52 2B AA 7D 84 01 52 78 44 61 74 61 0D")
    assert P.build_frame(P.receive_packet(0x0013A20040522BAA, b"RxData", source16=0x7D84, options=1)) == raw
    (frame,) = P.FrameParser("1").feed(raw)
    assert frame.frame_type == P.RX_PACKET and frame.rf_data == b"RxData"


@pytest.mark.parametrize("mode", ["1", "2"])
def test_digi_parses_what_we_write(mode):
    encoder = P.LinkEncoder(mode, dest64=LEADER)
    raw, command, frame_id = encoder.encode(1.234, -4.5)
    digi_mode = OperatingMode.ESCAPED_API_MODE if mode == "2" else OperatingMode.API_MODE
    packet = digi_build_frame(bytearray(XBeePacket.unescape_data(raw) if mode == "2" else raw), digi_mode)
    assert isinstance(packet, TransmitPacket)
    assert packet.frame_id == frame_id == 1
    assert str(packet.x64bit_dest_addr) == "0013A200400A0127"
    assert P.Command.decode(bytes(packet.rf_data)) == command
    assert command.u_right == 1.234 and command.u_left == -4.5 and command.enabled


@pytest.mark.parametrize("escaped", [False, True])
def test_we_parse_what_digi_writes(escaped):
    payload = P.Command(7, True, -0.5, 5.0).encode()
    tx = TransmitPacket(
        9, XBee64BitAddress.from_hex_string("0013A200400A0127"), XBee16BitAddress.from_hex_string("FFFE"), 0, 0, rf_data=payload
    )
    status = TransmitStatusPacket(
        9, XBee16BitAddress.from_hex_string("FFFE"), 0, TransmitStatus.SUCCESS, DiscoveryStatus.NO_DISCOVERY_OVERHEAD
    )
    rx = ReceivePacket(XBee64BitAddress.from_hex_string("0013A20040522BAA"), XBee16BitAddress.from_hex_string("7D84"), 1, rf_data=payload)
    parser = P.FrameParser("2" if escaped else "1")
    frames = parser.feed(tx.output(escaped=escaped) + status.output(escaped=escaped) + rx.output(escaped=escaped))
    assert [f.frame_type for f in frames] == [P.TX_REQUEST, P.TX_STATUS, P.RX_PACKET]
    assert P.Command.decode(frames[0].rf_data) == P.Command(7, True, -0.5, 5.0)
    assert frames[1].frame_id == 9 and frames[1].delivery_status == 0
    assert frames[2].rf_data == payload
    assert parser.stats.errors() == 0


def test_payload_layout():
    payload = P.Command(200, True, 2.5, -1.0).encode()
    assert payload == bytes([1, 200, 1]) + struct.pack("<hh", 2500, -1000)
    assert P.Command(300, False, 9.0, -9.0).encode() == bytes([1, 44, 0]) + struct.pack("<hh", 5000, -5000)
    for bad, reason in [
        (payload[:6], "7 bytes"),
        (bytes([2]) + payload[1:], "version"),
        (payload[:3] + struct.pack("<hh", 6000, 0), "out of range"),
    ]:
        with pytest.raises(ValueError, match=reason):
            P.Command.decode(bad)


def test_parser_counts_and_resynchronises():
    good = P.build_frame(P.transmit_request(LEADER, P.Command(1, True, 1.0, 1.0).encode()), escaped=True)
    corrupt = bytearray(good)
    corrupt[-1] ^= 0xFF
    unknown = P.build_frame(bytes([0x42, 0x01, 0x02]), escaped=True)
    short_status = P.build_frame(bytes([P.TX_STATUS, 1]), escaped=True)
    cut = good[:9]
    parser = P.FrameParser("2")
    frames = parser.feed(b"\x00garbage" + bytes(corrupt) + unknown + short_status + cut + good)
    assert len(frames) == 1 and P.Command.decode(frames[0].rf_data).u_right == 1.0
    s = parser.stats
    assert (s.bad_checksum, s.unknown_type, s.bad_length, s.frames) == (1, 1, 2, 1)
    assert s.garbage_bytes == 8


def test_mode1_resynchronises_inside_a_bad_frame():
    good = P.build_frame(P.transmit_request(LEADER, P.Command(3, True, 0.1, 0.2).encode()))
    fake_start = bytes([P.START, 0x00, 0x30]) + good  # a stray 0x7E claiming 48 bytes swallows the real frame
    parser = P.FrameParser("1")
    frames = parser.feed(fake_start + bytes(40))
    assert [P.Command.decode(f.rf_data).sequence for f in frames] == [3]
    assert parser.stats.bad_checksum == 1


def test_bad_mode_is_an_error():
    with pytest.raises(ValueError, match="api_mode"):
        P.FrameParser("3")
    with pytest.raises(ValueError, match="api_mode"):
        P.LinkEncoder("api")


@settings(max_examples=300)
@given(
    mode=st.sampled_from(P.API_MODES),
    payloads=st.lists(st.binary(min_size=1, max_size=60), min_size=1, max_size=6),
    garbage=st.lists(st.binary(max_size=12), min_size=6, max_size=6),
    cuts=st.lists(st.integers(1, 40), min_size=1, max_size=30),
)
def test_any_payload_survives_chunking_and_garbage(mode, payloads, garbage, cuts):
    start = P.TRANSPARENT_START if mode == "transparent" else P.START
    stream = bytearray()
    for payload, junk in zip(payloads, garbage):
        # garbage without start bytes: a start byte in garbage may legitimately swallow a frame
        stream += bytes(b for b in junk if b not in (start, P.ESCAPE)) if mode == "2" else bytes(b for b in junk if b != start)
        if mode == "transparent":
            stream += P.build_transparent(payload)
        else:
            stream += P.build_frame(P.receive_packet(LEADER, payload), escaped=mode == "2")
    parser = P.FrameParser(mode)
    frames, pos, i = [], 0, 0
    while pos < len(stream):
        step = cuts[i % len(cuts)]
        frames += parser.feed(bytes(stream[pos : pos + step]))
        pos, i = pos + step, i + 1
    assert [f.rf_data for f in frames] == payloads


@settings(max_examples=300)
@given(mode=st.sampled_from(P.API_MODES), noise=st.binary(max_size=400))
def test_parser_never_raises(mode, noise):
    parser = P.FrameParser(mode)
    parser.feed(noise)
    parser.feed(noise[::-1])
