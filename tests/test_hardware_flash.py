"""Flashing through the Arduino Mega 2560's real bootloader in simavr, and running that image.

The module's fixture flashes once (avrdude through the stock stk500v2
bootloader on the simulated board's pty, about 10 s); the tests then check
the written image and run the step, watchdog and fault experiments on the
image the bootloader wrote, booted through that bootloader.
"""

from __future__ import annotations

import importlib.util

import pytest

from softcath import PAPER_PROTOTYPE
from softcath.hardware.firmware import toolchain_missing

pytestmark = pytest.mark.simavr


def _missing() -> str | None:
    from softcath.hardware.flash import avrdude_missing, find_bootloader

    why = toolchain_missing() or avrdude_missing()
    if why:
        return why
    if importlib.util.find_spec("serial") is None:
        return "the link needs pyserial: pip install 'softcath[hardware]'"
    try:
        find_bootloader()
    except Exception as exc:  # BackendError naming the package
        return str(exc)
    return None


skip_reason = _missing()
needs_tools = pytest.mark.skipif(skip_reason is not None, reason=str(skip_reason))


@pytest.fixture(scope="module")
def flashed():
    from softcath.hardware.flash import run_hil_flash

    report, backend = run_hil_flash(PAPER_PROTOTYPE, keep_backend=True)
    yield report, backend
    backend.close()


@needs_tools
def test_avrdude_writes_and_verifies_through_the_stock_bootloader(flashed):
    from softcath.hardware.flash import firmware_hex, read_intel_hex

    report, _ = flashed
    hex_bytes = len(read_intel_hex(firmware_hex()))
    assert report["flashed_bytes"] == report["verified_bytes"] == hex_bytes
    assert report["verify_ok"]
    # independent of avrdude's read-back: the flash the bootloader wrote by SPM
    # holds the hex, and the bootloader's own section is untouched
    assert report["image_matches_hex"] and report["bootloader_intact"]
    # avrdude opening the port reset the board into its bootloader (DTR)
    assert report["resets_while_flashing"] >= 1
    # the bootloader drives no valve pin: fills shut, bleeds open (pull-ups)
    assert report["valves_during_flash"]["fill_max"] == [0.0, 0.0, 0.0]
    assert report["valves_during_flash"]["bleed_min"] == [1.0, 1.0, 1.0]


@needs_tools
def test_the_flashed_image_boots_through_the_bootloader_vented(flashed):
    report, backend = flashed
    # the stock bootloader waits about a second for a programmer before it
    # starts the application (its source: boot_timeout "about 1 second")
    assert 500 <= report["boot_to_hello_ms"] <= 2000
    assert report["vented_while_booting"]
    assert report["firmware"]["protocol"] == backend.info.proto_version
    # 500 kbaud exactly: U2X, UBRR0 = 3 -> 16 MHz / (8 * 4)
    assert report["link_baud"] == 500_000 == backend.info.baud


@needs_tools
def test_the_flashed_image_meets_the_step_targets(flashed):
    step = flashed[0]["step"]
    # targets of docs/firmware.md for 0 -> 689.4 kPa: overshoot <= 5 %,
    # error <= 3 kPa, settling <= 300 ms
    assert step["settled"]
    assert step["overshoot_pct"] <= 5.0
    assert step["steady_state_error_kpa"] <= 3.0
    assert step["settling_time_ms"] <= 300.0


@needs_tools
def test_the_flashed_image_vents_on_watchdog_and_faults(flashed):
    from softcath.hardware.hil import run_fault, run_watchdog

    _, backend = flashed
    fault = run_fault(backend, "sensor", muscle="G", pressure_pa=400e3)
    assert fault.vented and "sensor" in fault.faults
    backend.reset()
    backend.auto_heartbeat = True
    wd = run_watchdog(backend, 400e3)
    # 240 ms heartbeat timeout (fw_core.h) plus the link's few ms: within 250 ms
    assert wd.vent_started_s <= 0.25
    assert "watchdog" in wd.faults
    backend.reset()
    backend.auto_heartbeat = True


@needs_tools
def test_the_fallback_rate_is_set_on_both_sides():
    from softcath.hardware.flash import FALLBACK_BAUD, firmware_hex
    from softcath.hardware.simavr import SimavrBackend

    hex_path = firmware_hex(FALLBACK_BAUD)
    elf = hex_path.with_suffix(".elf")
    with SimavrBackend(PAPER_PROTOTYPE, elf=str(elf)) as backend:
        backend.advance(0.01)
        assert backend.info.baud == FALLBACK_BAUD
        # datasheet: baud = f / (8 (UBRR + 1)) with U2X; UBRR 16 -> 117 647 (+2.1 %)
        assert backend.last_state.uart_baud == round(16e6 / (8 * 17))


def _ride_out_a_reset(backend, cause: str, max_s: float = 8.0):
    """Reset the chip while the host streams 300 kPa for R every 10 ms, as a control loop
    would; return (bytes the host wrote while the chip ran its bootloader, seconds until
    the firmware's telemetry came back)."""
    from softcath.hardware.flash import BOOTLOADER_ADDRESS

    backend.reset()
    backend.set_pressures([300e3, 0, 0])
    backend.advance(0.3)
    assert backend.plant.muscle_pa[0] > 250e3
    t0 = backend.time_s
    before = backend.link.latest
    backend.reset_chip(cause)
    in_boot_bytes, back_s = 0, None
    while backend.time_s - t0 < max_s:
        tx = backend.link.tx_bytes
        backend.set_pressures([300e3, 0, 0])
        backend.advance(0.01)
        if backend.last_state.pc >= BOOTLOADER_ADDRESS:
            in_boot_bytes += backend.link.tx_bytes - tx
        if backend.device_reset_pending and backend.link.latest is not before:
            back_s = backend.time_s - t0
            break
    return in_boot_bytes, back_s


@needs_tools
@pytest.mark.parametrize("cause", ["brownout", "external"])
def test_a_reset_mid_session_holds_everything_vented_until_the_operator_resets(flashed, cause):
    _, backend = flashed
    backend.auto_heartbeat = True
    in_boot, back_s = _ride_out_a_reset(backend, cause)
    assert back_s is not None, "the firmware never came back"
    # the host went silent QUIET_S (100 ms) after the last telemetry frame,
    # which came up to one telemetry period (10 ms) before the reset: at most the
    # set-point frames of those 110 ms, 12 of 13 bytes at one per 10 ms, reached
    # the bootloader (which then takes its time-out before starting the firmware)
    assert in_boot <= 12 * 13
    # the firmware is back; the host holds it vented while the loop still asks
    # for 300 kPa, and says why
    for _ in range(30):
        sent = backend.set_pressures([300e3, 0, 0])
        backend.advance(0.01)
    assert list(sent) == [0.0, 0.0, 0.0]
    state = backend.read()
    assert "device_reset" in state.faults
    assert list(state.setpoints_pa) == [0.0, 0.0, 0.0]
    assert backend.plant.muscle_pa.max() < 20e3
    # the operator resets: set-points pass again
    backend.reset()
    backend.set_pressures([300e3, 0, 0])
    backend.advance(0.3)
    assert "device_reset" not in backend.read().faults
    assert backend.plant.muscle_pa[0] > 250e3
    backend.set_pressures([0, 0, 0])
    backend.advance(0.1)


@needs_tools
def test_opening_the_port_resets_the_board_and_the_host_waits_for_the_hello(tmp_path):
    """The serial back-end against a paced simulated Mega that resets when its port is
    opened (DTR): the host sends nothing into the bootloader and connects on the hello."""
    from softcath.hardware.flash import (
        SimulatedMega,
        find_bootloader,
        firmware_hex,
        read_intel_hex,
    )
    from softcath.hardware.linked import SerialBackend

    # the flash as the bootloader writes it (the first test checks the two agree)
    image = bytearray(b"\xff" * 256 * 1024)
    for data in (read_intel_hex(firmware_hex()), read_intel_hex(find_bootloader())):
        for addr, byte in data.items():
            image[addr] = byte
    path = tmp_path / "flash.bin"
    path.write_bytes(bytes(image))
    board = SimulatedMega(flash_in=str(path))
    try:
        resets_before = board.resets
        # a loaded machine may run the simulation slower than real time: wait long
        backend = SerialBackend(PAPER_PROTOTYPE, board.pty, boot_wait_s=20.0)
        try:
            assert board.resets > resets_before  # the open reset the chip
            assert backend.announced  # connected on the firmware's own hello
            assert backend.info.proto_version >= 2
        finally:
            backend.close()
    finally:
        board.close()
        board.cleanup()
