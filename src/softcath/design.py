"""Physical parameters of an MPAM end-effector, in SI, and the paper's prototype.

Two frozen dataclasses describe a device: :class:`MuscleGeometry` for one
miniaturized pneumatic artificial muscle (all three muscles of a device share
it) and :class:`EndEffectorDesign` for the backbone, the muscle placement and
the pressure limits. Both validate every field in ``__post_init__`` and raise
:class:`~softcath.errors.InputError` naming the field, the value and its unit.

Every field carries, in its metadata, the unit a person reads it in and the
factor to SI; the TOML files (:func:`load_design`, :func:`save_design`) and the
command line use those units (mm, kPa, MPa, degrees), the library uses SI.

:data:`PAPER_PROTOTYPE` is the device of the paper (Ashwin K. P. and A. Ghosal,
"A soft-robotic end-effector for independently actuating endoscopic
catheters", ASME Journal of Mechanisms and Robotics, JMR-19-1015); its source
is ``presets/paper_prototype.toml``, which cites
the paper for each stated number and marks the ones that were fitted.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass, field, fields
from importlib import resources
from pathlib import Path
from typing import Any

from .errors import InputError, check_writable_path, format_interval
from .fileio import read_text, write_private_text
from .units import DEG, KPA, MM, MPA

__all__ = [
    "MuscleGeometry",
    "EndEffectorDesign",
    "PAPER_PROTOTYPE",
    "PAPER_SCHEME",
    "PRESETS",
    "load_preset",
    "LOCKING_ANGLE",
    "MUSCLE_NAMES",
    "load_design",
    "save_design",
    "design_to_dict",
    "design_from_dict",
    "design_key",
    "flexural_rigidity_from_tip_load",
    "coil_spring_rigidities",
    "SpringRigidities",
    "SPRING_DEFAULTS",
]

#: The braid angle at which a McKibben muscle stops contracting, arctan(sqrt(2)) = 54.7356 deg.
LOCKING_ANGLE = math.atan(math.sqrt(2.0))

#: Most backbone segments a design may ask for. The paper uses 15 (section 4); a bound
#: keeps a typo (10^8 segments) from exhausting memory instead of failing with a message.
MAX_SEGMENTS = 2000

#: Names of the three muscles, in the order of every pressure triple (paper, section 4).
MUSCLE_NAMES = ("R", "G", "B")


def _q(unit: str, scale: float, doc: str, *, low=None, high=None, low_open=False,
       high_open=False, default=dataclasses.MISSING):
    """A field with its display unit, SI factor, documentation and allowed range (in SI)."""
    meta = {"unit": unit, "scale": scale, "doc": doc, "low": low, "high": high,
            "low_open": low_open, "high_open": high_open}
    if default is dataclasses.MISSING:
        return field(metadata=meta)
    return field(default=default, metadata=meta)


def _validate(obj) -> None:
    for f in fields(obj):
        meta = f.metadata
        if "unit" not in meta:
            continue
        value = getattr(obj, f.name)
        unit, scale = meta["unit"], meta["scale"]
        if isinstance(value, tuple):
            values = value
        else:
            values = (value,)
        for v in values:
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise InputError(f"{f.name} must be a number of {unit}, got {v!r}")
            if math.isnan(v):
                raise InputError(f"{f.name} must be a number of {unit}, got NaN")
            shown = v / scale
            lo, hi = meta["low"], meta["high"]
            allowed = format_interval(None if lo is None else lo / scale,
                                      None if hi is None else hi / scale,
                                      low_open=meta["low_open"], high_open=meta["high_open"])
            too_low = lo is not None and (v <= lo if meta["low_open"] else v < lo)
            too_high = hi is not None and (v >= hi if meta["high_open"] else v > hi)
            if too_low or too_high:
                u = f" {unit}" if unit else ""
                raise InputError(f"{f.name} = {shown:.6g}{u} is out of range; allowed {allowed}{u}")


@dataclass(frozen=True)
class MuscleGeometry:
    """One miniaturized pneumatic artificial muscle (paper, section 3.1 and Fig. 4).

    All values are SI. The braid is described by its angle and the tube
    radius; the strand length ``b`` and the number of turns ``N`` of the
    classic braid model follow from them (:attr:`strand_length`,
    :attr:`turns`).
    """

    length: float = _q("mm", MM, "initial length l_0 of the silicone tube", low=0.0,
                       low_open=True)
    inner_radius: float = _q("mm", MM, "inner radius r_i of the silicone tube", low=0.0,
                             low_open=True)
    outer_radius: float = _q("mm", MM, "outer radius r_o of the silicone tube", low=0.0,
                             low_open=True)
    strand_radius: float = _q("mm", MM, "radius r_n of one braid strand", low=0.0,
                              low_open=True)
    strand_count: int = _q("", 1.0, "number m of braid strands", low=1.0)
    braid_angle: float = _q("deg", DEG, "initial braid angle theta_0 from the axis",
                            low=0.0, high=LOCKING_ANGLE, low_open=True, high_open=True)
    frustum_length: float = _q("mm", MM, "length phi of each conical end frustum", low=0.0)
    bladder_modulus: float = _q("MPa", MPA, "Young's modulus E of the silicone bladder",
                                low=0.0, low_open=True)
    poisson_ratio: float = _q("", 1.0, "Poisson ratio nu of the silicone bladder", low=0.0,
                              high=0.5, high_open=True)
    braid_modulus: float = _q("MPa", MPA, "Young's modulus E_nyl of one braid strand",
                              low=0.0, low_open=True)
    initial_gap: float = _q("mm", MM, "initial radial gap delta between tube and braid",
                            low=0.0)
    frustum_growth: float = _q("N/mm", 1 / MM, "kappa in phi_hat = F / kappa (inf: no growth)",
                               low=0.0, low_open=True, default=math.inf)
    # Not in the paper's list of symbols: its F_u includes "static friction"
    # (section 3.1); softcath.mpam.thick_cylinder uses it for the load path.
    braid_friction: float = _q("", 1.0, "friction coefficient mu holding the braid angle "
                               "under load (0: frictionless braid)", low=0.0, default=0.0)
    # Which load law of softcath.mpam the design's numbers belong to: the
    # fitted values only mean something together with the law they were fitted
    # with. Files without the key are the paper's section 3.1 model.
    law: str = field(default="improved", metadata={
        "text": True, "doc": "MPAM load law (softcath.mpam model name) the values belong to"})

    def __post_init__(self) -> None:
        if not isinstance(self.law, str) or not self.law.strip():
            raise InputError(f"law must be the name of an MPAM model, got {self.law!r}")
        if isinstance(self.strand_count, float) and self.strand_count.is_integer():
            object.__setattr__(self, "strand_count", int(self.strand_count))
        if not isinstance(self.strand_count, int) or isinstance(self.strand_count, bool):
            raise InputError(f"strand_count must be a whole number, got {self.strand_count!r}")
        _validate(self)
        if self.inner_radius >= self.outer_radius:
            raise InputError(
                f"inner_radius = {self.inner_radius / MM:.6g} mm must be smaller than "
                f"outer_radius = {self.outer_radius / MM:.6g} mm"
            )
        if self.length <= 2 * self.frustum_length:
            raise InputError(
                f"length = {self.length / MM:.6g} mm must exceed twice frustum_length "
                f"({2 * self.frustum_length / MM:.6g} mm)"
            )

    @property
    def braid_radius(self) -> float:
        """Radius of the braided sleeve at rest, r_o + delta (m)."""
        return self.outer_radius + self.initial_gap

    @property
    def strand_length(self) -> float:
        """Length b of one braid strand over the active length, l_0 / cos(theta_0) (m)."""
        return self.length / math.cos(self.braid_angle)

    @property
    def turns(self) -> float:
        """Number N of turns one strand makes, b sin(theta_0) / (2 pi r) (Fig. 4)."""
        return self.strand_length * math.sin(self.braid_angle) / (2 * math.pi * self.braid_radius)

    def replace(self, **changes: Any) -> MuscleGeometry:
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)


@dataclass(frozen=True)
class EndEffectorDesign:
    """The end-effector: backbone, three muscles around it, and the pressure limits.

    Frames (docs/architecture.md, "Conventions"): base at the origin, z along
    the un-actuated axis toward the tip, x/y the front-view plane; muscle angles
    are measured from +x.
    """

    muscle: MuscleGeometry
    backbone_length: float = _q("mm", MM, "length l_0 of the backbone in the segment model",
                                low=0.0, low_open=True)
    beam_length: float = _q("mm", MM, "cantilever length L in delta_e = M L^2 / 3 EI",
                            low=0.0, low_open=True)
    muscle_offset: float = _q("mm", MM, "distance a from the backbone to each muscle",
                              low=0.0, low_open=True)
    flexural_rigidity: float = _q("N mm^2", MM * MM, "flexural rigidity EI of the end-effector",
                                  low=0.0, low_open=True)
    muscle_angles: tuple[float, float, float] = _q(
        "deg", DEG, "directions of muscles R, G, B from +x", low=-2 * math.pi,
        high=2 * math.pi)
    segments: int = _q("", 1.0, "number n of backbone segments", low=1.0, high=MAX_SEGMENTS)
    max_pressure: float = _q("kPa", KPA, "largest pressure ever sent to a valve", low=0.0,
                             low_open=True)
    transducer_range: float = _q("kPa", KPA, "full scale of the pressure transducer",
                                 low=0.0, low_open=True)
    min_working_pressure: float = _q("kPa", KPA, "smallest useful pressure of a used muscle",
                                     low=0.0)
    # The Cosserat-rod backbone (softcath.kinematics.rod) needs the springs'
    # axial and torsional rigidity; the paper states their geometry only (section
    # 2: springs of 8 mm and 3 mm diameter, 0.5 mm wire). Defaults: the two
    # springs in parallel, from coil-spring theory (:func:`coil_spring_rigidities`,
    # SPRING_DEFAULTS); files without the keys get them.
    axial_rigidity: float = _q("N", 1.0, "axial rigidity EA of the backbone (springs in "
                               "parallel)", low=0.0, low_open=True, default=math.nan)
    torsional_rigidity: float = _q("N mm^2", MM * MM, "torsional rigidity GJ of the backbone",
                                   low=0.0, low_open=True, default=math.nan)
    # Section 4.1: "due to the holder the end-effector tip extends up to 55 mm",
    # 10 mm past the 45 mm the muscles guide; the catheter tip the paper measured
    # at (Fig. 13-20) is the end of this rigid link.
    tip_link_length: float = _q("mm", MM, "rigid tip holder / catheter past the guided "
                                "backbone", low=0.0, default=10 * MM)

    def __post_init__(self) -> None:
        # Defaults to four significant digits (what the spring data supports, and a
        # value a design file writes and reads back exactly).
        if isinstance(self.axial_rigidity, float) and math.isnan(self.axial_rigidity):
            object.__setattr__(self, "axial_rigidity",
                               float(f"{DEFAULT_SPRINGS.axial_rigidity:.4g}"))
        if isinstance(self.torsional_rigidity, float) and math.isnan(self.torsional_rigidity):
            object.__setattr__(self, "torsional_rigidity",
                               float(f"{DEFAULT_SPRINGS.torsional_rigidity:.4g}"))
        if not isinstance(self.muscle, MuscleGeometry):
            raise InputError(f"muscle must be a MuscleGeometry, got {type(self.muscle).__name__}")
        angles = tuple(float(a) for a in self.muscle_angles)
        if len(angles) != 3:
            raise InputError(f"muscle_angles needs 3 angles (R, G, B), got {len(angles)}")
        object.__setattr__(self, "muscle_angles", angles)
        if isinstance(self.segments, float) and self.segments.is_integer():
            object.__setattr__(self, "segments", int(self.segments))
        if not isinstance(self.segments, int) or isinstance(self.segments, bool):
            raise InputError(f"segments must be a whole number >= 1, got {self.segments!r}")
        _validate(self)
        if self.max_pressure > self.transducer_range:
            raise InputError(
                f"max_pressure = {self.max_pressure / KPA:.6g} kPa exceeds transducer_range "
                f"= {self.transducer_range / KPA:.6g} kPa"
            )
        if self.min_working_pressure >= self.max_pressure:
            raise InputError(
                f"min_working_pressure = {self.min_working_pressure / KPA:.6g} kPa must be "
                f"below max_pressure = {self.max_pressure / KPA:.6g} kPa"
            )

    def replace(self, **changes: Any) -> EndEffectorDesign:
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)

    def muscle_index(self, name: str) -> int:
        """Index (0, 1, 2) of muscle ``name`` (``"R"``, ``"G"`` or ``"B"``)."""
        try:
            return MUSCLE_NAMES.index(name.upper())
        except (ValueError, AttributeError):
            raise InputError(
                f"unknown muscle {name!r}; choose one of {', '.join(MUSCLE_NAMES)}"
            ) from None


@dataclass(frozen=True)
class SpringRigidities:
    """Rigidities of a backbone made of open-coiled helical springs (SI: N, N m^2)."""

    axial_rigidity: float        #: EA = k_axial L (N)
    flexural_rigidity: float     #: EI (N m^2)
    torsional_rigidity: float    #: GJ (N m^2)


def coil_spring_rigidities(springs, youngs_modulus: float = 193e9,
                           shear_modulus: float = 69e9) -> SpringRigidities:
    """Rigidities of open-coiled helical springs in parallel, per unit length of backbone.

    ``springs``: ``(wire_diameter_m, mean_coil_diameter_m, pitch_m)`` per spring.
    Coil-spring theory for small pitch angles (Wahl, *Mechanical Springs*, 1963,
    ch. 2 and 9; Timoshenko & Gere, *Theory of Elastic Stability*, 1961, s. 2.19):
    a spring of ``n = L / p`` active turns has axial stiffness
    ``k = G d^4 / (8 D^3 n)``, so ``EA = k L = G d^4 p / (8 D^3)``; bending
    ``EI = 2 E I_w p / (pi D (2 + nu))``; twist about its axis (the wire bends)
    ``GJ = E I_w p / (pi D)``, with ``I_w = pi d^4 / 64`` and
    ``nu = E / 2G - 1``. Defaults: stainless spring wire (AISI 302, E = 193 GPa,
    G = 69 GPa, ASM Handbook vol. 1).
    """
    nu = youngs_modulus / (2.0 * shear_modulus) - 1.0
    ea = ei = gj = 0.0
    for d, dm, pitch in springs:
        iw = math.pi * d**4 / 64.0
        ea += shear_modulus * d**4 * pitch / (8.0 * dm**3)
        ei += 2.0 * youngs_modulus * iw * pitch / (math.pi * dm * (2.0 + nu))
        gj += youngs_modulus * iw * pitch / (math.pi * dm)
    return SpringRigidities(ea, ei, gj)


#: The paper's two springs (section 2): 8 mm and 3 mm outer diameter, 0.5 mm
#: wire (mean diameters 7.5 and 2.5 mm). The outer spring's pitch is one
#: segment, 3 mm (section 4.1: "the length of one segment is equal to the pitch
#: of the outer spring"); the inner spring's pitch is not stated: 1 mm is taken
#: (twice the wire, an open coil that compresses, as the paper says two
#: pressurised muscles compress it). EA = 38.33 N, GJ = 150.8 N mm^2; the springs'
#: own EI, 126 N mm^2, is below the measured 278 N mm^2 of the whole assembly
#: (the muscles' tubes and braid add to it), which is why the design keeps the
#: measured EI.
SPRING_DEFAULTS = ((0.5 * MM, 7.5 * MM, 3.0 * MM), (0.5 * MM, 2.5 * MM, 1.0 * MM))
DEFAULT_SPRINGS = coil_spring_rigidities(SPRING_DEFAULTS)


def flexural_rigidity_from_tip_load(force: float, deflection: float, length: float) -> float:
    """EI of a cantilever that deflects ``deflection`` under ``force`` at its tip, F L^3 / (3 d).

    The paper (section 4): "By applying a 0.1 N transverse load at the tip of
    the end-effector, a deflection of approximately 15 mm is obtained."
    """
    return force * length**3 / (3.0 * deflection)


# --------------------------------------------------------------------------- TOML

def _section_to_dict(obj) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for f in fields(obj):
        meta = f.metadata
        if meta.get("text"):
            out[f.name] = getattr(obj, f.name)
            continue
        if "unit" not in meta:
            continue
        value = getattr(obj, f.name)
        unit, scale = meta["unit"], meta["scale"]
        key = f.name if not unit else f"{f.name}_{_unit_suffix(unit)}"
        if isinstance(value, tuple):
            out[key] = [round(v / scale, 12) for v in value]
        elif isinstance(value, int):
            out[key] = value
        else:
            out[key] = value / scale if math.isfinite(value) else value
    return out


def _unit_suffix(unit: str) -> str:
    return unit.lower().replace("/", "_per_").replace(" ", "_").replace("^", "")


def _section_from_dict(cls, data: dict[str, Any], section: str) -> dict[str, Any]:
    known = {}
    for f in fields(cls):
        meta = f.metadata
        if meta.get("text"):
            known[f.name] = f
            continue
        if "unit" not in meta:
            continue
        key = f.name if not meta["unit"] else f"{f.name}_{_unit_suffix(meta['unit'])}"
        known[key] = f
    kwargs: dict[str, Any] = {}
    for key, value in data.items():
        if key not in known:
            raise InputError(
                f"unknown key {key!r} in [{section}]; known keys: {', '.join(sorted(known))}"
            )
        f = known[key]
        if f.metadata.get("text"):
            if not isinstance(value, str):
                raise InputError(f"{key} in [{section}] must be a name (text), got {value!r}")
            kwargs[f.name] = value
            continue
        scale = f.metadata["scale"]
        if isinstance(value, list):
            kwargs[f.name] = tuple(float(v) * scale for v in value)
        elif isinstance(value, bool) or not isinstance(value, (int, float)):
            raise InputError(f"{key} in [{section}] must be a number, got {value!r}")
        elif f.type in ("int", int):
            kwargs[f.name] = value
        else:
            kwargs[f.name] = float(value) * scale
    missing = [k for k, f in known.items()
               if f.name not in kwargs and f.default is dataclasses.MISSING]
    if missing:
        raise InputError(f"missing key(s) in [{section}]: {', '.join(missing)}")
    return kwargs


def design_to_dict(design: EndEffectorDesign) -> dict[str, Any]:
    """The design as nested dicts in the file units (mm, kPa, MPa, degrees)."""
    return {"end_effector": _section_to_dict(design), "muscle": _section_to_dict(design.muscle)}


def design_key(design: EndEffectorDesign, **extra: Any) -> str:
    """A stable hex key (24 digits) of the design and any extra settings (what a cache is of)."""
    import hashlib
    import json

    payload = {"design": design_to_dict(design), "extra": extra}
    text = json.dumps(payload, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:24]


def design_from_dict(data: dict[str, Any]) -> EndEffectorDesign:
    """Build a design from :func:`design_to_dict`'s layout, validating every value."""
    for section in ("end_effector", "muscle"):
        if section not in data or not isinstance(data[section], dict):
            raise InputError(f"design file needs a [{section}] table")
    muscle = MuscleGeometry(**_section_from_dict(MuscleGeometry, data["muscle"], "muscle"))
    kwargs = _section_from_dict(EndEffectorDesign, data["end_effector"], "end_effector")
    return EndEffectorDesign(muscle=muscle, **kwargs)


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(round(value, 12))
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    raise TypeError(f"cannot write {value!r} to TOML")


def dumps_toml(data: dict[str, dict[str, Any]], header: str = "") -> str:
    """Write a two-level dict (tables of scalars and arrays) as TOML."""
    lines = [f"# {line}" for line in header.splitlines()] if header else []
    for table, values in data.items():
        if lines:
            lines.append("")
        lines.append(f"[{table}]")
        for key, value in values.items():
            lines.append(f"{key} = {_toml_value(value)}")
    return "\n".join(lines) + "\n"


def load_design(path: str | Path) -> EndEffectorDesign:
    """Read a design TOML file (see ``presets/paper_prototype.toml`` for the layout)."""
    p = Path(path)
    text = read_text(p, "design file")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"design file {str(p)!r} is not valid TOML: {exc}") from None
    return design_from_dict(data)


def save_design(design: EndEffectorDesign, path: str | Path, header: str = "") -> Path:
    """Write ``design`` as TOML in file units; :func:`load_design` reads it back exactly.

    A new file is readable by its owner and group only (0640, less the umask); a path
    that is a folder or cannot be written is refused with :class:`InputError`.
    """
    out = check_writable_path(path, "design file")
    write_private_text(out, dumps_toml(design_to_dict(design), header), mode=0o640)
    return out


#: The named designs shipped with softcath (``presets/NAME.toml``), the default first:
#: ``paper_prototype`` is the paper's device with physically possible values;
#: ``paper_scheme`` holds the values the paper's own scheme (eq. (10) and the
#: section 4 iteration) needs to reproduce Table 1, some outside the device.
PRESETS: tuple[str, ...] = ("paper_prototype", "paper_scheme")


def load_preset(name: str) -> EndEffectorDesign:
    """The shipped design called ``name`` (one of :data:`PRESETS`)."""
    if name not in PRESETS:
        raise InputError(f"unknown preset {name!r}; choose one of {', '.join(PRESETS)}")
    text = resources.files("softcath").joinpath("presets", f"{name}.toml").read_text("utf-8")
    return design_from_dict(tomllib.loads(text))


#: The paper's prototype (sections 2-4, Fig. 6-8); see ``presets/paper_prototype.toml``.
PAPER_PROTOTYPE: EndEffectorDesign = load_preset("paper_prototype")

#: The paper-scheme reproduction: the values with which the paper's eq. (10)
#: and its section 4 iteration reproduce Table 1 (``presets/paper_scheme.toml``).
#: Not a physical device: its muscle offset lies outside the 8 mm body and its
#: load step is held by braid friction (docs/design-gaps.md).
PAPER_SCHEME: EndEffectorDesign = load_preset("paper_scheme")
