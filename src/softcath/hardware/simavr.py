"""The ``simavr`` back-end: the real firmware ELF in simavr, coupled to the Python plant.

``softcath-harness`` (``harness/softcath_harness.c``, built by
``make -C firmware``) runs ``firmware/build/softcath.elf`` on a simulated
ATmega2560. Its USART0 is a pseudo-terminal that :class:`SimavrBackend`
opens with pyserial through the same :class:`~softcath.hardware.serial_link.SerialLink`
a real board uses. A second channel (a socket pair) carries, every simulated
millisecond, the six valve duties the firmware wrote to its PWM registers
out, and the transducer millivolts of :class:`~softcath.hardware.plant.PneumaticPlant`
back in; the plant integrates in between.

Two ways to run:

- **lockstep** (default for tests and ``softcath hil``): simulated time moves
  only in :meth:`SimavrBackend.advance`, as fast as the machine allows, and
  every byte the host wrote is delivered before the simulation continues, so
  a run is deterministic.
- **paced** (``lockstep=False``, what ``open_backend("simavr")`` gives the
  control loop and the app): a thread keeps the exchange going and the
  harness holds simulated time to the wall clock.
"""

from __future__ import annotations

import math
import socket
import struct
import subprocess
import tempfile
import threading
from dataclasses import dataclass

import numpy as np

from ..design import EndEffectorDesign
from ..errors import BackendError, InputError
from ..units import US
from .firmware import artifact, ensure_built
from .linked import QUIET_S, LinkedBackend
from .plant import PneumaticPlant
from .serial_link import SerialLink

__all__ = ["SimavrBackend", "HarnessProcess", "HarnessState", "Trace", "open_paced"]

_HELLO = struct.Struct("<III64s")
_STATE = struct.Struct("<IIQ6HIIIBBHII")
_CMD = struct.Struct("<I5HHI")
HELLO_MAGIC = 0x31484353
STATE_MAGIC = 0x54415453
CMD_MAGIC = 0x444E4D43
CMD_QUIT = 0x0001
CMD_RESET_EXTERNAL = 0x0002  #: pulse RESET, as a Mega's DTR line does when a port is opened
CMD_RESET_BROWNOUT = 0x0004  #: the supply dipped below the brown-out level and came back
NO_WAIT = 0xFFFFFFFF


@dataclass(frozen=True)
class HarnessState:
    """One STATE record: what the simulated chip did in the last period."""

    period: int
    cycle: int
    fill: np.ndarray          # duties 0-1, R G B
    bleed: np.ndarray
    awake_cycles: int
    uart_tx_total: int
    uart_rx_total: int
    mcu_state: int
    resets: int
    dropped: int
    uart_baud: int            # USART0 rate set in UBRR0/U2X0 (baud)
    pc: int                   # program counter (byte address) at the end of the period


class HarnessProcess:
    """The ``softcath-harness`` subprocess and its control channel."""

    def __init__(self, elf: str | None = None, *, paced: float | None = None,
                 period_us: int = 1000, profile: str | None = None, boot: str | None = None,
                 flash_in: str | None = None, flash_out: str | None = None,
                 auto_reset: bool = False) -> None:
        """``elf`` (default: the built firmware, unless ``boot`` or ``flash_in``
        give the flash instead), ``boot``: a bootloader hex started at every
        reset, ``flash_in``/``flash_out``: whole raw flash images read at start
        and written at exit, ``auto_reset``: reset when a program opens the pty."""
        ensure_built()
        harness = artifact("harness")
        if elf is None and boot is None and flash_in is None:
            elf = str(artifact("elf"))
        self._sock, child = socket.socketpair()
        self._log = tempfile.TemporaryFile()
        args = [str(harness), "--ctl-fd", str(child.fileno()), "--period-us", str(period_us)]
        for flag, value in (("--elf", elf), ("--boot", boot), ("--flash-in", flash_in),
                            ("--flash-out", flash_out)):
            if value is not None:
                args += [flag, str(value)]
        if auto_reset:
            args.append("--auto-reset")
        if paced:
            args += ["--paced", repr(float(paced))]
        if profile:
            args += ["--profile", str(profile)]
        try:
            self.proc = subprocess.Popen(args, pass_fds=(child.fileno(),),
                                         stdin=subprocess.DEVNULL, stdout=self._log,
                                         stderr=self._log)
        finally:
            child.close()
        self._sock.settimeout(10.0)
        magic, self.frequency, self.period_us, pty = _HELLO.unpack(self._recv(_HELLO.size))
        if magic != HELLO_MAGIC:
            self.close()
            raise BackendError(f"softcath-harness spoke an unknown protocol (magic {magic:#x})")
        self.pty = pty.rstrip(b"\0").decode()
        self.period_s = self.period_us * US

    def _recv(self, n: int) -> bytes:
        buf = bytearray()
        while len(buf) < n:
            try:
                chunk = self._sock.recv(n - len(buf))
            except (TimeoutError, OSError) as exc:
                raise BackendError(f"softcath-harness stopped answering: {exc}; "
                                   f"{self.log_tail()}") from None
            if not chunk:
                raise BackendError(f"softcath-harness exited; {self.log_tail()}")
            buf += chunk
        return bytes(buf)

    def log_tail(self, n: int = 400) -> str:
        try:
            self._log.seek(0)
            text = self._log.read().decode(errors="replace")
        except (OSError, ValueError):
            return "(no log)"
        return "its log ends: " + (text[-n:].strip() or "(empty)")

    def send(self, millivolts, host_tx_total: int | None, flags: int = 0) -> None:
        mv = np.clip(np.rint(np.asarray(millivolts, float)), 0, 65535).astype(int)
        rec = _CMD.pack(CMD_MAGIC, *mv.tolist(), flags,
                        NO_WAIT if host_tx_total is None else host_tx_total & 0xFFFFFFFF)
        try:
            self._sock.sendall(rec)
        except OSError as exc:
            raise BackendError(f"softcath-harness is gone: {exc}; {self.log_tail()}") from None

    def receive(self) -> HarnessState:
        v = _STATE.unpack(self._recv(_STATE.size))
        if v[0] != STATE_MAGIC:
            raise BackendError(f"bad STATE record from softcath-harness (magic {v[0]:#x})")
        duty = np.asarray(v[3:9], float) / 65535.0
        return HarnessState(v[1], v[2], duty[:3], duty[3:], *v[9:17])

    def close(self) -> None:
        try:
            self._sock.close()
        except OSError:
            pass
        if self.proc.poll() is None:
            try:
                self.proc.wait(timeout=2.0)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=2.0)
        self._log.close()


@dataclass
class Trace:
    """Per-period record of a lockstep run: plant pressures (Pa) and valve duties."""

    time_s: list
    pressure_pa: list
    fill: list
    bleed: list

    def arrays(self):
        return (np.asarray(self.time_s), np.asarray(self.pressure_pa).reshape(-1, 3),
                np.asarray(self.fill).reshape(-1, 3), np.asarray(self.bleed).reshape(-1, 3))

    def clear(self) -> None:
        self.time_s.clear()
        self.pressure_pa.clear()
        self.fill.clear()
        self.bleed.clear()


class SimavrBackend(LinkedBackend):
    """The firmware in simavr with the pneumatic plant; see the module docstring.

    In lockstep, where no control loop runs, the back-end stands in for one:
    while :attr:`auto_heartbeat` is on it sends a heartbeat every
    ``heartbeat_s`` simulated seconds; tests turn it off to watch the
    firmware's watchdog. Paced, only the caller's :meth:`set_pressures` and
    :meth:`heartbeat` feed the watchdog, as on a board. ``record`` keeps
    the per-millisecond :attr:`trace` (default: in lockstep only, since a
    paced session may run for hours).
    """

    name = "simavr"

    def __init__(self, design: EndEffectorDesign, *, lockstep: bool = True, speed: float = 1.0,
                 plant: PneumaticPlant | None = None, elf: str | None = None,
                 heartbeat_s: float = 0.05, record: bool | None = None,
                 profile: str | None = None, boot: str | None = None,
                 flash_in: str | None = None, boot_wait_s: float = 3.0) -> None:
        self.plant = plant if plant is not None else PneumaticPlant()
        self.lockstep = lockstep
        self.harness = HarnessProcess(elf, paced=None if lockstep else speed, profile=profile,
                                      boot=boot, flash_in=flash_in)
        #: simulated time from power-on to the first byte the firmware sent (its hello)
        self.boot_to_hello_s: float | None = None
        self.time_s = 0.0
        self.auto_heartbeat = True
        self.heartbeat_s = heartbeat_s
        self._next_hb = heartbeat_s
        self.record = lockstep if record is None else bool(record)
        self.trace = Trace([], [], [], [])
        self.awake_cycles = 0
        self.total_cycles = 0
        self.last_state: HarnessState | None = None
        self.last_host_tx_s = 0.0  # simulated time the host's latest bytes were delivered
        self._tx_seen = 0
        self._pending_mv = None
        self._pending_flags = 0
        self._chip_tx_at = 0.0
        self._cycles_per_period = self.harness.frequency * self.harness.period_s
        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._error: BaseException | None = None
        try:
            link = SerialLink(self.harness.pty, reconnect_s=None if lockstep else 0.5)
        except BaseException:
            self.harness.close()
            raise
        # power-up inputs; in lockstep also the link's first byte, so that the
        # chip sees host bytes at the same simulated time in every run
        self.harness.send(self.plant.analog_inputs_mv(), link.tx_bytes if lockstep else None)
        self._tx_seen = link.tx_bytes
        super().__init__(design, link, pump=self._pump_one if lockstep else None)
        self._thread = None
        if not lockstep:
            self._thread = threading.Thread(target=self._run_paced, name="simavr-exchange",
                                            daemon=True)
            self._thread.start()
        try:
            if lockstep:
                self._await_hello(boot_wait_s)
            self._connect(0.0 if lockstep else boot_wait_s, attempts=8)
        except BaseException:
            self.close()
            raise

    def _await_hello(self, boot_wait_s: float) -> None:
        """Lockstep: run, sending nothing, until the firmware's hello has arrived.

        With a bootloader in the boot section that is its wait (about a
        second on a Mega) plus the firmware's start; :attr:`boot_to_hello_s`
        is the simulated time to the first byte the chip sent (the bootloader
        itself says nothing unless spoken to).
        """
        while self.link._info is None:
            if self.time_s >= boot_wait_s:
                raise BackendError(f"no hello from the firmware within {boot_wait_s:g} s of "
                                   "simulated power-on")
            self.advance(self.harness.period_s)
            st = self.last_state
            if self.boot_to_hello_s is None and st is not None and st.uart_tx_total > 0:
                self.boot_to_hello_s = self.time_s - self.harness.period_s

    def reset_chip(self, cause: str = "external") -> None:
        """Lockstep: reset the simulated chip (``external``: the RESET pin, as DTR does
        when a port is opened; ``brownout``: the supply dipped below the BOD level)."""
        flag = {"external": CMD_RESET_EXTERNAL, "brownout": CMD_RESET_BROWNOUT}.get(cause)
        if flag is None:
            raise BackendError(f"unknown reset cause {cause!r}; use external or brownout")
        with self._lock:
            self._pending_flags |= flag

    # -- the exchange
    def _exchange(self) -> HarnessState:
        """One period: release the harness, take its STATE, advance the plant.

        The command that lets the harness simulate the next period is sent
        lazily, at the start of the next exchange: between two calls the
        simulated chip stands still, so what the link has received is exactly
        what the chip had sent by the last STATE, in every run alike.
        """
        if self._pending_mv is not None:
            tx = self.link.tx_bytes
            if tx != self._tx_seen:  # delivered from the start of this period
                self._tx_seen = tx
                self.last_host_tx_s = self.time_s
            self.harness.send(self._pending_mv, tx if self.lockstep else None,
                              self._pending_flags)
            self._pending_mv = None
            self._pending_flags = 0
        st = self.harness.receive()
        dt = self.harness.period_s
        if self.last_state is None or st.uart_tx_total != self.last_state.uart_tx_total:
            self._chip_tx_at = self.time_s + dt
        self.plant.step(st.fill, st.bleed, dt)
        self.time_s += dt
        self.awake_cycles += st.awake_cycles
        self.total_cycles += self._cycles_per_period
        if self.record:
            self.trace.time_s.append(self.time_s)
            self.trace.pressure_pa.extend(self.plant.muscle_pa.tolist())
            self.trace.fill.extend(st.fill.tolist())
            self.trace.bleed.extend(st.bleed.tolist())
        # no heartbeat before the device has spoken: it may be the bootloader
        if self.lockstep and self.auto_heartbeat and self.time_s >= self._next_hb - 1e-9 \
                and self.link.heard and not self.device_quiet():
            self.link.heartbeat()
            self._next_hb = self.time_s + self.heartbeat_s
        if self.lockstep:
            self._assert_vent()  # paced, the keeper thread does it
        self._pending_mv = self.plant.analog_inputs_mv()
        self.last_state = st
        return st

    def _run_paced(self) -> None:
        try:
            while not self._stop.is_set():
                with self._lock:
                    self._exchange()
        except BaseException as exc:  # reported by the next call
            if not self._stop.is_set():
                self._error = exc

    def _now(self) -> float:
        return self.time_s if self.lockstep else super()._now()

    def device_quiet(self) -> bool:
        """On the simulated clock, lockstep or paced: a paced simulation that falls behind
        the wall clock on a busy machine is not a quiet device."""
        return self.time_s - self._chip_tx_at > QUIET_S

    def _pump_one(self) -> None:
        self.advance(self.harness.period_s)

    def advance(self, seconds: float) -> None:
        """Lockstep only: simulate ``seconds`` (whole periods), then let the link catch up."""
        if not self.lockstep:
            raise BackendError("advance() is for lockstep runs; a paced simavr runs by itself")
        n = max(1, round(seconds / self.harness.period_s))
        st = None
        with self._lock:
            for _ in range(n):
                st = self._exchange()
        if st is not None and not self.link.wait_rx_bytes(st.uart_tx_total - st.dropped, 5.0):
            raise BackendError("the serial link did not deliver what the simulated chip sent")

    def check(self) -> None:
        if self._error is not None:
            raise BackendError(f"simavr exchange failed: {self._error}")

    def read(self):
        self.check()
        return super().read()

    @property
    def cpu_load(self) -> float:
        """Share of simulated cycles the core was awake since the last :meth:`reset_load`."""
        return self.awake_cycles / self.total_cycles if self.total_cycles else float("nan")

    def reset_load(self) -> None:
        self.awake_cycles = 0
        self.total_cycles = 0

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        try:
            super().close()
        finally:
            self.harness.close()


def open_paced(design: EndEffectorDesign, arg: str) -> SimavrBackend:
    """The ``simavr`` back-end of :func:`~softcath.hardware.backend.open_backend`: paced.

    ``simavr`` runs in real time; ``simavr:SPEED`` scales it (2 = twice as fast).
    """
    try:
        speed = float(arg) if arg else 1.0
    except ValueError:
        raise InputError(f"simavr speed {arg!r} must be a number (simavr:2 runs twice as "
                         "fast as real time)") from None
    if not (math.isfinite(speed) and 0.05 <= speed <= 20):
        raise InputError(f"simavr speed {arg} is out of range; allowed [0.05, 20]")
    return SimavrBackend(design, lockstep=False, speed=speed)
