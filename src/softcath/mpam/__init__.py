"""MPAM statics: contraction for a pressure and an axial load, force for a pressure and a length.

Models (paper, section 3; one module each, all behind :class:`MuscleModel`):

============  ==================================================================
``improved``  the paper's section 3.1 model: Lame thick-walled tube, gap and
              critical pressure, braid contact (:mod:`.thick_cylinder`); default
``ideal``     Schulte / Chou-Hannaford inextensible braid (:mod:`.ideal`)
``tondu``     Tondu-Lopez with the end-effect factor k (:mod:`.tondu`)
``hocking``   energy balance with an elastic (neo-Hookean or Mooney-Rivlin)
              bladder, after Kothera and Hocking-Wereley (:mod:`.hocking`)
``braid-energy``  energy balance with the gap and the free tube of section 3.1,
              inside the braid's virtual-work bound, no friction
              (:mod:`.braid_energy`); the law of the physical prototype
============  ==================================================================

Units are SI: pressures in Pa, forces in N, lengths in m. Every model takes
scalars or numpy arrays (which broadcast); contraction is positive when the
muscle shortens.

>>> from softcath import PAPER_PROTOTYPE
>>> from softcath.mpam import get_model
>>> from softcath.units import KPA
>>> get_model("ideal").contraction(PAPER_PROTOTYPE.muscle, 689.4 * KPA)  # doctest: +SKIP

For inner loops, :func:`fast_contraction` returns a callable built once per
muscle (closed form or a bicubic table, see :mod:`.fast`).

Models are found by name in a registry (:mod:`.registry`): :func:`register_model`
adds one (docs/mpam-model.md, "Adding a model").
"""

from __future__ import annotations

from functools import lru_cache

from ..design import MuscleGeometry
from ..errors import InputError, check_range
from ..units import KPA
from ._base import (
    PHASES,
    BaseMuscleModel,
    MuscleModel,
    MuscleState,
    StiffnessCurve,
    stiffness_curve,
)
from .braid_energy import BraidEnergyModel
from .fast import ContractionTable, FastContraction
from .hocking import HockingModel
from .ideal import IdealModel
from .registry import DEFAULT_MODEL, MODELS, get_model, model_names, register_model
from .thick_cylinder import ImprovedModel
from .tondu import TonduModel

__all__ = [
    "MuscleModel",
    "BaseMuscleModel",
    "MuscleState",
    "StiffnessCurve",
    "stiffness_curve",
    "MODELS",
    "PHASES",
    "DEFAULT_MODEL",
    "get_model",
    "register_model",
    "model_names",
    "fast_contraction",
    "FastContraction",
    "ContractionTable",
    "ImprovedModel",
    "IdealModel",
    "TonduModel",
    "HockingModel",
    "BraidEnergyModel",
]

# The built-in models, the default (improved) first.
register_model("improved", ImprovedModel)
register_model("ideal", IdealModel)
register_model("tondu", TonduModel)
register_model("hocking", HockingModel)
register_model("braid-energy", BraidEnergyModel)


#: Pressure range a fast table covers unless told otherwise: the paper's
#: transducer range, 1034 kPa (section 2), above the 827 kPa working maximum.
TABLE_PRESSURE_MAX = 1034 * KPA
#: Load range a fast table covers unless told otherwise (N); the paper's
#: muscle-beam loads stay below 2 N (Table 1).
TABLE_FORCE_MAX = 5.0


@lru_cache(maxsize=64)
def fast_contraction(muscle: MuscleGeometry, model: str = DEFAULT_MODEL, *,
                     pressure_max_pa: float = TABLE_PRESSURE_MAX,
                     force_max_n: float = TABLE_FORCE_MAX,
                     tolerance_m: float = 1e-6) -> FastContraction:
    """A fast ``(pressure_pa, force_n) -> contraction_m`` for ``muscle`` (built once, cached).

    Closed-form models return their formula in plain ``math``; the others a
    bicubic table over [0, ``pressure_max_pa``] x [0, ``force_max_n``] whose
    largest error against the direct solve, measured when it is built, is
    ``result.max_error`` (below ``tolerance_m`` unless the refinement limit
    was reached). Points outside the table go to the direct solve. The
    improved model with frustum growth (finite kappa) has no table yet and is
    solved directly (exact, ~0.4 ms a point; ``result.kind == "direct"``).
    """
    if not isinstance(muscle, MuscleGeometry):
        raise InputError(f"muscle must be a MuscleGeometry, got {type(muscle).__name__}")
    m = get_model(model)
    pmax = float(check_range("table pressure_max", pressure_max_pa, "kPa", 0.0, None,
                             low_open=True, scale=1 / KPA))
    fmax = float(check_range("table force_max", force_max_n, "N", 0.0, None, low_open=True))
    scalar = m.scalar_contraction(muscle)
    if scalar is not None:
        return FastContraction(muscle, m, scalar=scalar)
    table = m.fast_table(muscle, pmax, fmax, tolerance_m)
    if table is None:  # the model has no table for this muscle: direct solves
        return FastContraction(muscle, m)
    return FastContraction(muscle, m, table=table)
