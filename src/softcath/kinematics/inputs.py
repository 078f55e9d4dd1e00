"""The forward kinematics' inputs: pressure checks (every backbone model) and the paper
scheme's solver settings (one object handed down its scalar and batch paths)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..design import EndEffectorDesign
from ..errors import InputError
from ..units import KPA

__all__ = ["check_pressures", "has_tip_load", "PaperSettings"]


def check_pressures(design: EndEffectorDesign, pressures_pa) -> np.ndarray:
    """Pressures (Pa) as (3,) or (N, 3), each in [0, design.max_pressure], else InputError."""
    hi = design.max_pressure
    if isinstance(pressures_pa, (list, tuple)) and len(pressures_pa) == 3:
        # The scalar hot path: three plain numbers, checked without numpy.
        try:
            vals = [float(v) for v in pressures_pa]
        except (TypeError, ValueError):
            vals = None
        if vals is not None and all(0.0 <= v <= hi for v in vals):
            return np.array(vals)
    p = np.asarray(pressures_pa, dtype=float)
    if p.ndim == 0 or p.shape[-1] != 3 or p.ndim > 2:
        raise InputError(f"pressures need shape (3,) or (N, 3) in order R, G, B; got shape "
                         f"{p.shape}")
    if not np.all(np.isfinite(p)):
        raise InputError("pressure must be a finite number of kPa, got NaN or infinity")
    if np.any(p < 0) or np.any(p > hi):
        bad = p[(p < 0) | (p > hi)].flat[0]
        raise InputError(f"pressure = {bad / KPA:.6g} kPa is out of range; allowed "
                         f"[0, {hi / KPA:.6g}] kPa")
    return p


@dataclass(frozen=True, slots=True)
class PaperSettings:
    """How the paper's scheme solves a pose (``solve_pose``'s keyword arguments)."""

    method: str                  #: segment solver (``"fast"``, ``"optimization"``, ``"four-bar"``)
    contraction: object          #: the MPAM model ``(pressure_pa, force_n) -> contraction_m``
    tolerance: float             #: m of delta_e (:func:`~.equilibrium.solve_equilibrium`)
    max_iterations: int
    accelerate: bool = True      #: bracketed secant steps after the paper's first two
    combine: str = "moment"      #: how two or three muscles combine (``COMBINE_METHODS``)
    table: bool = True           #: delta_e from the geometry's cached table


def has_tip_load(*loads) -> bool:
    """Whether any of the given tip force / moment vectors (None: absent) is non-zero."""
    return any(v is not None and bool(np.any(np.asarray(v, dtype=float) != 0.0)) for v in loads)
