"""A device that differs from its design: the uncertain parameters drawn within a band.

The paper's inverse kinematics missed its prototype by about 9 deg at the
farthest reach (section 5.3, Figs. 23-24) because a real device is not its
model. :func:`draw_mismatch` makes such a device, reproducibly: with
``pct = 15`` each of

* the muscle offset ``a``, the flexural rigidity ``EI``, the bladder's
  modulus ``E`` and the braid strands' modulus ``E_nyl`` is scaled by a
  factor drawn uniformly from [0.85, 1.15];
* the free contraction at the design's maximum pressure is scaled the same
  way (through the initial gap ``delta`` of eq. (3)-(4), the one parameter
  that sets it without touching the braid's geometry; the gap is found by a
  root search on the design's own MPAM law, the one the kinematics uses);
* each muscle's direction (R 307.5, G 219, B 75 deg, section 4) is turned by
  an angle drawn from [-5, +5] deg (``pct / 3`` degrees).

The draw is seeded (``numpy.random.default_rng(seed)``) so a device is named
by ``(pct, seed)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..design import EndEffectorDesign
from ..errors import check_range

__all__ = ["Mismatch", "draw_mismatch", "MISMATCH_PARAMETERS", "MAX_MISMATCH_PCT",
           "free_contraction"]

#: What a mismatch scales (design-file names) and the muscle angles it turns.
MISMATCH_PARAMETERS = ("muscle_offset_mm", "flexural_rigidity_n_mm2", "bladder_modulus_mpa",
                       "braid_modulus_mpa", "free_contraction_mm", "muscle_angles_deg")
#: The widest band accepted: beyond it the draw leaves the physical bounds
#: (an initial gap below zero, a muscle offset inside the backbone's spring).
MAX_MISMATCH_PCT = 40.0

#: The initial gap delta is searched within (mm): a gap cannot be negative, and
#: one wider than the tube's wall (0.3 mm) is not a braid on a tube.
_GAP_RANGE_M = (0.0, 0.3e-3)


@dataclass(frozen=True)
class Mismatch:
    """One drawn device and how it differs from the design.

    Attributes:
        design: the device's parameters (what the simulator's mechanics use).
        nominal: the design the controller knows.
        pct: the band, +-pct % (angles +-pct/3 deg).
        seed: the seed of the draw.
        factors: scale factor of each scaled parameter (name -> factor).
        angle_offsets_deg: how far each muscle direction R, G, B was turned.
    """

    design: EndEffectorDesign
    nominal: EndEffectorDesign
    pct: float
    seed: int | None
    factors: dict
    angle_offsets_deg: tuple

    def summary(self) -> dict:
        """The draw as plain numbers (for ``--json``)."""
        return {"mismatch_pct": self.pct, "seed": self.seed,
                "factors": {k: round(v, 6) for k, v in self.factors.items()},
                "angle_offsets_deg": [round(a, 6) for a in self.angle_offsets_deg]}


def free_contraction(design: EndEffectorDesign) -> float:
    """Contraction (m) of one unloaded muscle at the design's maximum pressure (section 3)."""
    from ..kinematics.equilibrium import default_model_name
    from ..mpam import get_model

    model = get_model(default_model_name(design))
    return float(model.contraction(design.muscle, design.max_pressure, 0.0))


def _gap_for_free_contraction(design: EndEffectorDesign, target_m: float) -> float:
    from scipy.optimize import brentq

    def f(gap: float) -> float:
        return free_contraction(design.replace(muscle=design.muscle.replace(
            initial_gap=gap))) - target_m

    lo, hi = _GAP_RANGE_M
    f_lo, f_hi = f(lo), f(hi)
    if f_lo * f_hi > 0:
        # the band asks for more (or less) than any gap gives: the nearer end
        return lo if abs(f_lo) < abs(f_hi) else hi
    return float(brentq(f, lo, hi, xtol=1e-9))


def draw_mismatch(design: EndEffectorDesign, pct: float, seed: int | None = 0) -> Mismatch:
    """A device around ``design`` with its uncertain parameters drawn within +-``pct`` %."""
    pct = float(check_range("mismatch", pct, "%", 0.0, MAX_MISMATCH_PCT))
    rng = np.random.default_rng(seed)
    scale = rng.uniform(1 - pct / 100, 1 + pct / 100, 5)
    turn_deg = rng.uniform(-pct / 3, pct / 3, 3)
    names = ("muscle_offset_mm", "flexural_rigidity_n_mm2", "bladder_modulus_mpa",
             "braid_modulus_mpa", "free_contraction_mm")
    factors = dict(zip(names, (float(s) for s in scale), strict=True))
    muscle = design.muscle.replace(bladder_modulus=design.muscle.bladder_modulus * scale[2],
                                   braid_modulus=design.muscle.braid_modulus * scale[3])
    device = design.replace(muscle=muscle, muscle_offset=design.muscle_offset * scale[0],
                            flexural_rigidity=design.flexural_rigidity * scale[1],
                            muscle_angles=tuple(a + math.radians(t) for a, t in
                                                zip(design.muscle_angles, turn_deg,
                                                    strict=True)))
    if pct > 0:
        # the free contraction of the design, scaled; the moduli above change it
        # too, so the gap is searched on the device's own muscle
        want = free_contraction(design) * scale[4]
        gap = _gap_for_free_contraction(device, want)
        device = device.replace(muscle=device.muscle.replace(initial_gap=gap))
        got = free_contraction(device) / free_contraction(design)
        factors["free_contraction_mm"] = got
    return Mismatch(device, design, pct, seed, factors, tuple(float(t) for t in turn_deg))
