"""Back-ends that talk to the firmware over the serial link: a real board, or simavr.

:class:`LinkedBackend` turns the :class:`~softcath.hardware.backend.PressureBackend`
calls into protocol frames on a :class:`~softcath.hardware.serial_link.SerialLink`
and reads the state back from telemetry. :class:`SerialBackend` is the real
board (``serial:/dev/ttyACM0``); ``softcath.hardware.simavr`` subclasses
:class:`LinkedBackend` for the co-simulation.

Two safety rules live here (docs/hardware.md, "Safety rules"):

- **An E-stop is a state the host asserts**, not a message: :meth:`LinkedBackend.estop`
  sends ``MSG_ESTOP`` and resends it every ``ESTOP_RESEND_S`` until the
  firmware's telemetry reports the E-stop latched and every valve venting,
  and from then on re-asserts it whenever the telemetry stops saying so (a
  reboot, a reset from elsewhere), until :meth:`LinkedBackend.reset`. A lost
  or corrupted frame costs one resend, never the E-stop.
- **Only the control loop feeds the firmware's watchdog** once anything is
  pressurised: frames go out when the loop calls :meth:`set_pressures` or
  :meth:`heartbeat`, from its tick, so a stalled or dead loop lets the
  firmware vent 240 ms after its last tick. Only while every set-point sent
  since opening (or since the last reset or E-stop) is zero -- nothing to
  vent -- does the back-end send heartbeats by itself, so that a back-end
  opened before its loop starts (tables to build, a page to serve) does not
  trip the watchdog for nothing.

:meth:`LinkedBackend.read` reports what the firmware's telemetry says (set-points
in force, measured pressures, E-stop latched), never what the host sent.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable

import numpy as np

from ..design import EndEffectorDesign
from ..errors import BackendError, InputError
from ..units import MS
from . import protocol as P
from .backend import BackendState, PressureBackend, clamp_setpoints
from .serial_link import DEFAULT_BAUD, SerialLink

__all__ = ["LinkedBackend", "SerialBackend", "FAULT_FLAGS", "open_serial", "ESTOP_RESEND_S",
           "ESTOP_WAIT_S"]

#: Telemetry status flags that mean "something is wrong" (BackendState.faults).
FAULT_FLAGS = ("estop", "watchdog", "overpressure", "sensor", "overrun", "wdt_reset")
#: An unconfirmed E-stop is sent again this often, s (two telemetry periods).
ESTOP_RESEND_S = 0.02
#: :meth:`LinkedBackend.estop` waits this long for the firmware to confirm, s;
#: then it returns and the assertion goes on (``estop_unconfirmed`` in the faults).
ESTOP_WAIT_S = 0.3
#: No frame from the device for this long and it counts as quiet (rebooting,
#: maybe in its bootloader): ten telemetry periods, so that a busy host or a USB
#: adapter's latency timer (16 ms on FTDI) is not taken for a reboot.
QUIET_S = 0.1
#: How often the keeper thread checks an asserted E-stop, s.
_KEEP_PERIOD_S = 0.005
#: Heartbeat period while nothing is pressurised, s (the firmware's timeout is 240 ms).
IDLE_HEARTBEAT_S = 0.05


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
        self._resets_acked = link.device_resets
        self._vent_wanted = False
        self._estop_sent_at = -math.inf
        self._idle_beat_at = -math.inf
        self.estop_frames = 0  #: E-stop frames sent since this back-end was opened
        self.keeper_error: str | None = None
        self._keeper_stop = threading.Event()
        self._keeper: threading.Thread | None = None
        if pump is None:  # with a pump (lockstep) the pump's owner calls _assert_vent
            self._keeper = threading.Thread(target=self._keep, name="softcath-estop-keeper",
                                            daemon=True)
            self._keeper.start()

    def _connect(self, boot_wait_s: float, attempts: int = 4) -> P.Info:
        """Wait for the firmware's hello without sending a byte, then greet it.

        Opening a Mega's port resets it into its bootloader, which stays as
        long as bytes keep coming (each restarts its timeout) and would take
        a frame for a command. The firmware announces itself (MSG_BOOT) every 100 ms
        until a host speaks, so the host listens first, for up to
        ``boot_wait_s``; a firmware that heard a host before (no reset on
        open) does not announce, and then HELLO asks. Either way HELLO
        follows, after a lone delimiter that ends any half frame.
        """
        try:
            self.link.wait_info(boot_wait_s, pump=self._pump)
            self.announced = True
        except BackendError:
            self.announced = False
        self.link.send_raw(b"\x00")
        try:
            return self._hello(attempts)
        except BackendError as exc:
            raise BackendError(f"{exc}; waited {boot_wait_s:g} s for the firmware's hello "
                               "after opening the port (is softcath's firmware flashed, at "
                               "this baud rate?)") from None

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

    # -- the E-stop as an asserted state
    def _now(self) -> float:
        """The clock E-stop resends are timed on (simulated time in lockstep)."""
        return time.monotonic()

    def _last_heard(self) -> float:
        """When the device last sent a frame, on the :meth:`_now` clock."""
        return self.link.last_frame_at

    def device_quiet(self) -> bool:
        """No frame from the device for ``QUIET_S`` (telemetry comes every 10 ms).

        Then it may be rebooting through its bootloader, which every byte
        keeps running: no set-point or heartbeat is sent until the firmware
        speaks again (an asserted E-stop still is).
        """
        return self._now() - self._last_heard() > QUIET_S

    @property
    def device_reset_pending(self) -> bool:
        """The board rebooted (watchdog, brown-out, a reset) since the operator's last reset."""
        return self.link.device_resets != self._resets_acked

    def vent_confirmed(self) -> bool:
        """The firmware's fresh telemetry says: E-stop latched, every valve venting."""
        t = self.link.latest
        return (t is not None and self.link.link_ok and "estop" in t.flags
                and "venting" in t.flags)

    def _assert_vent(self) -> None:
        """While an E-stop is wanted and unconfirmed, (re)send it, at most every ESTOP_RESEND_S."""
        # resent to a quiet board too: a dead receive line must not cancel an
        # E-stop (a rebooting board then stays in its bootloader, vented)
        if not self._vent_wanted or self.vent_confirmed():
            return
        now = self._now()
        if now - self._estop_sent_at < ESTOP_RESEND_S:
            return
        self._estop_sent_at = now
        try:
            self.link.send(P.MSG_ESTOP)
            self.estop_frames += 1
        except BackendError as exc:  # the port is reconnecting: the next round retries
            self.keeper_error = str(exc)

    def _keep(self) -> None:
        while not self._keeper_stop.wait(_KEEP_PERIOD_S):
            try:
                self._assert_vent()
                self._idle_heartbeat()
            except Exception as exc:  # noqa: BLE001 - the keeper of the E-stop must not die
                self.keeper_error = f"{type(exc).__name__}: {exc}"

    def _idle_heartbeat(self) -> None:
        """Keep the link alive while nothing is pressurised (see the module docstring)."""
        # nothing before the device has spoken on this port: it may be the
        # bootloader, which every byte keeps from starting the firmware
        if self._vent_wanted or np.any(self._sent) or not self.link.is_open \
                or not self.link.heard or self.device_quiet():
            return
        now = self._now()
        if now - self._idle_beat_at >= IDLE_HEARTBEAT_S:
            self._idle_beat_at = now
            self.link.heartbeat()

    # -- PressureBackend
    def set_pressures(self, pressures_pa) -> np.ndarray:
        """Clamp on the host, then stream (no ACK: a control loop sends at its own rate).

        What the firmware holds comes back in every telemetry frame
        (:meth:`read`); :meth:`request` with ``MSG_SETPOINT`` waits for an ACK.
        While an E-stop is asserted nothing is sent (zeros are returned).
        """
        sent = clamp_setpoints(self.design, pressures_pa)
        if self._vent_wanted or self.device_quiet():
            return np.zeros(3)
        if self.device_reset_pending:
            # the board rebooted: hold every muscle vented (zeros keep its
            # watchdog fed) until the operator resets
            sent = np.zeros(3)
        self.link.send(P.MSG_SETPOINT_STREAM, P.encode_setpoints(sent))
        self._sent = sent
        return sent.copy()

    def read(self) -> BackendState:
        """The firmware's own account; ``estop_unconfirmed`` until an E-stop is confirmed."""
        t = self.link.latest
        pending = ("estop_unconfirmed",) if self._vent_wanted and not self.vent_confirmed() \
            else ()
        if self.device_reset_pending:
            pending += ("device_reset",)
        if t is None:
            return BackendState(time_s=0.0, setpoints_pa=np.full(3, np.nan),
                                measured_pa=np.full(3, np.nan), link_ok=False, faults=pending)
        faults = tuple(f for f in t.flags if f in FAULT_FLAGS) + t.faults + pending
        return BackendState(time_s=t.tick_ms * MS, setpoints_pa=t.setpoints_pa.copy(),
                            measured_pa=t.measured_pa.copy(), link_ok=self.link_ok,
                            estop="estop" in t.flags, faults=faults)

    @property
    def link_ok(self) -> bool:
        return self.link.link_ok

    def estop(self, wait_s: float = ESTOP_WAIT_S) -> None:
        """Assert the E-stop until :meth:`reset`; wait up to ``wait_s`` for the firmware to confirm.

        Never raises for a lost frame or a link that is down: the assertion
        goes on (resent every ``ESTOP_RESEND_S``, re-checked against every
        telemetry frame) and :meth:`read` says ``estop_unconfirmed`` until the
        firmware reports the vent.
        """
        self._vent_wanted = True
        self._sent = np.zeros(3)
        self._estop_sent_at = -math.inf
        deadline = self._now() + wait_s
        while True:
            self._assert_vent()
            if self.vent_confirmed() or self._now() >= deadline:
                return
            if self._pump is not None:
                self._pump()
            else:
                time.sleep(0.002)

    def reset(self, attempts: int = 3) -> None:
        """Stop asserting the E-stop, then clear the firmware's latched faults (retried)."""
        self._vent_wanted = False
        last: BackendError | None = None
        for _ in range(attempts):
            try:
                ack = self.request(P.MSG_RESET)
            except BackendError as exc:  # a lost frame or reply: ask again
                last = exc
                continue
            if ack.result != P.ACK_OK:
                raise BackendError(f"reset answered {ack.result_name}")
            self._sent = np.zeros(3)
            self._resets_acked = self.link.device_resets
            return
        raise BackendError(f"the firmware did not acknowledge the reset: {last}")

    def heartbeat(self) -> None:
        """The control loop's tick is alive: feeds the firmware's watchdog (not a quiet device's
        bootloader)."""
        if not self.device_quiet():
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
        self._keeper_stop.set()
        if self._keeper is not None:
            self._keeper.join(timeout=1.0)
        self.link.close()


class SerialBackend(LinkedBackend):
    """The real board on a serial port (``serial:/dev/ttyACM0``).

    Opening an Arduino Mega's port resets it (DTR) and its bootloader waits
    about a second before the firmware starts, so the HELLO is repeated for
    up to ``boot_wait_s``. The firmware vents unless a set-point or
    :meth:`heartbeat` comes from the control loop at least every 240 ms.
    """

    name = "serial"

    def __init__(self, design: EndEffectorDesign, port: str, *, baudrate: int = DEFAULT_BAUD,
                 boot_wait_s: float = 3.0, timeout_s: float = 0.5,
                 serial_factory=None) -> None:
        link = SerialLink(port, baudrate=baudrate, timeout_s=timeout_s,
                          serial_factory=serial_factory)
        super().__init__(design, link)
        try:
            self._connect(boot_wait_s)
        except BackendError:
            self.close()
            raise
        self._opened_at = time.monotonic()


def open_serial(design: EndEffectorDesign, arg: str) -> SerialBackend:
    """The ``serial:PORT`` back-end of :func:`~softcath.hardware.backend.open_backend`;
    ``serial:PORT@115200`` for firmware built with the fallback link rate."""
    port, _, rate = arg.partition("@")
    if not port:
        raise InputError("the serial back-end needs a port: serial:/dev/ttyACM0")
    baud = DEFAULT_BAUD
    if rate:
        if rate not in ("500000", "115200"):
            raise InputError(f"link rate {rate!r} in serial:{arg}: the firmware offers 500000 "
                             "(default) or 115200 (built with make BAUD=115200)")
        baud = int(rate)
    return SerialBackend(design, port, baudrate=baud)
