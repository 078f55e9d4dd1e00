"""The units people read, as their size in SI: the one definition of every conversion factor.

The library is SI throughout (m, Pa, N, rad); people read the paper's units
(mm, kPa, N, degrees). Each constant is one unit expressed in SI, so the
conversion reads the same way everywhere:

- into SI, multiply by the unit: ``6 * MM`` is 6 mm in metres, ``689.4 * KPA``
  is 689.4 kPa in pascals;
- out of SI, divide by it: ``tip_m / MM`` is the tip in mm, ``p_pa / KPA`` the
  pressure in kPa, ``k_n_per_m * MM`` a stiffness in N/mm.

Convert only where a value enters or leaves softcath (the command line, the
web page, files, the report, the examples), and name the unit in the field or
flag it lands in (``tip_mm``, ``--pressure-kpa``). docs/architecture.md,
"Conventions".
"""

from __future__ import annotations

import math

__all__ = ["MM", "UM", "MS", "US", "NS", "KPA", "MPA", "PSI", "DEG"]

MM = 1e-3  #: one millimetre in metres
UM = 1e-6  #: one micrometre in metres
MS = 1e-3  #: one millisecond in seconds
US = 1e-6  #: one microsecond in seconds
NS = 1e-9  #: one nanosecond in seconds
KPA = 1e3  #: one kilopascal in pascals
MPA = 1e6  #: one megapascal in pascals
PSI = 6894.757293168  #: one psi in pascals (the paper's 100 psi = 689.4 kPa)
DEG = math.pi / 180.0  #: one degree in radians
