"""The softcath wire protocol, host side (the firmware side is ``firmware/src/proto.h``).

A frame on the wire is ``COBS(type | seq | payload | crc16) 0x00``:

- COBS (consistent overhead byte stuffing, Cheshire & Baker 1999) removes
  every zero byte, so ``0x00`` always ends a frame and a receiver finds the
  next frame after any garbage.
- CRC-16/CCITT-FALSE (polynomial 0x1021, initial value 0xFFFF, no
  reflection; check value 0x29B1 for ``b"123456789"``) over type, seq and
  payload, little-endian after it.
- ``seq`` counts frames per sender; the device echoes the host's ``seq`` in
  each :class:`Ack`.

Pressures travel as gauge pressure in 0.1 kPa (``dkPa``), duties in permille;
this module converts to and from SI (Pa, fractions) so nothing above it sees
wire units. Every constant here mirrors ``proto.h``; a test reads the header
and checks that they agree, and both sides pass ``firmware/test/protocol_vectors.txt``.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass, field

import numpy as np

from ..errors import InputError
from ..units import KPA

__all__ = [
    "PROTO_VERSION", "MAX_FRAME", "MAX_PAYLOAD", "MAX_ENCODED",
    "MSG_SETPOINT", "MSG_GAINS", "MSG_HEARTBEAT", "MSG_ESTOP", "MSG_RESET", "MSG_CONFIG",
    "MSG_HELLO", "MSG_SETPOINT_STREAM", "MSG_TELEMETRY", "MSG_ACK", "MSG_INFO",
    "MSG_BOOT",
    "ACK_OK", "ACK_CLAMPED", "ACK_REFUSED", "ACK_BAD_PAYLOAD", "ACK_UNKNOWN", "ACK_NAMES",
    "STATUS_BITS", "GAIN_LIMITS_WIRE", "TELEMETRY_FIELDS", "INFO_FIELDS", "field_offsets",
    "crc16", "crc16_reference", "cobs_encode", "cobs_decode", "build_frame",
    "Frame", "FrameParser", "Telemetry", "Ack", "Info", "Gains", "ProtocolError",
    "encode_setpoints", "encode_gains", "encode_config", "decode_message",
    "pa_to_dkpa", "dkpa_to_pa", "status_names", "fault_names",
]

PROTO_VERSION = 2
MAX_FRAME = 64  #: largest decoded frame: type + seq + payload + crc
HEADER = 2
CRC_LEN = 2
MAX_PAYLOAD = MAX_FRAME - HEADER - CRC_LEN
MAX_ENCODED = MAX_FRAME + 2  #: largest encoded frame without its delimiter

MSG_SETPOINT = 0x01
MSG_GAINS = 0x02
MSG_HEARTBEAT = 0x03
MSG_ESTOP = 0x04
MSG_RESET = 0x05
MSG_CONFIG = 0x06
MSG_HELLO = 0x07
MSG_SETPOINT_STREAM = 0x08  #: as MSG_SETPOINT, without an ACK (streaming hosts)
MSG_TELEMETRY = 0x81
MSG_ACK = 0x82
MSG_INFO = 0x83
MSG_BOOT = 0x84

LEN_SETPOINT = 6
LEN_GAINS = 15
LEN_CONFIG = 1
LEN_CONFIG_TRIP = 3
LEN_ACK = 3
LEN_ACK_SETPOINT = 9
LEN_INFO = 14
LEN_TELEMETRY = 51

ACK_OK = 0
ACK_CLAMPED = 1
ACK_REFUSED = 2
ACK_BAD_PAYLOAD = 3
ACK_UNKNOWN = 4
ACK_NAMES = {ACK_OK: "ok", ACK_CLAMPED: "clamped", ACK_REFUSED: "refused",
             ACK_BAD_PAYLOAD: "bad_payload", ACK_UNKNOWN: "unknown_type"}

#: Telemetry status flags, bit -> name (``ST_*`` in proto.h).
STATUS_BITS = {
    0: "host_seen", 1: "estop", 2: "watchdog", 3: "overpressure", 4: "sensor",
    5: "venting", 6: "clamped", 7: "wdt_reset", 8: "overrun",
}

#: The telemetry payload, field by field: (name in proto.h's TEL_* offsets, struct code).
#: The struct below is built from it, and a test checks its offsets against the header's.
TELEMETRY_FIELDS = (
    ("TICK_MS", "I"), ("P_DKPA", "3h"), ("SP_DKPA", "3H"), ("FILL", "3H"), ("BLEED", "3H"),
    ("STATUS", "H"), ("FAULT_MASK", "B"), ("RX_OK", "H"), ("RX_CRC", "H"), ("RX_FRAME", "H"),
    ("RX_MSG", "H"), ("LAST_SEQ", "B"), ("STICK", "2H"), ("SINCE_HOST", "H"), ("LOAD", "B"),
    ("LOAD_MAX", "B"), ("ADC_FAULTS", "B"), ("TX_DROPPED", "H"),
)
#: The INFO payload the same way (proto.h's INFO_* offsets).
INFO_FIELDS = (
    ("PROTO_VERSION", "B"), ("FW_VERSION", "H"), ("MAX_SETPOINT", "H"), ("OVERPRESSURE", "H"),
    ("HEARTBEAT_MS", "H"), ("TICK_HZ", "H"), ("TELEMETRY_MS", "B"), ("BAUD_DIV100", "H"),
)


def field_offsets(fields) -> dict[str, int]:
    """Byte offset of each field of a packed little-endian layout."""
    out, at = {}, 0
    for name, code in fields:
        out[name] = at
        at += struct.calcsize("<" + code)
    return out


_TELEMETRY = struct.Struct("<" + "".join(code for _, code in TELEMETRY_FIELDS))
_INFO = struct.Struct("<" + "".join(code for _, code in INFO_FIELDS))
_GAINS = struct.Struct("<BiiiH")
assert _TELEMETRY.size == LEN_TELEMETRY and _INFO.size == LEN_INFO and _GAINS.size == LEN_GAINS

DKPA = 100.0  #: pascals per wire unit (0.1 kPa)

#: The gains the firmware accepts, in wire units: (FW_KP_MIN, FW_KP_MAX) etc. of
#: fw_core.h, where docs/firmware.md ("Gain limits") gives how they were chosen.
GAIN_LIMITS_WIRE = {"kp": (26, 256), "ki": (0, 512), "kd": (0, 1536)}


class ProtocolError(InputError):
    """A frame or message that cannot be built as asked (a value out of the wire's range)."""


# --------------------------------------------------------------------------- CRC

def _crc_table() -> list[int]:
    table = []
    for byte in range(256):
        crc = byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else (crc << 1)
        table.append(crc & 0xFFFF)
    return table


_TABLE = _crc_table()


def crc16_reference(data: bytes, crc: int = 0xFFFF) -> int:
    """CRC-16/CCITT-FALSE bit by bit, exactly as ``proto_crc16`` in the firmware."""
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
    return crc


def crc16(data: bytes, crc: int = 0xFFFF) -> int:
    """CRC-16/CCITT-FALSE with a 256-entry table (same result as :func:`crc16_reference`)."""
    table = _TABLE
    for byte in data:
        crc = ((crc << 8) & 0xFFFF) ^ table[(crc >> 8) ^ byte]
    return crc


# --------------------------------------------------------------------------- COBS

def cobs_encode(data: bytes) -> bytes:
    """COBS-encode ``data`` (no delimiter added); canonical, as ``proto_cobs_encode``."""
    out = bytearray()
    block = bytearray()
    n = len(data)
    for i, b in enumerate(data):
        if b == 0:
            out.append(len(block) + 1)
            out += block
            block.clear()
        else:
            block.append(b)
            if len(block) == 254:
                out.append(255)
                out += block
                block.clear()
                if i + 1 == n:  # a full block ends the input: no trailing code byte
                    return bytes(out)
    out.append(len(block) + 1)
    out += block
    return bytes(out)


def cobs_decode(data: bytes) -> bytes | None:
    """Decode COBS ``data`` (no delimiter); ``None`` if it is not valid COBS."""
    out = bytearray()
    i, n = 0, len(data)
    while i < n:
        code = data[i]
        i += 1
        if code == 0 or i + code - 1 > n:
            return None
        chunk = data[i:i + code - 1]
        if 0 in chunk:
            return None
        out += chunk
        i += code - 1
        if code != 0xFF and i < n:
            out.append(0)
    return bytes(out)


def build_frame(msg_type: int, seq: int, payload: bytes = b"") -> bytes:
    """The whole wire frame: COBS(type, seq, payload, crc) followed by 0x00."""
    if len(payload) > MAX_PAYLOAD:
        raise ProtocolError(f"payload of {len(payload)} bytes is longer than the "
                            f"protocol's {MAX_PAYLOAD}")
    raw = bytes((msg_type & 0xFF, seq & 0xFF)) + bytes(payload)
    raw += struct.pack("<H", crc16(raw))
    return cobs_encode(raw) + b"\x00"


# --------------------------------------------------------------------------- parser

@dataclass(frozen=True)
class Frame:
    """One valid frame: its type, sequence number and payload (CRC checked)."""

    type: int
    seq: int
    payload: bytes


@dataclass
class FrameParser:
    """Streaming receiver, the same state machine as ``proto_rx_feed``.

    Bytes go in through :meth:`feed`; valid frames come out. Everything else
    is counted, never raised: ``crc_errors`` (a frame whose CRC does not
    match), ``frame_errors`` (not COBS, shorter than a header and CRC, or
    longer than :data:`MAX_ENCODED`).
    """

    max_encoded: int = MAX_ENCODED
    ok: int = 0
    crc_errors: int = 0
    frame_errors: int = 0
    _buf: bytearray = field(default_factory=bytearray, repr=False)
    _overflow: bool = field(default=False, repr=False)

    def feed(self, data: bytes) -> list[Frame]:
        frames: list[Frame] = []
        buf = self._buf
        start = 0
        while start <= len(data):
            end = data.find(0, start)
            chunk = data[start:] if end < 0 else data[start:end]
            if not self._overflow:
                if len(buf) + len(chunk) > self.max_encoded:
                    self._overflow = True
                    self.frame_errors += 1
                    buf.clear()
                else:
                    buf += chunk
            if end < 0:
                break
            # a delimiter
            if self._overflow or not buf:
                self._overflow = False
                buf.clear()
            else:
                frame = self._finish(bytes(buf))
                buf.clear()
                if frame is not None:
                    frames.append(frame)
            start = end + 1
        return frames

    def _finish(self, encoded: bytes) -> Frame | None:
        raw = cobs_decode(encoded)
        if raw is None or len(raw) < HEADER + CRC_LEN or len(raw) > MAX_FRAME:
            self.frame_errors += 1
            return None
        body, (want,) = raw[:-CRC_LEN], struct.unpack("<H", raw[-CRC_LEN:])
        if crc16(body) != want:
            self.crc_errors += 1
            return None
        self.ok += 1
        return Frame(body[0], body[1], body[2:])

    @property
    def errors(self) -> int:
        return self.crc_errors + self.frame_errors

    def discard_partial(self) -> None:
        """Forget a frame in progress (a new connection starts clean); counters stay."""
        self._buf.clear()
        self._overflow = False


# --------------------------------------------------------------------------- messages

def pa_to_dkpa(pressure_pa) -> np.ndarray:
    """Pa to the wire's 0.1 kPa, rounded; refuses what a u16 cannot carry."""
    p = np.asarray(pressure_pa, dtype=float)
    if not np.all(np.isfinite(p)):
        raise ProtocolError(f"pressure must be finite kPa, got {(p / KPA).tolist()}")
    q = np.rint(p / DKPA)
    if np.any(q < 0) or np.any(q > 0xFFFF):
        raise ProtocolError(f"pressure {(p / KPA).tolist()} kPa is outside the wire's "
                            f"range [0, {0xFFFF / 10:g}] kPa")
    return q.astype(np.int64)


def dkpa_to_pa(value) -> np.ndarray:
    return np.asarray(value, dtype=float) * DKPA


def encode_setpoints(pressures_pa) -> bytes:
    """MSG_SETPOINT payload from three gauge pressures in Pa (not clamped here)."""
    q = pa_to_dkpa(pressures_pa)
    if q.shape != (3,):
        raise ProtocolError(f"need 3 set-points (R, G, B), got shape {q.shape}")
    return struct.pack("<3H", *(int(v) for v in q))


@dataclass(frozen=True)
class Gains:
    """PID gains of one muscle in physical units (the firmware holds fixed point).

    ``kp``: valve duty (fraction) per kPa of error; ``ki``: duty per kPa·s;
    ``kd``: duty per kPa/s of measured-pressure rate; ``deadband``: |duty|
    below which both valves stay shut. The wire form (Q8.8 and Q16.16 at the
    firmware's 1 kHz tick) is in :meth:`to_wire`.
    """

    kp: float
    ki: float
    kd: float
    deadband: float = 0.0

    def to_wire(self, tick_s: float = 1e-3) -> tuple[int, int, int, int]:
        for name in ("kp", "ki", "kd", "deadband"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ProtocolError(f"gain {name} = {v} must be a finite number >= 0")
        # permille per dkPa: duty*1000 per (kPa*10)
        kp = round(self.kp * 100.0 * 256)
        ki = round(self.ki * 100.0 * tick_s * 65536)
        kd = round(self.kd * 100.0 / tick_s * 256)
        db = round(self.deadband * 1000)
        # the firmware's limits (FW_KP_MIN, FW_KP_MAX ... in fw_core.h), in physical units
        back = Gains.from_wire(GAIN_LIMITS_WIRE["kp"][1], GAIN_LIMITS_WIRE["ki"][1],
                               GAIN_LIMITS_WIRE["kd"][1], 0, tick_s)
        low = Gains.from_wire(GAIN_LIMITS_WIRE["kp"][0], 0, 0, 0, tick_s)
        for name, v in (("kp", kp), ("ki", ki), ("kd", kd)):
            lo, hi = GAIN_LIMITS_WIRE[name]
            if not lo <= v <= hi:
                raise ProtocolError(
                    f"gain {name} = {getattr(self, name):g} is outside the firmware's range "
                    f"[{getattr(low, name):.4g}, {getattr(back, name):.4g}] "
                    f"(duty per kPa, per kPa·s, per kPa/s for kp, ki, kd)")
        if db > 1000:
            raise ProtocolError(f"deadband = {self.deadband} must be at most 1 (100 % duty)")
        return kp, ki, kd, db

    @classmethod
    def from_wire(cls, kp: int, ki: int, kd: int, db: int, tick_s: float = 1e-3) -> Gains:
        return cls(kp / 256 / 100.0, ki / 65536 / tick_s / 100.0, kd / 256 * tick_s / 100.0,
                   db / 1000)


def encode_gains(gains: Gains, muscle: int | None = None) -> bytes:
    """MSG_GAINS payload for one muscle (0, 1, 2) or all (``None``)."""
    index = 0xFF if muscle is None else int(muscle)
    if index not in (0, 1, 2, 0xFF):
        raise ProtocolError(f"muscle index {muscle} must be 0, 1, 2 or None (all)")
    return _GAINS.pack(index, *gains.to_wire())


def encode_config(telemetry_period_ms: int, trip_pa: float | None = None) -> bytes:
    """MSG_CONFIG payload; ``trip_pa`` lowers the over-pressure trip (Pa) until RESET.

    The firmware refuses a trip above its built-in one (900 kPa): a bench can
    test the trip below the reservoir's pressure, never raise it.
    """
    if not (isinstance(telemetry_period_ms, int) and 0 <= telemetry_period_ms <= 255):
        raise ProtocolError(f"telemetry period = {telemetry_period_ms} ms must be a whole "
                            "number in [0, 255] ms (0: off)")
    if trip_pa is None:
        return bytes((telemetry_period_ms,))
    if not (math.isfinite(trip_pa) and 1 * KPA <= trip_pa <= 900 * KPA):
        raise ProtocolError(f"over-pressure trip = {trip_pa / KPA:g} kPa must be in "
                            "[1, 900] kPa")
    return struct.pack("<BH", telemetry_period_ms, round(trip_pa / 100.0))


def status_names(status: int) -> tuple[str, ...]:
    return tuple(name for bit, name in STATUS_BITS.items() if status & (1 << bit))


def fault_names(fault_mask: int) -> tuple[str, ...]:
    out = []
    for i, m in enumerate("RGB"):
        if fault_mask & (1 << i):
            out.append(f"sensor_{m}")
    for i, m in enumerate("RGB"):
        if fault_mask & (1 << (i + 3)):
            out.append(f"overpressure_{m}")
    return tuple(out)


@dataclass(frozen=True)
class Telemetry:
    """One telemetry frame, in SI: pressures in Pa, duties as fractions."""

    seq: int
    tick_ms: int
    measured_pa: np.ndarray
    setpoints_pa: np.ndarray
    fill: np.ndarray
    bleed: np.ndarray
    status: int
    fault_mask: int
    rx_ok: int
    rx_crc_errors: int
    rx_frame_errors: int
    rx_msg_errors: int
    last_host_seq: int
    stick: tuple[int, int]
    since_host_ms: int
    tick_load_pct: int
    tick_load_max_pct: int
    adc_fault_count: int
    tx_dropped: int = 0

    @property
    def flags(self) -> tuple[str, ...]:
        return status_names(self.status)

    @property
    def faults(self) -> tuple[str, ...]:
        return fault_names(self.fault_mask)

    @classmethod
    def unpack(cls, seq: int, payload: bytes) -> Telemetry:
        v = _TELEMETRY.unpack(payload)
        return cls(seq=seq, tick_ms=v[0], measured_pa=dkpa_to_pa(v[1:4]),
                   setpoints_pa=dkpa_to_pa(v[4:7]), fill=np.asarray(v[7:10]) / 1000.0,
                   bleed=np.asarray(v[10:13]) / 1000.0, status=v[13], fault_mask=v[14],
                   rx_ok=v[15], rx_crc_errors=v[16], rx_frame_errors=v[17],
                   rx_msg_errors=v[18], last_host_seq=v[19], stick=(v[20], v[21]),
                   since_host_ms=v[22], tick_load_pct=v[23], tick_load_max_pct=v[24],
                   adc_fault_count=v[25], tx_dropped=v[26])


@dataclass(frozen=True)
class Ack:
    """The device's answer to one host frame."""

    seq: int
    host_seq: int
    acked_type: int
    result: int
    accepted_pa: np.ndarray | None = None

    @property
    def result_name(self) -> str:
        return ACK_NAMES.get(self.result, f"code_{self.result}")

    @classmethod
    def unpack(cls, seq: int, payload: bytes) -> Ack:
        host_seq, acked, result = payload[:3]
        accepted = None
        if len(payload) == LEN_ACK_SETPOINT:
            accepted = dkpa_to_pa(struct.unpack("<3H", payload[3:9]))
        return cls(seq, host_seq, acked, result, accepted)


@dataclass(frozen=True)
class Info:
    """The device's description of itself: the answer to MSG_HELLO, or with ``boot`` its
    announcement after a boot (MSG_BOOT, sent until a host speaks)."""

    proto_version: int
    fw_version: int
    max_setpoint_pa: float
    overpressure_pa: float
    heartbeat_timeout_ms: int
    tick_hz: int
    telemetry_period_ms: int
    baud: int
    boot: bool = False

    @classmethod
    def unpack(cls, payload: bytes, boot: bool = False) -> Info:
        v = _INFO.unpack(payload)
        return cls(v[0], v[1], v[2] * DKPA, v[3] * DKPA, v[4], v[5], v[6], v[7] * 100, boot)


def decode_message(frame: Frame) -> Telemetry | Ack | Info | None:
    """The device message in ``frame``, or ``None`` for an unknown type or length."""
    if frame.type == MSG_TELEMETRY and len(frame.payload) == LEN_TELEMETRY:
        return Telemetry.unpack(frame.seq, frame.payload)
    if frame.type == MSG_ACK and len(frame.payload) in (LEN_ACK, LEN_ACK_SETPOINT):
        return Ack.unpack(frame.seq, frame.payload)
    if frame.type in (MSG_INFO, MSG_BOOT) and len(frame.payload) == LEN_INFO:
        return Info.unpack(frame.payload, boot=frame.type == MSG_BOOT)
    return None
