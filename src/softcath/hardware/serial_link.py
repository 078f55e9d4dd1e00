"""The host's end of the serial link: pyserial, framing, replies, telemetry, reconnect.

:class:`SerialLink` owns one serial port (a board's USB serial port, or the
pty of the simavr harness — the same code path). A reader thread parses
frames (:mod:`softcath.hardware.protocol`), keeps the latest telemetry and a
history, hands telemetry to subscribers, and matches each :class:`Ack` to the
request that caused it by sequence number. When the port fails it is closed
and reopened every ``reconnect_s`` seconds until :meth:`close`.

Nothing here sends by itself: the firmware's 240 ms watchdog is fed only by
the frames the host's control loop sends (set-points, :meth:`heartbeat`), so
a loop that stalls or dies stops feeding it although this process and the
link are alive (docs/hardware.md, "Safety rules").
"""

from __future__ import annotations

import collections
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

from ..errors import BackendError
from . import protocol as P

__all__ = ["SerialLink", "LinkStats", "DEFAULT_BAUD"]

DEFAULT_BAUD = 500_000  #: the firmware's USART0 rate (firmware/src/fw_core.h)


@dataclass(frozen=True)
class LinkStats:
    """Counters of one link since it was created."""

    tx_frames: int
    tx_bytes: int
    rx_bytes: int
    rx_frames: int
    rx_crc_errors: int
    rx_frame_errors: int
    rx_unknown: int
    reconnects: int
    telemetry_frames: int
    telemetry_gaps: int


def _flip_one_bit(frame: bytes) -> bytes:
    """The frame with one bit of its last CRC byte flipped (never into a delimiter)."""
    out = bytearray(frame)
    out[-2] ^= 0x01 if out[-2] != 0x01 else 0x02
    return bytes(out)


class SerialLink:
    """Framed, sequenced messages over one serial port; see the module docstring."""

    def __init__(self, port: str, *, baudrate: int = DEFAULT_BAUD, timeout_s: float = 0.5,
                 reconnect_s: float | None = 0.5, history: int = 20000,
                 serial_factory: Callable[..., object] | None = None) -> None:
        self.port = port
        self.baudrate = baudrate
        self.timeout_s = timeout_s
        self.reconnect_s = reconnect_s
        self._factory = serial_factory
        self._ser = None
        self._lock = threading.Lock()        # serialises writes and the seq counter
        self._cond = threading.Condition()   # replies and telemetry arrival
        self._seq = 0
        self._replies: dict[int, P.Ack] = {}
        self._info: P.Info | None = None
        self._parser = P.FrameParser()
        self.latest: P.Telemetry | None = None
        self.latest_at = 0.0
        self.history: collections.deque[P.Telemetry] = collections.deque(maxlen=history)
        self._subscribers: list[queue.Queue] = []
        self._stop = threading.Event()
        self.tx_frames = self.tx_bytes = self.rx_bytes = 0
        self.rx_unknown = self.reconnects = self.telemetry_frames = self.telemetry_gaps = 0
        self._last_tel_seq: int | None = None
        self.last_error: str | None = None
        #: reboots of the device noticed (its tick counter restarting, its boot hello)
        self.device_resets = 0
        self.last_frame_at = 0.0  # monotonic time of the last valid frame
        self._open_port()
        self._reader = threading.Thread(target=self._read_loop, name=f"serial-rx {port}",
                                        daemon=True)
        self._reader.start()
        self._corrupt_type: int | None = None

    # -- port
    def _open_port(self) -> None:
        factory = self._factory
        if factory is None:
            import serial  # the 'hardware' extra

            factory = serial.serial_for_url
        try:
            ser = factory(self.port, baudrate=self.baudrate, timeout=0.02, write_timeout=1.0)
        except Exception as exc:  # pyserial raises SerialException / OSError / ValueError
            raise BackendError(f"cannot open serial port {self.port!r}: {exc}") from None
        self._ser = ser
        # The half frame the old port left in our parser would swallow the new
        # port's first frame. Nothing is sent: opening a Mega's port resets it
        # into its bootloader, which must hear nothing (LinkedBackend._connect).
        self._parser.discard_partial()
        self.heard = False  # nothing from the device on this port yet

    def _write_raw(self, data: bytes) -> None:
        ser = self._ser
        if ser is None:
            raise BackendError(f"serial port {self.port!r} is not open (reconnecting)")
        try:
            ser.write(data)
        except Exception as exc:
            self._drop(f"write failed: {exc}", ser)
            raise BackendError(f"writing to {self.port!r} failed: {exc}") from None
        self.tx_bytes += len(data)

    def _drop(self, why: str, failed=None) -> None:
        """Close the port; with ``failed``, only if that is still the open one (a
        thread that failed on an old port must not close its replacement)."""
        if failed is not None and failed is not self._ser:
            return
        self.last_error = why
        ser, self._ser = self._ser, None
        if ser is not None:
            try:
                ser.close()
            except Exception:
                pass

    @property
    def is_open(self) -> bool:
        return self._ser is not None

    @property
    def link_ok(self) -> bool:
        """Port open and telemetry seen within ``timeout_s``."""
        return self.is_open and self.latest is not None and \
            time.monotonic() - self.latest_at <= self.timeout_s

    # -- reading
    def _read_loop(self) -> None:
        while not self._stop.is_set():
            ser = self._ser
            if ser is None:
                if self.reconnect_s is None:
                    return
                if self._stop.wait(self.reconnect_s):
                    return
                try:
                    with self._lock:
                        self._open_port()
                    self.reconnects += 1
                except BackendError as exc:
                    self.last_error = str(exc)
                continue
            try:
                data = ser.read(max(1, ser.in_waiting))
            except Exception as exc:
                if self._stop.is_set():
                    return
                self._drop(f"read failed: {exc}", ser)
                continue
            if data:
                self._dispatch(self._parser.feed(data))
                # counted after dispatch: wait_rx_bytes(n) then means "parsed"
                self.rx_bytes += len(data)

    def _dispatch(self, frames: list[P.Frame]) -> None:
        if frames:
            self.heard = True
            self.last_frame_at = time.monotonic()
        for frame in frames:
            msg = P.decode_message(frame)
            if isinstance(msg, P.Telemetry):
                if self._last_tel_seq is not None and frame.seq != (self._last_tel_seq + 1) & 0xFF:
                    self.telemetry_gaps += 1  # a frame lost or another reply in between
                self._last_tel_seq = frame.seq
                self.telemetry_frames += 1
                if self.latest is not None and msg.tick_ms < self.latest.tick_ms:
                    self.device_resets += 1  # its clock started again: it rebooted
                with self._cond:
                    self.latest = msg
                    self.latest_at = time.monotonic()
                    self.history.append(msg)
                    self._cond.notify_all()
                for q in list(self._subscribers):
                    try:
                        q.put_nowait(msg)
                    except queue.Full:
                        pass
            elif isinstance(msg, P.Ack):
                self._last_tel_seq = frame.seq
                with self._cond:
                    self._replies[msg.host_seq] = msg
                    self._cond.notify_all()
            elif isinstance(msg, P.Info):
                # the boot hello once a session ran: the board rebooted
                if msg.boot and self.latest is not None:
                    self.device_resets += 1
                self._last_tel_seq = frame.seq
                with self._cond:
                    self._info = msg
                    self._cond.notify_all()
            else:
                self.rx_unknown += 1

    def subscribe(self, maxsize: int = 1000) -> queue.Queue:
        """A queue that receives every telemetry frame from now on."""
        q: queue.Queue = queue.Queue(maxsize)
        self._subscribers.append(q)
        return q

    def unsubscribe(self, q: queue.Queue) -> None:
        if q in self._subscribers:
            self._subscribers.remove(q)

    # -- writing
    def send(self, msg_type: int, payload: bytes = b"") -> int:
        """Send one frame; returns its sequence number."""
        with self._lock:
            seq = self._seq
            self._seq = (seq + 1) & 0xFF
            with self._cond:
                self._replies.pop(seq, None)
                if msg_type == P.MSG_HELLO:
                    self._info = None
            frame = P.build_frame(msg_type, seq, payload)
            if self._corrupt_type == msg_type:
                self._corrupt_type = None
                frame = _flip_one_bit(frame)
            self._write_raw(frame)
            self.tx_frames += 1
            return seq

    def corrupt_next(self, msg_type: int) -> None:
        """Fault injection: flip one bit of the next frame of ``msg_type`` on the wire."""
        self._corrupt_type = msg_type

    def send_raw(self, data: bytes) -> None:
        """Write bytes as they are (tests: garbage, hand-made frames)."""
        with self._lock:
            self._write_raw(data)

    def heartbeat(self) -> None:
        self.send(P.MSG_HEARTBEAT)

    def wait_reply(self, seq: int, timeout_s: float | None = None,
                   pump: Callable[[], None] | None = None) -> P.Ack:
        """The :class:`Ack` for frame ``seq``; ``pump`` is called while waiting (lockstep)."""
        return self._wait(lambda: self._replies.get(seq), timeout_s, pump,
                          f"no reply to frame {seq}")

    def wait_info(self, timeout_s: float | None = None,
                  pump: Callable[[], None] | None = None) -> P.Info:
        return self._wait(lambda: self._info, timeout_s, pump, "no answer to HELLO")

    def _wait(self, get, timeout_s, pump, what):
        deadline = time.monotonic() + (self.timeout_s if timeout_s is None else timeout_s)
        while True:
            with self._cond:
                got = get()
                if got is not None:
                    return got
                if pump is None:
                    left = deadline - time.monotonic()
                    if left <= 0:
                        break
                    self._cond.wait(min(left, 0.05))
                    continue
            if time.monotonic() > deadline:
                break
            pump()
        raise BackendError(f"{what} from {self.port!r} within "
                           f"{self.timeout_s if timeout_s is None else timeout_s:g} s")

    def request(self, msg_type: int, payload: bytes = b"", timeout_s: float | None = None,
                pump: Callable[[], None] | None = None) -> P.Ack:
        return self.wait_reply(self.send(msg_type, payload), timeout_s, pump)

    def wait_telemetry(self, newer_than_tick: int = -1, timeout_s: float | None = None
                       ) -> P.Telemetry:
        """The first telemetry with ``tick_ms`` above ``newer_than_tick``."""
        return self._wait(lambda: self.latest if self.latest is not None and
                          self.latest.tick_ms > newer_than_tick else None,
                          timeout_s, None, "no telemetry")

    def wait_rx_bytes(self, count: int, timeout_s: float = 2.0) -> bool:
        """Block until ``count`` bytes have been read and dispatched in total (lockstep sync)."""
        deadline = time.monotonic() + timeout_s
        while self.rx_bytes < count:
            if time.monotonic() > deadline:
                return False
            time.sleep(0.0002)
        return True

    # -- state
    def stats(self) -> LinkStats:
        return LinkStats(self.tx_frames, self.tx_bytes, self.rx_bytes, self._parser.ok,
                         self._parser.crc_errors, self._parser.frame_errors, self.rx_unknown,
                         self.reconnects, self.telemetry_frames, self.telemetry_gaps)

    def close(self) -> None:
        self._stop.set()
        self._drop("closed")
        self._reader.join(timeout=1.0)

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()
