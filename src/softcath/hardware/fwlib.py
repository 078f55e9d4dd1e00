"""The firmware's own logic (``firmware/src/fw_core.c``, ``proto.c``), compiled for the host.

Loaded with ctypes from ``firmware/build/libfwcore.so``, so that the host's
tests can drive the very C code that runs on the ATmega2560 — fuzz its
frame parser, compare its CRC and COBS with :mod:`softcath.hardware.protocol`
— without simavr. :class:`FirmwareCore` allocates one device state and feeds
it bytes and ADC samples.
"""

from __future__ import annotations

import ctypes

import numpy as np

from .firmware import artifact

__all__ = ["FirmwareCore", "load_library", "state_size"]

_LIB = None


def load_library() -> ctypes.CDLL:
    global _LIB
    if _LIB is None:
        lib = ctypes.CDLL(str(artifact("fwcore")))
        u8p = ctypes.POINTER(ctypes.c_uint8)
        lib.proto_crc16.restype = ctypes.c_uint16
        lib.proto_crc16.argtypes = [u8p, ctypes.c_size_t]
        lib.proto_cobs_encode.restype = ctypes.c_int
        lib.proto_cobs_encode.argtypes = [u8p, ctypes.c_size_t, u8p, ctypes.c_size_t]
        lib.proto_cobs_decode.restype = ctypes.c_int
        lib.proto_cobs_decode.argtypes = [u8p, ctypes.c_size_t, u8p, ctypes.c_size_t]
        lib.fw_init.argtypes = [ctypes.c_void_p, ctypes.c_uint8]
        lib.fw_rx_byte.restype = ctypes.c_int
        lib.fw_rx_byte.argtypes = [ctypes.c_void_p, ctypes.c_uint8]
        lib.fw_next_reply.restype = ctypes.c_size_t
        lib.fw_next_reply.argtypes = [ctypes.c_void_p, u8p, ctypes.c_size_t]
        lib.fw_tick.argtypes = [ctypes.c_void_p, ctypes.POINTER(ctypes.c_uint16)]
        lib.fw_telemetry.restype = ctypes.c_size_t
        lib.fw_telemetry.argtypes = [ctypes.c_void_p, u8p, ctypes.c_size_t]
        lib.fw_telemetry_if_due.restype = ctypes.c_size_t
        lib.fw_telemetry_if_due.argtypes = [ctypes.c_void_p, u8p, ctypes.c_size_t]
        _LIB = lib
    return _LIB


def _buf(data: bytes):
    return (ctypes.c_uint8 * max(1, len(data))).from_buffer_copy(data or b"\0")


def state_size(lib: ctypes.CDLL | None = None) -> int:
    """``sizeof(fw_t)`` as the firmware exports it (``fw_state_size``)."""
    lib = lib or load_library()
    return ctypes.c_uint16.in_dll(lib, "fw_state_size").value


class FirmwareCore:
    """One firmware state (``fw_t``) driven from Python; replies come back as wire bytes.

    The firmware queues its replies (``FW_REPLY_QUEUE``) and ``main.c`` sends
    at most ``FW_REPLIES_PER_TICK`` of them per tick; here :meth:`feed`
    drains the queue after every frame, as a host with no tick budget would,
    so a reply is lost only when one write holds more answered frames than
    the queue (counted in the telemetry's ``tx_dropped``).
    """

    def __init__(self) -> None:
        self.lib = load_library()
        self._state = ctypes.create_string_buffer(state_size(self.lib))
        self.lib.fw_init(self._state, 0)
        self._out = (ctypes.c_uint8 * 128)()

    def feed(self, data: bytes) -> bytes:
        """Feed received bytes; returns every reply frame the firmware produced."""
        replies = bytearray()
        for b in data:
            if self.lib.fw_rx_byte(self._state, b):
                replies += self._drain()
        return bytes(replies)

    def _drain(self) -> bytes:
        out = bytearray()
        while n := self.lib.fw_next_reply(self._state, self._out, len(self._out)):
            out += bytes(self._out[:n])
        return bytes(out)

    def tick(self, adc_codes) -> bytes:
        """One control tick with five ADC codes; returns the telemetry frame if one is due."""
        codes = np.asarray(adc_codes, dtype=np.uint16)
        arr = (ctypes.c_uint16 * 5)(*codes.tolist())
        self.lib.fw_tick(self._state, arr)
        n = self.lib.fw_telemetry_if_due(self._state, self._out, len(self._out))
        return bytes(self._out[:n])

    def telemetry(self) -> bytes:
        n = self.lib.fw_telemetry(self._state, self._out, len(self._out))
        return bytes(self._out[:n])

    # the pure functions
    def crc16(self, data: bytes) -> int:
        return self.lib.proto_crc16(_buf(data), len(data))

    def cobs_encode(self, data: bytes) -> bytes | None:
        out = (ctypes.c_uint8 * (len(data) + len(data) // 254 + 2))()
        n = self.lib.proto_cobs_encode(_buf(data), len(data), out, len(out))
        return None if n < 0 else bytes(out[:n])

    def cobs_decode(self, data: bytes) -> bytes | None:
        out = (ctypes.c_uint8 * (len(data) + 1))()
        n = self.lib.proto_cobs_decode(_buf(data), len(data), out, len(out))
        return None if n < 0 else bytes(out[:n])
