"""The pin map: one table (firmware/src/pins.h) for the firmware, the harness and the docs."""

from __future__ import annotations

from pathlib import Path

from softcath.hardware.firmware import firmware_dir
from softcath.hardware.pins import markdown_table, pin_table, wiring_svg

DOCS = Path(__file__).resolve().parents[1] / "docs"


def test_the_docs_show_the_pin_table_the_firmware_is_built_from():
    text = (DOCS / "hardware.md").read_text()
    assert markdown_table() in text, "docs/hardware.md's pin table differs from pins.h"
    assert (DOCS / "wiring.svg").read_text() == wiring_svg(), \
        "docs/wiring.svg is stale: python -m softcath.hardware.pins docs"


def test_firmware_and_harness_take_their_pins_from_the_table():
    src = firmware_dir() / "src"
    main = (src / "main.c").read_text()
    harness = (firmware_dir().parent / "harness" / "softcath_harness.c").read_text()
    assert '#include "pins.h"' in main and '#include "pins.h"' in harness
    assert "SOFTCATH_VALVES(" in main and "SOFTCATH_VALVES(" in harness
    # no valve register named by hand any more
    for reg in ("OCR1A", "OCR3A", "OCR4A", "DDRB |=", "DDRE |="):
        assert reg not in main, reg


def test_no_valve_on_the_led_pin_and_every_valve_rests_vented():
    t = pin_table()
    # D13 (PB7) is the LED the stock bootloader drives and blinks after every reset
    assert all(v.arduino != "D13" and (v.port, v.bit) != ("B", 7) for v in t.valves)
    assert {v.rest for v in t.valves if v.kind == "FILL"} == {"PULL_DOWN"}
    assert {v.rest for v in t.valves if v.kind == "BLEED"} == {"PULL_UP"}
    assert sorted((v.kind, v.muscle) for v in t.valves) == \
        sorted((k, m) for k in ("FILL", "BLEED") for m in range(3))
    assert [a.channel for a in t.analog] == [0, 1, 2, 3, 4]
