"""Flashing through the Arduino Mega 2560's real bootloader in simavr, and running that image.

The module's fixture flashes once (avrdude through the stock stk500v2
bootloader on the simulated board's pty, about 10 s); the tests then check
the written image and run the step, watchdog and fault experiments on the
image the bootloader wrote, booted through that bootloader.
"""

from __future__ import annotations

import pytest

from softcath import PAPER_PROTOTYPE
from softcath.hardware.firmware import toolchain_missing

pytestmark = pytest.mark.simavr


def _missing() -> str | None:
    from softcath.hardware.flash import avrdude_missing, find_bootloader

    why = toolchain_missing() or avrdude_missing()
    if why:
        return why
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
