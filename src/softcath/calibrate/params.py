"""The design parameters a calibration can fit and a sweep can vary, by name.

One registry serves both: every scalar field of
:class:`~softcath.design.MuscleGeometry` and
:class:`~softcath.design.EndEffectorDesign` is a :class:`DesignParameter`
named like its key in a design TOML file (``braid_angle_deg``,
``muscle_offset_mm``: the unit is in the name). Three more are built from
those fields:

* ``angle_r_deg``, ``angle_g_deg``, ``angle_b_deg``: one entry each of
  ``muscle_angles`` (paper, section 4: R 307.5, G 219, B 75 deg);
* ``muscle_length_mm``: the muscles *and* the backbone they span, for a
  longer or shorter end-effector; the cantilever length keeps its holder
  (``beam_length - backbone_length``, 5 mm for the paper's prototype,
  section 2 and 4.1). The raw ``length_mm`` changes the muscle alone.

Calibration also knows the short names of the model's uncertain parameters
(:data:`FIT_ALIASES`: ``E``, ``gap``, ``kappa``, ``a``, ``EI``, ...), with the
bounds the fit keeps them in (:data:`FIT_BOUNDS`, in the parameter's unit).
The unit and the SI factor of each parameter come from the design field's own
metadata, so there is one place that says what a field's unit is.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from ..design import EndEffectorDesign, MuscleGeometry, design_from_dict, design_to_dict
from ..errors import InputError

__all__ = [
    "DesignParameter",
    "PARAMETERS",
    "FIT_ALIASES",
    "FIT_BOUNDS",
    "PHYSICAL_BOUNDS",
    "get_parameter",
    "resolve_fit_names",
    "apply_values",
    "with_display_values",
]


@dataclass(frozen=True)
class DesignParameter:
    """One scalar of a design, addressed by a name that carries its unit.

    Values are written into the design's file layout
    (:func:`~softcath.design.design_to_dict`, display units) and the design is
    rebuilt from it once, so that several changes are validated together (a
    longer frustum and a longer muscle in one step).

    Attributes:
        name: the name used in files, flags and tables (``braid_angle_deg``).
        unit: the unit a person reads it in (``deg``); ``""`` for pure numbers.
        scale: SI per display unit (``pi / 180`` for degrees).
        doc: what it is (from the design field's documentation).
        integer: the field takes whole numbers only (``segments``).
        section: ``"muscle"`` or ``"end_effector"``, the table it lives in.
        key: its key in that table.
        index: the entry of a list-valued key (the muscle angles), else None.
    """

    name: str
    unit: str
    scale: float
    doc: str
    integer: bool
    section: str
    key: str
    index: int | None = None

    def get_display(self, design: EndEffectorDesign) -> float:
        """The parameter's value in ``design``, in its display unit."""
        return _read(design_to_dict(design), self)

    def get(self, design: EndEffectorDesign) -> float:
        """The parameter's SI value in ``design``."""
        return self.get_display(design) * self.scale

    def write(self, data: dict, value: float) -> None:
        """Put ``value`` (display unit) into a design's file layout ``data`` (in place)."""
        table = data[self.section]
        if self.integer:
            value = int(round(value))
        if self.index is not None:
            seq = list(table[self.key])
            seq[self.index] = float(value)
            table[self.key] = seq
        else:
            table[self.key] = value
        if self.name == "muscle_length_mm":
            # The backbone spans the muscle; the cantilever keeps its holder.
            ee = data["end_effector"]
            holder = ee["beam_length_mm"] - ee["backbone_length_mm"]
            ee["backbone_length_mm"] = float(value)
            ee["beam_length_mm"] = float(value) + holder

    def set_display(self, design: EndEffectorDesign, value: float) -> EndEffectorDesign:
        """A copy of ``design`` with this parameter at ``value`` in its display unit."""
        return with_display_values(design, [self], [value])

    def set(self, design: EndEffectorDesign, value_si: float) -> EndEffectorDesign:
        """A copy of ``design`` with this parameter at ``value_si`` (SI)."""
        return self.set_display(design, value_si / self.scale)


def _read(data: dict, p: DesignParameter) -> float:
    v = data[p.section][p.key]
    return float(v[p.index] if p.index is not None else v)


def _suffix(unit: str) -> str:
    # The same rule as the design TOML keys (softcath.design._unit_suffix).
    return unit.lower().replace("/", "_per_").replace(" ", "_").replace("^", "")


def _key(name: str, unit: str) -> str:
    return f"{name}_{_suffix(unit)}" if unit else name


def _build() -> dict[str, DesignParameter]:
    out: dict[str, DesignParameter] = {}
    for section, cls in (("muscle", MuscleGeometry), ("end_effector", EndEffectorDesign)):
        for f in dataclasses.fields(cls):
            meta = f.metadata
            if "unit" not in meta:
                continue
            key = _key(f.name, meta["unit"])
            integer = f.type in ("int", int)
            if f.name == "muscle_angles":
                for i, label in enumerate(("R", "G", "B")):
                    name = f"angle_{label.lower()}_deg"
                    out[name] = DesignParameter(name, meta["unit"], meta["scale"],
                                                f"direction of muscle {label} from +x",
                                                False, section, key, i)
                continue
            out[key] = DesignParameter(key, meta["unit"], meta["scale"], meta["doc"],
                                       integer, section, key)
    length = out["length_mm"]
    out["muscle_length_mm"] = DesignParameter(
        "muscle_length_mm", length.unit, length.scale,
        "length of the muscles and of the backbone they span (the beam keeps its holder)",
        False, "muscle", "length_mm")
    return out


#: Every parameter by name (its design-file key, unit included).
PARAMETERS: dict[str, DesignParameter] = _build()

#: Short names of the model's uncertain parameters for ``--fit`` (paper symbols).
FIT_ALIASES: dict[str, str] = {
    "E": "bladder_modulus_mpa",          # section 3.2: fitted to 0.35 MPa by the paper
    "E_nyl": "braid_modulus_mpa",        # eq. (6), not stated
    "gap": "initial_gap_mm",             # delta of eq. (3)-(4), not stated
    "kappa": "frustum_growth_n_per_mm",  # phi_hat = F / kappa, section 3.2, not stated
    "mu": "braid_friction",              # the "static friction" in F_u, section 3.1
    "phi": "frustum_length_mm",          # stated 5 mm, "measured experimentally"
    "theta0": "braid_angle_deg",         # stated 36 deg
    "a": "muscle_offset_mm",             # not stated (docs/design-gaps.md)
    "EI": "flexural_rigidity_n_mm2",     # from "0.1 N gives 15 mm", section 4
    "angle_R": "angle_r_deg",            # section 4, "from several experiments"
    "angle_G": "angle_g_deg",
    "angle_B": "angle_b_deg",
}

#: Bounds a fit keeps each parameter in, in the parameter's own unit. They are
#: wide physical limits (a silicone between foam and hard rubber, a gap below
#: the tube's wall thickness, ...), not priors; ``frustum_growth`` is fitted as
#: its reciprocal 1/kappa in mm/N (0 is "no growth", kappa = inf).
FIT_BOUNDS: dict[str, tuple[float, float]] = {
    "bladder_modulus_mpa": (0.01, 100.0),
    "braid_modulus_mpa": (1.0, 1.0e5),
    "initial_gap_mm": (0.0, 0.5),
    "frustum_growth_n_per_mm": (0.0, 100.0),   # 1/kappa, mm/N
    "braid_friction": (0.0, 10.0),
    "frustum_length_mm": (0.0, 15.0),
    "braid_angle_deg": (5.0, 54.0),
    "muscle_offset_mm": (0.5, 20.0),
    "flexural_rigidity_n_mm2": (1.0, 1.0e6),
    "angle_r_deg": (-360.0, 720.0),
    "angle_g_deg": (-360.0, 720.0),
    "angle_b_deg": (-360.0, 720.0),
}


#: The physical bounds of the paper's device (its stated geometry and materials), in each
#: parameter's unit, with the reason. A calibration of that device keeps its fitted
#: values inside them (``calibrate(..., bounds="physical")``); a value that only a
#: wider range reaches is reported as outside physics, never used as a result.
PHYSICAL_BOUNDS: dict[str, tuple[float, float, str]] = {
    "bladder_modulus_mpa": (0.05, 5.0, "platinum-cured silicone rubbers, soft gels to hard "
                                      "tubing grades (section 2: 'platinum cured silicone')"),
    "braid_modulus_mpa": (1000.0, 5000.0, "nylon 6/6,6 monofilament, 1-5 GPa (section 2: "
                                          "nylon strands)"),
    "initial_gap_mm": (0.0, 0.05, "the MPAM is 'about 1.2 mm' in outer diameter (section 2): "
                                  "r_o + gap + 2 r_n stays within about 0.65 mm"),
    "muscle_offset_mm": (2.1, 3.45, "between the 3 mm inner spring (radius 1.5 mm) and the "
                                    "8 mm body (radius 4 mm), less the MPAM's 0.6 mm radius "
                                    "(section 2)"),
    "flexural_rigidity_n_mm2": (50.0, 2000.0, "a two-spring backbone deflecting millimetres "
                                              "under 0.1 N (section 4); wide"),
    "frustum_length_mm": (0.0, 10.0, "measured 5 mm (Fig. 6-8), at most a few mm either way"),
    "braid_angle_deg": (30.0, 42.0, "stated 36 deg (Fig. 6-8), a braiding tolerance"),
}


def get_parameter(name: str) -> DesignParameter:
    """The parameter called ``name`` (a design-file key or a short fit name)."""
    key = FIT_ALIASES.get(name, name)
    if key not in PARAMETERS:
        raise InputError(f"unknown design parameter {name!r}; choose one of "
                         f"{', '.join(PARAMETERS)} (or the short names "
                         f"{', '.join(FIT_ALIASES)})")
    return PARAMETERS[key]


def resolve_fit_names(names) -> list[DesignParameter]:
    """Parameters for ``--fit`` (a comma-separated string or a list): known, fittable, unique."""
    if isinstance(names, str):
        names = [n.strip() for n in names.split(",")]
    names = [n for n in names if n]
    if not names:
        raise InputError("--fit needs at least one parameter name, e.g. --fit E,gap,kappa")
    out: list[DesignParameter] = []
    for n in names:
        key = FIT_ALIASES.get(n, n)
        if key not in FIT_BOUNDS:
            raise InputError(f"unknown parameter {n!r} in --fit; choose from "
                             f"{', '.join(FIT_ALIASES)} (or their file names "
                             f"{', '.join(FIT_BOUNDS)})")
        p = PARAMETERS[key]
        if p in out:
            raise InputError(f"parameter {n!r} is named twice in --fit")
        out.append(p)
    return out


def with_display_values(design: EndEffectorDesign, params, values) -> EndEffectorDesign:
    """``design`` with each parameter at its value in display units, validated once."""
    data = design_to_dict(design)
    for p, v in zip(params, values, strict=True):
        v = float(v)
        if math.isnan(v) or (math.isinf(v) and p.name != "frustum_growth_n_per_mm"):
            raise InputError(f"{p.name} must be a finite number of {p.unit or 'units'}, "
                             f"got {v}")
        p.write(data, v)
    return design_from_dict(data)


def apply_values(design: EndEffectorDesign, params, values_si) -> EndEffectorDesign:
    """``design`` with each parameter at its SI value, validated once."""
    return with_display_values(design, params,
                               [float(v) / p.scale for p, v in zip(params, values_si,
                                                                   strict=True)])
