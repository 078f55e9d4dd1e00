"""Flashing the firmware through the Arduino Mega 2560's own bootloader, on a board or in simavr.

A Mega 2560 leaves the factory with the stk500v2 bootloader in its 8 KiB boot
section (byte 0x3E000) and the high fuse's BOOTRST set, so every reset starts
the bootloader. It speaks STK500v2 at 115200 baud for about a second, then
starts the application; opening the USB serial port resets the board (DTR),
which is how avrdude's ``wiring`` programmer reaches it. :func:`flash` runs
avrdude that way (write, then read back and compare).

:class:`SimulatedMega` is such a board in simavr: the stock bootloader hex
(Debian's ``arduino-core-avr``) in the boot section, the core starting there
at every reset, an empty application flash, USART0 on a pty, and a reset
whenever a program opens the pty, as DTR does. avrdude programs it exactly as
it would the board, and the flash the bootloader wrote (by SPM) is saved;
:func:`run_hil_flash` boots that image in lockstep and runs the
hardware-in-the-loop step on it.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import BackendError, InputError
from ..units import KPA, MS
from .firmware import artifact, build_dir, ensure_built, firmware_dir, toolchain_missing
from .plant import PneumaticPlant

__all__ = ["FlashResult", "SimulatedMega", "flash", "avrdude_command", "find_bootloader",
           "firmware_hex", "read_intel_hex", "run_hil_flash", "BOOTLOADER_ADDRESS",
           "BOOTLOADER_BAUD", "DEFAULT_BAUD", "FALLBACK_BAUD"]

#: Where the Mega 2560's boot section starts (8 KiB below the end of 256 KiB of flash).
BOOTLOADER_ADDRESS = 0x3E000
#: The stock bootloader's rate (its source: BAUDRATE 115200).
BOOTLOADER_BAUD = 115200
#: The firmware's link rates: 500 000 baud (exact at 16 MHz) and the fallback.
DEFAULT_BAUD = 500_000
FALLBACK_BAUD = 115_200
#: Debian's arduino-core-avr installs the stock bootloader here.
_BOOTLOADER_CANDIDATES = (
    "/usr/share/arduino/hardware/arduino/avr/bootloaders/stk500v2/stk500boot_v2_mega2560.hex",
)


def find_bootloader() -> Path:
    """The Mega 2560's stock bootloader hex (``SOFTCATH_BOOTLOADER_HEX`` overrides)."""
    env = os.environ.get("SOFTCATH_BOOTLOADER_HEX")
    for cand in ([env] if env else []) + list(_BOOTLOADER_CANDIDATES):
        if cand and Path(cand).is_file():
            return Path(cand)
    raise BackendError("the Arduino Mega 2560 bootloader (stk500boot_v2_mega2560.hex) is not "
                       "installed: apt-get install arduino-core-avr (scripts/setup-system.sh), "
                       "or set SOFTCATH_BOOTLOADER_HEX to its path")


def avrdude_missing() -> str | None:
    if shutil.which("avrdude") is None:
        return "avrdude is not installed (apt-get install avrdude; scripts/setup-system.sh)"
    return None


def firmware_hex(baud: int = DEFAULT_BAUD) -> Path:
    """Build (if needed) and return the firmware hex for a link rate (500 000 or 115 200)."""
    if baud not in (DEFAULT_BAUD, FALLBACK_BAUD):
        raise BackendError(f"link rate {baud} baud is not offered; use {DEFAULT_BAUD} or "
                           f"{FALLBACK_BAUD}")
    ensure_built()
    if baud == DEFAULT_BAUD:
        return artifact("hex")
    why = toolchain_missing()
    if why is not None:
        raise BackendError(f"building the {baud}-baud firmware needs the AVR toolchain: {why}")
    out = Path(f"{build_dir()}-{baud}")
    proc = subprocess.run(["make", "-s", "-C", str(firmware_dir()), f"BAUD={baud}",
                           f"BUILD={out}", "firmware"], capture_output=True, text=True)
    if proc.returncode != 0:
        raise BackendError("building the firmware failed:\n" + proc.stdout + proc.stderr)
    return out / "softcath.hex"


def read_intel_hex(path) -> dict[int, int]:
    """Address -> byte of an Intel hex file (data, extended segment and linear address records)."""
    data: dict[int, int] = {}
    base = 0
    for n, line in enumerate(Path(path).read_text().splitlines(), 1):
        line = line.strip()
        if not line:
            continue
        if not line.startswith(":"):
            raise BackendError(f"{path}:{n}: not an Intel hex record")
        raw = bytes.fromhex(line[1:])
        if sum(raw) & 0xFF:
            raise BackendError(f"{path}:{n}: bad checksum")
        count, addr, kind = raw[0], int.from_bytes(raw[1:3], "big"), raw[3]
        payload = raw[4:4 + count]
        if kind == 0:
            for i, b in enumerate(payload):
                data[base + addr + i] = b
        elif kind == 1:
            break
        elif kind == 2:
            base = int.from_bytes(payload, "big") << 4
        elif kind == 4:
            base = int.from_bytes(payload, "big") << 16
    return data


def avrdude_command(port: str, hex_path, *, verify: bool = True) -> list[str]:
    """avrdude through the stock bootloader: ``-c wiring`` toggles DTR to reset the board,
    ``-D`` because the bootloader erases each page as it writes it."""
    cmd = ["avrdude", "-c", "wiring", "-p", "m2560", "-P", str(port),
           "-b", str(BOOTLOADER_BAUD), "-D", "-U", f"flash:w:{hex_path}:i"]
    if not verify:
        cmd.insert(1, "-V")
    return cmd


@dataclass
class FlashResult:
    """What avrdude did: bytes written and verified (read back and compared)."""

    port: str
    hex_path: str
    flashed_bytes: int
    verified_bytes: int
    verify_ok: bool
    seconds: float
    log: str = field(repr=False, default="")

    def to_dict(self) -> dict:
        return {"port": self.port, "hex": self.hex_path, "flashed_bytes": self.flashed_bytes,
                "verified_bytes": self.verified_bytes, "verify_ok": self.verify_ok,
                "flash_s": self.seconds}


def flash(port: str, hex_path, *, timeout_s: float = 180.0) -> FlashResult:
    """Write ``hex_path`` through the bootloader on ``port`` with avrdude, and verify it.

    Raises :class:`BackendError` with the end of avrdude's log when it fails.
    """
    why = avrdude_missing()
    if why is not None:
        raise BackendError(why)
    if not Path(port).exists():
        raise InputError(f"serial port {port} does not exist; is the board plugged in? "
                         "(ls /dev/ttyACM* /dev/ttyUSB*)")
    t0 = time.monotonic()
    try:
        proc = subprocess.run(avrdude_command(port, hex_path), stdout=subprocess.PIPE,
                              stderr=subprocess.STDOUT, text=True, timeout=timeout_s)
    except subprocess.TimeoutExpired as exc:
        out = exc.stdout.decode(errors="replace") if isinstance(exc.stdout, bytes) else ""
        raise BackendError(f"avrdude did not finish within {timeout_s:g} s on {port}; its log "
                           f"ends: {out[-600:].strip()}") from None
    seconds = time.monotonic() - t0
    log = proc.stdout
    written = re.findall(r"(\d+) bytes of flash written", log)
    verified = re.findall(r"(\d+) bytes of flash verified", log)
    if proc.returncode != 0 or not written:
        raise BackendError(f"avrdude failed on {port} (exit {proc.returncode}): is it a Mega "
                           f"2560 with its bootloader, and is no other program holding the "
                           f"port? Its log ends: {log[-800:].strip()}")
    nw = int(written[-1])
    nv = int(verified[-1]) if verified else 0
    return FlashResult(str(port), str(hex_path), nw, nv, nv == nw, seconds, log)


class SimulatedMega:
    """A factory-fresh Mega 2560 in simavr, to be flashed over its pty; see the module docstring.

    The plant runs beside it (so the valves are watched during the
    bootloader: :attr:`valve_max` holds the largest fill duty and
    :attr:`bleed_min` the smallest bleed duty seen). :meth:`close` stops it
    and leaves the whole flash in :attr:`image_path`. ``flash_in`` starts
    from an earlier image instead of an empty application section.
    """

    def __init__(self, bootloader=None, *, flash_in=None, period_us: int = 2000) -> None:
        from .simavr import HarnessProcess

        self.bootloader = Path(bootloader) if bootloader else find_bootloader()
        self._dir = tempfile.TemporaryDirectory(prefix="softcath-mega-")
        self.image_path = Path(self._dir.name) / "flash.bin"
        self.plant = PneumaticPlant()
        self.harness = HarnessProcess(boot=str(self.bootloader), flash_in=flash_in,
                                      flash_out=str(self.image_path), auto_reset=True,
                                      paced=1.0, period_us=period_us)
        self.pty = self.harness.pty
        self.valve_max = np.zeros(3)
        self.bleed_min = np.ones(3)
        self.resets = 0
        self.last_state = None
        self._stop = threading.Event()
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name="simulated-mega", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        h = self.harness
        try:
            h.send(self.plant.analog_inputs_mv(), None)
            while not self._stop.is_set():
                st = h.receive()
                self.plant.step(st.fill, st.bleed, h.period_s)
                self.valve_max = np.maximum(self.valve_max, st.fill)
                self.bleed_min = np.minimum(self.bleed_min, st.bleed)
                self.resets = st.resets
                self.last_state = st
                h.send(self.plant.analog_inputs_mv(), None)
        except BaseException as exc:
            if not self._stop.is_set():
                self._error = exc

    def close(self) -> Path:
        """Stop the simulation; returns the path of the saved flash image."""
        self._stop.set()
        self._thread.join(timeout=5.0)
        self.harness.close()
        if self._error is not None:
            raise BackendError(f"the simulated Mega failed: {self._error}")
        if not self.image_path.exists():
            raise BackendError("the simulated Mega saved no flash image; "
                               + self.harness.log_tail())
        return self.image_path

    def cleanup(self) -> None:
        self._dir.cleanup()

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        if not self._stop.is_set():
            try:
                self.close()
            except BackendError:
                pass


def image_matches_hex(image: bytes, hex_data: dict[int, int]) -> bool:
    """Every byte of the hex file is in the flash image at its address."""
    return all(image[a] == b for a, b in hex_data.items())


def run_hil_flash(design, *, baud: int = DEFAULT_BAUD, muscle: str = "R",
                  to_pa: float = 689.4 * KPA, duration_s: float = 1.0, keep_backend: bool = False):
    """Flash the firmware into a simulated factory-fresh Mega through its bootloader, boot the
    image the bootloader wrote, and run the step on it.

    Returns ``(report, backend)``: ``report`` a JSON-ready dict (flash, boot
    and step figures), ``backend`` the lockstep :class:`~softcath.hardware.simavr.SimavrBackend`
    running the flashed image when ``keep_backend`` (the caller closes it),
    else ``None``.
    """
    from .hil import run_step
    from .simavr import SimavrBackend

    for why in (avrdude_missing(),):
        if why is not None:
            raise BackendError(why)
    hex_path = firmware_hex(baud)
    boot = find_bootloader()
    board = SimulatedMega(boot)
    try:
        time.sleep(0.2)  # the board is powered and in its bootloader before avrdude opens it
        result = flash(board.pty, hex_path)
        resets_during_flash = board.resets
        image_path = board.close()
        image = image_path.read_bytes()
        hex_data = read_intel_hex(hex_path)
        boot_data = read_intel_hex(boot)
        report = {"baud": baud, **result.to_dict(),
                  "image_matches_hex": image_matches_hex(image, hex_data),
                  "bootloader_intact": image_matches_hex(image, boot_data),
                  "resets_while_flashing": resets_during_flash,
                  "valves_during_flash": {"fill_max": board.valve_max.tolist(),
                                          "bleed_min": board.bleed_min.tolist()}}
        backend = SimavrBackend(design, boot=str(boot), flash_in=str(image_path))
    finally:
        board.cleanup()
    try:
        t, _, fill, bleed = backend.trace.arrays()
        boot_s = backend.boot_to_hello_s
        report["boot_to_hello_ms"] = None if boot_s is None else boot_s / MS
        report["link_baud"] = backend.last_state.uart_baud
        booting = t <= (boot_s if boot_s is not None else t[-1])
        report["vented_while_booting"] = bool(np.all(fill[booting] <= 0.001)
                                             and np.all(bleed[booting] >= 0.999))
        report["firmware"] = {"protocol": backend.info.proto_version,
                              "version": f"{backend.info.fw_version >> 8}."
                                         f"{backend.info.fw_version & 0xFF}"}
        step = run_step(backend, muscle, to_pa, duration_s=duration_s)
        report["step"] = step.to_dict(trace=False)
    except BaseException:
        backend.close()
        raise
    if keep_backend:
        return report, backend
    backend.close()
    return report, None
