"""Back-ends that talk to the firmware over the serial link: a real board, or simavr.

:class:`LinkedBackend` turns the :class:`~softcath.hardware.backend.PressureBackend`
calls into protocol frames on a :class:`~softcath.hardware.serial_link.SerialLink`
and reads the state back from telemetry. :class:`SerialBackend` is the real
board (``serial:/dev/ttyACM0``); ``softcath.hardware.simavr`` subclasses
:class:`LinkedBackend` for the co-simulation.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from ..design import EndEffectorDesign
from ..errors import BackendError, InputError
from . import protocol as P
from .backend import BackendState, PressureBackend, clamp_setpoints
from .serial_link import DEFAULT_BAUD, SerialLink

__all__ = ["LinkedBackend", "SerialBackend", "FAULT_FLAGS", "open_serial"]

#: Telemetry status flags that mean "something is wrong" (BackendState.faults).
FAULT_FLAGS = ("estop", "watchdog", "overpressure", "sensor", "overrun", "wdt_reset")


class LinkedBackend(PressureBackend):
    """A pressure back-end whose device is the softcath firmware behind a serial link."""

    name = "linked"

    def __init__(self, design: EndEffectorDesign, link: SerialLink, *,
                 pump: Callable[[], None] | None = None) -> None:
        super().__init__(design)
        self.link = link
        self._pump = pump
        self._sent = np.zeros(3)
        self.info: P.Info | None = None

    def _hello(self, attempts: int = 1, every_s: float = 0.25) -> P.Info:
        last: BackendError | None = None
        for _ in range(attempts):
            self.link.send(P.MSG_HELLO)
            try:
                self.info = self.link.wait_info(every_s, pump=self._pump)
                return self.info
            except BackendError as exc:
                last = exc
        assert last is not None
        raise BackendError(f"the device on {self.link.port!r} did not answer: {last}")

    def request(self, msg_type: int, payload: bytes = b"", timeout_s: float = 0.5) -> P.Ack:
        """Send one frame and wait for its :class:`~softcath.hardware.protocol.Ack`."""
        return self.link.request(msg_type, payload, timeout_s, pump=self._pump)

    # -- PressureBackend
    def set_pressures(self, pressures_pa) -> np.ndarray:
        """Clamp on the host, then stream (no ACK: a control loop sends at its own rate).

        What the firmware holds comes back in every telemetry frame
        (:meth:`read`); :meth:`request` with ``MSG_SETPOINT`` waits for an ACK.
        """
        sent = clamp_setpoints(self.design, pressures_pa)
        self.link.send(P.MSG_SETPOINT_STREAM, P.encode_setpoints(sent))
        self._sent = sent
        return sent.copy()

    def read(self) -> BackendState:
        t = self.link.latest
        if t is None:
            return BackendState(time_s=0.0, setpoints_pa=self._sent.copy(),
                                measured_pa=np.full(3, np.nan), link_ok=False)
        faults = tuple(f for f in t.flags if f in FAULT_FLAGS) + t.faults
        return BackendState(time_s=t.tick_ms / 1e3, setpoints_pa=t.setpoints_pa.copy(),
                            measured_pa=t.measured_pa.copy(), link_ok=self.link_ok,
                            estop="estop" in t.flags, faults=faults)

    @property
    def link_ok(self) -> bool:
        return self.link.link_ok

    def estop(self) -> None:
        ack = self.request(P.MSG_ESTOP)
        if ack.result != P.ACK_OK:
            raise BackendError(f"E-stop answered {ack.result_name}")
        self._sent = np.zeros(3)

    def reset(self) -> None:
        ack = self.request(P.MSG_RESET)
        if ack.result != P.ACK_OK:
            raise BackendError(f"reset answered {ack.result_name}")
        self._sent = np.zeros(3)

    def heartbeat(self) -> None:
        self.link.heartbeat()

    # -- beyond the interface
    def stick(self) -> tuple[int, int] | None:
        """The board's thumb-stick as the paper reads it: x, y from -512 to +511.

        Section 5.2: "From the thumb-stick, we get analog signals ranging from
        -512 to +512"; here the 10-bit code minus 512 (centre at 2.5 V).
        ``None`` before the first telemetry frame.
        """
        t = self.link.latest
        if t is None:
            return None
        return t.stick[0] - 512, t.stick[1] - 512

    def set_gains(self, gains: P.Gains, muscle: int | None = None) -> P.Ack:
        ack = self.request(P.MSG_GAINS, P.encode_gains(gains, muscle))
        if ack.result != P.ACK_OK:
            raise BackendError(f"gains refused by the firmware ({ack.result_name})")
        return ack

    def set_telemetry_period(self, period_ms: int) -> P.Ack:
        return self.request(P.MSG_CONFIG, P.encode_config(period_ms))

    def close(self) -> None:
        self.link.close()


class SerialBackend(LinkedBackend):
    """The real board on a serial port (``serial:/dev/ttyACM0``).

    Opening an Arduino Mega's port resets it (DTR) and its bootloader waits
    about a second before the firmware starts, so the HELLO is repeated for
    up to ``boot_wait_s``. A heartbeat thread keeps the firmware's watchdog
    fed while this process and the link are alive (``heartbeat_s=None``
    turns it off; then every set-point or :meth:`heartbeat` must come within
    240 ms).
    """

    name = "serial"

    def __init__(self, design: EndEffectorDesign, port: str, *, baudrate: int = DEFAULT_BAUD,
                 heartbeat_s: float | None = 0.05, boot_wait_s: float = 3.0,
                 timeout_s: float = 0.5, serial_factory=None) -> None:
        link = SerialLink(port, baudrate=baudrate, heartbeat_s=heartbeat_s, timeout_s=timeout_s,
                          serial_factory=serial_factory)
        super().__init__(design, link)
        try:
            self._hello(attempts=max(1, int(boot_wait_s / 0.25)))
        except BackendError:
            link.close()
            raise
        self._opened_at = time.monotonic()


def open_serial(design: EndEffectorDesign, arg: str) -> SerialBackend:
    """The ``serial:PORT`` back-end of :func:`~softcath.hardware.backend.open_backend`."""
    if not arg:
        raise InputError("the serial back-end needs a port: serial:/dev/ttyACM0")
    return SerialBackend(design, arg)
