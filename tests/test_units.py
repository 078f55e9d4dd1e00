"""softcath.units is the one definition of the conversion factors, and the edges use it.

Each constant is one unit in SI (``MM = 1e-3`` m): into SI multiply, out of SI
divide. No other module defines its own ``MM`` or ``KPA`` (once, the examples'
``MM`` was 1e3 while the library's was 1e-3). The modules listed in ``EDGES``
convert only through softcath.units, with no bare 1e3 / 1e-3 / 1e6 factor.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import pytest

from softcath import PAPER_PROTOTYPE
from softcath.units import DEG, KPA, MM, MPA, MS, PSI, UM

ROOT = Path(__file__).resolve().parents[1]

#: Edge modules that speak people's units and convert through softcath.units only.
EDGES = [
    *sorted((ROOT / "examples").glob("*.py")),
    ROOT / "src/softcath/design.py",
    ROOT / "src/softcath/app/state.py",
    ROOT / "src/softcath/store/recorder.py",
    ROOT / "src/softcath/store/reader.py",
    *(ROOT / "src/softcath/cli" / f"{name}_cmd.py"
      for name in ("mpam", "kinematics", "vision", "firmware", "design")),
]

#: A bare power-of-ten factor next to a multiplication or division: ``x * 1e3``, ``1e-3 * x``.
_BARE = re.compile(r"[*/]\s*1e-?[36]\b|\b1e-?[36]\s*[*/]")
_DEFINES = re.compile(r"^\s*(MM|UM|MS|KPA|MPA|PSI|DEG)(\s*,\s*\w+)*\s*=", re.M)


def test_each_constant_is_one_unit_in_si():
    # Definitions (SI): 1 mm = 1e-3 m, 1 um = 1e-6 m, 1 ms = 1e-3 s, 1 kPa = 1e3 Pa,
    # 1 MPa = 1e6 Pa, 1 psi = 6894.757 Pa (the paper's 100 psi = 689.4 kPa), 1 deg = pi/180.
    assert (MM, UM, MS, KPA, MPA) == (1e-3, 1e-6, 1e-3, 1e3, 1e6)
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
    assert _BARE.search("tip_mm = tip * 1e3") and _BARE.search("p = 1e-3 * x")
    assert not _BARE.search("tip_mm = tip / MM") and not _BARE.search("tol = 1e-3")
    assert _DEFINES.search("MM, KPA = 1e3, 1e-3\n")
