"""The board's pin map, read from the table the firmware is built from (``firmware/src/pins.h``).

:func:`pin_table` parses the ``VALVE(...)`` and ``ANALOG(...)`` rows of that
header; :func:`markdown_table` and :func:`wiring_svg` draw the pin table and
the wiring diagram of docs/hardware.md from it, so the documentation and the
firmware cannot disagree (tests/test_hardware_pins.py regenerates both and
compares). ``python -m softcath.hardware.pins docs/`` rewrites the diagram.
"""

from __future__ import annotations

import re
import sys
from dataclasses import dataclass
from pathlib import Path

from .firmware import firmware_dir

__all__ = ["ValvePin", "AnalogPin", "PinTable", "pin_table", "markdown_table", "wiring_svg"]

_MUSCLES = "RGB"


@dataclass(frozen=True)
class ValvePin:
    signal: str        # FILL_R ...
    muscle: int
    kind: str          # FILL or BLEED
    timer: int
    channel: str       # A, B, C
    port: str
    bit: int
    arduino: str       # D6 ...
    rest: str          # PULL_DOWN or PULL_UP

    @property
    def compare_output(self) -> str:
        return f"OC{self.timer}{self.channel}"

    @property
    def avr_pin(self) -> str:
        return f"P{self.port}{self.bit}"

    @property
    def label(self) -> str:
        return f"{self.kind.lower()} valve {_MUSCLES[self.muscle]}"


@dataclass(frozen=True)
class AnalogPin:
    signal: str
    index: int
    channel: int
    arduino: str

    @property
    def label(self) -> str:
        if self.signal.startswith("PRESSURE_"):
            return f"transducer {self.signal[-1]}"
        return f"thumb-stick {self.signal[-1].lower()}"


@dataclass(frozen=True)
class PinTable:
    valves: tuple[ValvePin, ...]
    analog: tuple[AnalogPin, ...]


def pin_table(header: Path | None = None) -> PinTable:
    """The rows of ``pins.h`` (the checkout's or the packaged copy)."""
    text = (header or firmware_dir() / "src" / "pins.h").read_text()
    valves = tuple(
        ValvePin(m[0], int(m[1]), m[2], int(m[3]), m[4], m[5], int(m[6]), m[7], m[8])
        for m in re.findall(r"^\s*VALVE\((\w+),\s*(\d),\s*(FILL|BLEED),\s*(\d),\s*([ABC]),"
                            r"\s*([A-L]),\s*(\d),\s*(D\d+),\s*(PULL_UP|PULL_DOWN)\)", text, re.M))
    analog = tuple(
        AnalogPin(m[0], int(m[1]), int(m[2]), m[3])
        for m in re.findall(r"^\s*ANALOG\((\w+),\s*(\d),\s*(\d+),\s*(A\d+)\)", text, re.M))
    if len(valves) != 6 or len(analog) != 5:
        raise ValueError(f"pins.h gave {len(valves)} valves and {len(analog)} analog inputs; "
                         "expected 6 and 5")
    return PinTable(valves, analog)


def markdown_table(table: PinTable | None = None) -> str:
    """The pin map as the Markdown table of docs/hardware.md."""
    t = table or pin_table()
    rows = ["| signal | Arduino Mega pin | ATmega2560 | driven by | at reset |",
            "|---|---|---|---|---|"]
    for v in t.valves:
        rest = "pulled down: shut" if v.rest == "PULL_DOWN" else "pulled up: open (vents)"
        rows.append(f"| {v.label} | {v.arduino} | {v.avr_pin} | {v.compare_output} "
                    f"(Timer{v.timer} PWM, 2 kHz) | {rest} |")
    for a in t.analog:
        rows.append(f"| {a.label} | {a.arduino} | ADC{a.channel} | ADC, 10 bit, AVcc | "
                    f"input |")
    return "\n".join(rows) + "\n"


def wiring_svg(table: PinTable | None = None) -> str:
    """The wiring diagram: the board's pins on the left, drivers, valves and transducers."""
    t = table or pin_table()
    row_h, top = 34, 70
    n = len(t.valves) + len(t.analog)
    height = top + n * row_h + 40
    out = [f'<svg xmlns="http://www.w3.org/2000/svg" width="760" height="{height}" '
           f'viewBox="0 0 760 {height}" font-family="sans-serif" font-size="13">',
           '<rect width="100%" height="100%" fill="white"/>',
           '<text x="20" y="28" font-size="16" font-weight="bold">softcath wiring: '
           'Arduino Mega 2560 (from firmware/src/pins.h)</text>',
           f'<rect x="20" y="50" width="190" height="{n * row_h + 20}" rx="6" '
           'fill="#1f6f8b" opacity="0.12" stroke="#1f6f8b"/>',
           '<text x="30" y="66" font-weight="bold">Arduino Mega 2560</text>']
    y = top + 10
    for v in t.valves:
        colour = "#c0392b" if v.kind == "FILL" else "#2471a3"
        rest = "10 k pull-down" if v.rest == "PULL_DOWN" else "10 k pull-up"
        out += [f'<text x="30" y="{y + 5}">{v.arduino} ({v.avr_pin}, {v.compare_output})</text>',
                f'<line x1="210" y1="{y}" x2="300" y2="{y}" stroke="{colour}" stroke-width="2"/>',
                f'<rect x="300" y="{y - 12}" width="150" height="24" rx="4" fill="none" '
                f'stroke="{colour}"/>',
                f'<text x="308" y="{y + 5}">driver, {rest}</text>',
                f'<line x1="450" y1="{y}" x2="520" y2="{y}" stroke="{colour}" stroke-width="2"/>',
                f'<text x="528" y="{y + 5}" fill="{colour}">{v.label}</text>']
        y += row_h
    for a in t.analog:
        out += [f'<text x="30" y="{y + 5}">{a.arduino} (ADC{a.channel})</text>',
                f'<line x1="210" y1="{y}" x2="520" y2="{y}" stroke="#7d3c98" '
                f'stroke-width="2" stroke-dasharray="6 3"/>',
                f'<text x="528" y="{y + 5}" fill="#7d3c98">{a.label}'
                + (" (0.5-4.5 V)" if a.label.startswith("transducer") else "") + '</text>']
        y += row_h
    out += [f'<text x="20" y="{height - 12}" font-size="11">fill valves shut and bleed valves '
            'open while a pin is not driven (reset, bootloader, brown-out): the board comes '
            'up vented</text>', '</svg>']
    return "\n".join(out) + "\n"


def main(argv: list[str]) -> int:
    """``python -m softcath.hardware.pins DIR``: write DIR/wiring.svg from pins.h."""
    target = Path(argv[0] if argv else "docs")
    (target / "wiring.svg").write_text(wiring_svg())
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main(sys.argv[1:]))
