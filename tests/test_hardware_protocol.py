"""The wire protocol on the host side: shared vectors, agreement with proto.h, fuzzing."""

from __future__ import annotations

import re
import struct

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from softcath.hardware import protocol as P
from softcath.hardware.firmware import firmware_dir

VECTORS = firmware_dir() / "test" / "protocol_vectors.txt"


def _vectors(kind: str):
    for line in VECTORS.read_text().splitlines():
        if line.startswith(kind + " "):
            yield [bytes.fromhex(f) if f != "-" else b"" for f in line.split()[1:]]


def test_crc_check_value():
    # CRC catalogue: CRC-16/CCITT-FALSE ("CRC-16/IBM-3740") check = 0x29B1
    assert P.crc16(b"123456789") == 0x29B1
    assert P.crc16_reference(b"123456789") == 0x29B1


@settings(deadline=None)
@given(st.binary(max_size=300))
def test_table_crc_matches_bitwise_reference(data):
    assert P.crc16(data) == P.crc16_reference(data)


def test_shared_vectors():
    n = {"crc": 0, "cobs": 0, "frame": 0}
    for data, crc in _vectors("crc"):
        assert P.crc16(data) == int.from_bytes(crc, "big")
        n["crc"] += 1
    for decoded, encoded in _vectors("cobs"):
        assert P.cobs_encode(decoded) == encoded
        assert P.cobs_decode(encoded) == decoded
        n["cobs"] += 1
    for msg_type, seq, payload, wire in _vectors("frame"):
        assert P.build_frame(msg_type[0], seq[0], payload) == wire
        frames = P.FrameParser().feed(wire)
        assert frames == [P.Frame(msg_type[0], seq[0], payload)]
        n["frame"] += 1
    assert n["crc"] >= 2 and n["cobs"] >= 10 and n["frame"] >= 8


def test_constants_match_the_firmware_header():
    header = (firmware_dir() / "src" / "proto.h").read_text()
    defines = dict(re.findall(r"#define\s+((?:MSG|LEN|ACK|PROTO)_\w+)\s+(\w+)", header))
    checked = 0
    for name, value in defines.items():
        if name in ("PROTO_MAX_ENCODED", "PROTO_MAX_PAYLOAD", "PROTO_HEADER", "PROTO_CRC"):
            continue
        py = name.replace("PROTO_MAX_FRAME", "MAX_FRAME")
        assert getattr(P, py) == int(value, 0), name
        checked += 1
    bits = dict(re.findall(r"#define\s+ST_(\w+)\s+\(1u << (\d+)\)", header))
    assert {int(b): n.lower() for n, b in bits.items()} == P.STATUS_BITS
    assert checked >= 20


def test_payload_offsets_are_the_firmware_headers():
    # proto.h's TEL_* and INFO_* offsets are the one layout; fw_core.c writes through them
    header = (firmware_dir() / "src" / "proto.h").read_text()
    for prefix, fields, length in (("TEL", P.TELEMETRY_FIELDS, P.LEN_TELEMETRY),
                                   ("INFO", P.INFO_FIELDS, P.LEN_INFO)):
        offsets = {name: int(v) for name, v in
                   re.findall(rf"#define\s+{prefix}_(\w+)\s+(\d+)", header)}
        assert offsets == P.field_offsets(fields), prefix
        assert sum(struct.calcsize("<" + code) for _, code in fields) == length


def test_telemetry_vector_decodes_to_its_fields():
    (msg_type, seq, payload, wire), = [v for v in _vectors("frame") if v[0] == b"\x81"]
    t = P.decode_message(P.FrameParser().feed(wire)[0])
    assert isinstance(t, P.Telemetry)
    assert t.tick_ms == 123456 and t.seq == 42
    np.testing.assert_allclose(t.measured_pa, [689.0e3, -0.5e3, 0.0])
    assert t.flags == ("host_seen", "venting")
    assert t.stick == (512, 511)
    assert t.tx_dropped == 7


def test_setpoint_encoding_refuses_what_the_wire_cannot_carry():
    assert struct.unpack("<3H", P.encode_setpoints([689.4e3, 0, 827e3])) == (6894, 0, 8270)
    with pytest.raises(P.ProtocolError, match="kPa"):
        P.encode_setpoints([-1e3, 0, 0])
    with pytest.raises(P.ProtocolError, match="kPa"):
        P.encode_setpoints([np.nan, 0, 0])


def test_gains_round_trip_through_fixed_point():
    g = P.Gains(kp=0.004, ki=0.03, kd=1.5e-5, deadband=0.01)
    wire = g.to_wire()
    assert wire == (102, 197, 384, 10)  # the firmware's defaults (fw_default_gains)
    back = P.Gains.from_wire(*wire)
    # within half a least significant bit of each fixed-point format (1 kHz tick)
    assert abs(back.kp - g.kp) <= 0.5 / 256 / 100
    assert abs(back.ki - g.ki) <= 0.5 / 65536 / 1e-3 / 100
    assert abs(back.kd - g.kd) <= 0.5 / 256 * 1e-3 / 100
    with pytest.raises(P.ProtocolError):
        P.Gains(kp=-1, ki=0, kd=0).to_wire()
    with pytest.raises(P.ProtocolError, match="outside the firmware's range"):
        P.Gains(kp=0.0, ki=0.03, kd=0).to_wire()  # no proportional action: below FW_KP_MIN


def test_gain_limits_are_the_firmwares():
    header = (firmware_dir() / "src" / "fw_core.h").read_text()
    limits = {k.lower(): int(v) for k, v in
              re.findall(r"#define\s+FW_(K[PID]_M(?:AX|IN))\s+(\d+)L", header)}
    for name, (lo, hi) in P.GAIN_LIMITS_WIRE.items():
        assert limits[f"{name}_max"] == hi
        assert limits.get(f"{name}_min", 0) == lo


@settings(max_examples=300, deadline=None)
@given(chunks=st.lists(st.binary(max_size=120), max_size=8))
def test_parser_never_raises_and_counts_everything(chunks):
    parser = P.FrameParser()
    frames = []
    for c in chunks:
        frames += parser.feed(c)
    frames += parser.feed(b"\x00")
    assert parser.ok == len(frames)
    for f in frames:  # anything accepted passed its CRC
        assert len(f.payload) <= P.MAX_PAYLOAD


@settings(max_examples=300, deadline=None)
@given(payload=st.binary(max_size=P.MAX_PAYLOAD), seq=st.integers(0, 255),
       flip=st.integers(0, 8 * 70 - 1), split=st.integers(0, 70))
def test_bit_flips_are_caught_and_split_reads_reassemble(payload, seq, flip, split):
    wire = P.build_frame(P.MSG_TELEMETRY, seq, payload)
    parser = P.FrameParser()
    # split anywhere: the stream reassembles
    assert parser.feed(wire[:split]) + parser.feed(wire[split:]) == [
        P.Frame(P.MSG_TELEMETRY, seq, payload)]
    i = flip // 8
    assume(i < len(wire) - 1)  # a flip in the frame, not in its trailing delimiter
    bad = bytearray(wire)
    bad[i] ^= 1 << (flip % 8)
    got = parser.feed(bytes(bad) + b"\x00")
    # CRC-16 detects every single-bit error in frames this short
    assert got == []
    assert parser.errors >= 1


def test_oversized_and_truncated_frames_are_counted():
    parser = P.FrameParser()
    assert parser.feed(b"\x07" * 500 + b"\x00") == []
    assert parser.frame_errors == 1
    wire = P.build_frame(P.MSG_HEARTBEAT, 1)
    assert parser.feed(wire[:3] + b"\x00") == []
    assert parser.errors == 2
    assert parser.feed(wire) == [P.Frame(P.MSG_HEARTBEAT, 1, b"")]
