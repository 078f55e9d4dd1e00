"""softcath.units is the one definition of the conversion factors, and the edges use it.

Each constant is one unit in SI (``MM = 1e-3`` m): into SI multiply, out of SI
divide. No other module defines its own ``MM`` or ``KPA`` (once, the examples'
``MM`` was 1e3 while the library's was 1e-3, and two commands kept a private
``_MM = 1e3``). The modules listed in ``EDGES`` (every command, the web app, the
recordings, the report, the design file, the examples, the benchmarks, and the
library modules that read people's files or write their plots, tables and
messages) convert only through softcath.units: no bare 1e3 / 1e-3 / 1e6 / 1000
factor, no value written with its unit folded in (``689.4e3`` Pa, ``40e-3`` m),
no ``math.pi / 180``.
Tolerances (``tol = 1e-3``) and model-internal constants stay as they are.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import pytest

from softcath import PAPER_PROTOTYPE
from softcath.units import DEG, KPA, MM, MPA, MS, NS, PSI, UM, US

ROOT = Path(__file__).resolve().parents[1]

#: Edge modules that speak people's units and convert through softcath.units only.
EDGES = [
    *sorted((ROOT / "examples").glob("*.py")),
    *sorted((ROOT / "benchmarks").glob("*.py")),
    ROOT / "src/softcath/design.py",
    *(f for package in ("cli", "app", "store", "report")
      for f in sorted((ROOT / "src/softcath" / package).glob("*.py"))),
    # Library modules that read people's files or write their figures and messages.
    *(ROOT / "src/softcath" / name for name in (
        "errors.py", "bench.py", "calibrate/data.py", "calibrate/figures.py",
        "hardware/hil.py", "hardware/doctor.py", "hardware/flash.py", "hardware/bench.py",
        "inverse/accuracy.py", "mpam/bench.py", "sweep/bench.py", "sweep/output.py",
        "vision/camera.py", "calibrate/plot.py", "mpam/plot.py", "inverse/trajectory.py",
        "sweep/runner.py", "vision/render.py", "hardware/backend.py", "hardware/linked.py",
        "control/stick.py", "sim/plot.py", "kinematics/plot.py", "kinematics/bench.py",
        "sweep/evaluate.py", "vision/bench.py", "vision/calibrate.py", "vision/compare.py",
        "vision/examples.py", "sim/closed_loop.py", "sim/bench.py", "kinematics/rod_bench.py")),
]

#: A power of ten that converts: a bare ``1e3`` / ``1e-6`` / ``1000`` next to a
#: multiplication or division (``x * 1e3``, ``1e-3 * x``, ``t / 1000``), a number
#: with its unit folded into the exponent (``689.4e3``, ``40e-3``: not a plain
#: ``1e-3``, which is a tolerance), or degrees by hand (``math.pi / 180``).
_FACTOR = r"(?:1e[-+]?0*[36]|1000(?:\.0*)?)(?![\w.])"
_BARE = re.compile(rf"[*/]\s*{_FACTOR}|(?<![\w.]){_FACTOR}\s*[*/]"
                   r"|(?<![\w.])(?!1e)\d*\.?\d+e[-+]?0*[36]\b"
                   r"|math\.pi\s*/\s*180|180(?:\.0*)?\s*/\s*math\.pi")
_DEFINES = re.compile(r"^\s*_*(MM|UM|MS|US|NS|KPA|MPA|PSI|DEG)(\s*,\s*\w+)*\s*=", re.M)


def test_each_constant_is_one_unit_in_si():
    # Definitions (SI): 1 mm = 1e-3 m, 1 um = 1e-6 m, 1 ms = 1e-3 s, 1 us = 1e-6 s, 1 ns = 1e-9 s,
    # 1 kPa = 1e3 Pa, 1 MPa = 1e6 Pa, 1 psi = 6894.757 Pa (the paper's 100 psi = 689.4 kPa),
    # 1 deg = pi/180.
    assert (MM, UM, MS, US, NS, KPA, MPA) == (1e-3, 1e-6, 1e-3, 1e-6, 1e-9, 1e3, 1e6)
    assert 100 * PSI / KPA == pytest.approx(689.4757, abs=1e-4)
    assert 180 * DEG == pytest.approx(math.pi, rel=1e-15)


def test_in_and_out_of_si_read_the_same_way():
    # The paper's prototype: 45 mm muscles and 827 kPa at most (section 2).
    assert PAPER_PROTOTYPE.muscle.length / MM == pytest.approx(45.0)
    assert PAPER_PROTOTYPE.max_pressure / KPA == pytest.approx(827.0)
    assert 6 * MM / MM == pytest.approx(6.0) and 689.4 * KPA == pytest.approx(689.4e3)


def test_no_other_module_defines_a_unit_constant():
    files = [*(ROOT / "src").rglob("*.py"), *(ROOT / "tests").rglob("*.py"),
             *(ROOT / "examples").glob("*.py"), *(ROOT / "benchmarks").glob("*.py")]
    bad = [f"{f.relative_to(ROOT)}: {m.group(0).strip()}" for f in files
           if f.name != "units.py" and f != Path(__file__).resolve()
           for m in _DEFINES.finditer(f.read_text())]
    assert not bad, "define units in softcath.units only:\n" + "\n".join(bad)


@pytest.mark.parametrize("path", EDGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_edge_modules_convert_through_softcath_units(path):
    bad = [f"{n}: {line.strip()}" for n, line in enumerate(path.read_text().splitlines(), 1)
           if _BARE.search(line) and not line.lstrip().startswith("#")]
    assert not bad, f"bare conversion factors in {path.name}:\n" + "\n".join(bad)


def test_the_checker_sees_a_bare_factor():
    for line in ("tip_mm = tip * 1e3", "p = 1e-3 * x", "t_ms = time.time() * 1000",
                 "dt = t_ms / 1000.0", "solve_pose(d, [689.4e3, 0.0, 413e3])",
                 "replace(length=40e-3)", "x_us = dt * 1e+6", "rad = deg * math.pi / 180"):
        assert _BARE.search(line), line
    for line in ("tip_mm = tip / MM", "tol = 1e-3", "if n <= 1000:", "default=1000.0,",
                 "eps = 1e-9", "t = 1e-3", "x = 21e-35", "k = 41e3x", "y = 2.1000"):
        assert not _BARE.search(line), line
    assert _DEFINES.search("MM, KPA = 1e3, 1e-3\n") and _DEFINES.search("_MM = 1e3\n")
