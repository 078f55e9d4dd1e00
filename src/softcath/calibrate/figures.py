"""Stated figures as calibration data: what the paper measured, each with its uncertainty.

Paper: Ashwin K. P. and A. Ghosal, "A soft-robotic end-effector for
independently actuating endoscopic catheters", ASME Journal of Mechanisms and
Robotics (JMR-19-1015). A paper (or a data sheet) states single numbers, not
tables: a free contraction at one pressure, a stiffness, a bending test, one
tip deflection. A :class:`FigureTable` holds such figures, each with a
standard uncertainty ``sigma`` in its own unit, and the calibration fits the
residuals ``(model - value) / sigma`` (dimensionless): a fit in which every
figure counts by how well it is known.

Kinds of figure (``kind`` in the file), and how the model predicts each:

========================  ======  ===============================================
``free_contraction``      mm      MPAM contraction at ``pressure_kpa`` without load
``stiffness``             N/mm    dF/dl of the MPAM at ``pressure_kpa``, at its free
                                  length (Fig. 8's slope)
``bending_deflection``    mm      cantilever tip deflection under ``force_n`` at the
                                  tip of the end-effector, F L^3 / 3 EI (section 4)
``tip_deflection``        mm      distance of the backbone tip from the un-actuated
                                  tip at ``pressures_kpa`` (R, G, B), on the rod
                                  backbone (guided tendons, ``--model rod``)
``tip_lateral``           mm      distance of the tip from the un-actuated axis
``blocked_tip_force``     N       lateral force on the catheter tip that holds it on
                                  the axis, one muscle at ``pressure_kpa`` (section
                                  5.3; :func:`softcath.kinematics.contact.blocked_tip_force`)
========================  ======  ===============================================

File layout (TOML, ``.toml``): one ``[[figure]]`` table per figure with
``kind``, ``value``, ``sigma`` (both in the kind's unit), ``source`` (where it
is stated) and the condition of its kind (``pressure_kpa``, ``force_n`` or
``pressures_kpa = [R, G, B]``). softcath ships the paper's figures as
``softcath/data/calibration/paper_figures.toml``.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..design import EndEffectorDesign
from ..errors import InputError
from ..fileio import read_text
from ..units import KPA, MM

__all__ = ["FIGURE_KINDS", "Figure", "FigureTable", "load_figures", "predict_figure",
           "KINEMATIC_KINDS"]

#: kind -> (unit, SI factor of the unit, condition key, what).
FIGURE_KINDS: dict[str, tuple[str, float, str, str]] = {
    "free_contraction": ("mm", MM, "pressure_kpa", "MPAM free contraction"),
    "stiffness": ("N/mm", 1 / MM, "pressure_kpa", "MPAM stiffness at its free length"),
    "bending_deflection": ("mm", MM, "force_n", "tip deflection under a tip load"),
    "tip_deflection": ("mm", MM, "pressures_kpa", "tip displacement from the un-actuated tip"),
    "tip_lateral": ("mm", MM, "pressures_kpa", "tip distance from the un-actuated axis"),
    "blocked_tip_force": ("N", 1.0, "pressure_kpa", "lateral tip force, tip held on the axis"),
}

#: Kinds that depend on the end-effector (a, EI, angles), not on the muscle alone.
KINEMATIC_KINDS = frozenset({"bending_deflection", "tip_deflection", "tip_lateral",
                             "blocked_tip_force"})


@dataclass(frozen=True)
class Figure:
    """One stated figure (value and sigma in the kind's unit; condition in kPa or N)."""

    kind: str
    value: float
    sigma: float
    source: str
    pressure_kpa: float = math.nan
    force_n: float = math.nan
    pressures_kpa: tuple[float, float, float] | None = None

    @property
    def unit(self) -> str:
        return FIGURE_KINDS[self.kind][0]

    def label(self) -> str:
        what = FIGURE_KINDS[self.kind][3]
        if self.pressures_kpa is not None:
            cond = "R/G/B " + "/".join(f"{p:g}" for p in self.pressures_kpa) + " kPa"
        elif not math.isnan(self.pressure_kpa):
            cond = f"{self.pressure_kpa:g} kPa"
        else:
            cond = f"{self.force_n:g} N"
        return f"{what}, {cond}"


@dataclass(frozen=True)
class FigureTable:
    """Stated figures from one file (see the module doc)."""

    source: str
    figures: tuple[Figure, ...]

    kind = "figures"

    def __len__(self) -> int:
        return len(self.figures)

    @property
    def kinematic(self) -> bool:
        """Some figure depends on the end-effector, not only on the muscle."""
        return any(f.kind in KINEMATIC_KINDS for f in self.figures)


def _number(entry: dict, key: str, where: str, k: int, *, low=None) -> float:
    if key not in entry:
        raise InputError(f"{where}: figure {k} ({entry.get('kind', '?')}) needs {key!r}")
    v = entry[key]
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise InputError(f"{where}: figure {k}: {key} must be a finite number, got {v!r}")
    if low is not None and v <= low:
        raise InputError(f"{where}: figure {k}: {key} = {v:g} must be above {low:g}")
    return float(v)


def _read_toml(p: Path) -> dict:
    text = read_text(p, "figure file")
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"figure file {str(p)!r} is not valid TOML: {exc}") from None


def load_figures(path: str | Path) -> FigureTable:
    """Read a TOML file of ``[[figure]]`` tables (module doc), checking every entry."""
    where = str(Path(path))
    data = _read_toml(Path(path))
    entries = data.get("figure")
    if not isinstance(entries, list) or not entries:
        raise InputError(f"{where}: no [[figure]] tables; each figure has kind, value, sigma, "
                         "source and its condition")
    out = []
    for k, e in enumerate(entries, start=1):
        kind = e.get("kind")
        if kind not in FIGURE_KINDS:
            raise InputError(f"{where}: figure {k}: unknown kind {kind!r}; choose one of "
                             f"{', '.join(FIGURE_KINDS)}")
        unknown = set(e) - {"kind", "value", "sigma", "source", "pressure_kpa", "force_n",
                            "pressures_kpa", "note"}
        if unknown:
            raise InputError(f"{where}: figure {k}: unknown key(s) {', '.join(sorted(unknown))}")
        value = _number(e, "value", where, k)
        sigma = _number(e, "sigma", where, k, low=0.0)
        source = str(e.get("source", "")).strip()
        if not source:
            raise InputError(f"{where}: figure {k}: say where the figure is stated (source)")
        cond = FIGURE_KINDS[kind][2]
        fig: dict = {"kind": kind, "value": value, "sigma": sigma, "source": source}
        if cond == "pressures_kpa":
            tri = e.get("pressures_kpa")
            if not isinstance(tri, list) or len(tri) != 3:
                raise InputError(f"{where}: figure {k}: pressures_kpa must be [R, G, B] in kPa")
            vals = tuple(float(v) for v in tri)
            if any(not 0.0 <= v <= 1034.0 for v in vals):
                raise InputError(f"{where}: figure {k}: pressures_kpa {list(vals)} outside "
                                 "[0, 1034] kPa (Pa or psi?)")
            fig["pressures_kpa"] = vals
        elif cond == "pressure_kpa":
            v = _number(e, "pressure_kpa", where, k)
            if not 0.0 < v <= 1034.0:
                raise InputError(f"{where}: figure {k}: pressure_kpa = {v:g} outside "
                                 "(0, 1034] kPa (Pa or psi?)")
            fig["pressure_kpa"] = v
        else:
            fig["force_n"] = _number(e, "force_n", where, k, low=0.0)
        out.append(Figure(**fig))
    return FigureTable(where, tuple(out))


def _free_stiffness(law, muscle, p_pa: float) -> float:
    """dF/dl (N/m) at the free length: central difference of the law's force."""
    c = float(law.contraction(muscle, p_pa, 0.0))
    length = muscle.length - c
    h = 1e-6
    f = np.asarray(law.force(muscle, p_pa, np.array([length - h, length + h])), dtype=float)
    return float((f[1] - f[0]) / (2 * h))


def rod_pose(design: EndEffectorDesign, pressures_pa, law_name: str | None = None):
    """The rod model's reference pose (:mod:`softcath.kinematics.models`, ``"rod"``)."""
    from ..kinematics.models import get_backbone_model

    return get_backbone_model("rod", mpam_model=law_name).pose(
        design, np.asarray(pressures_pa, dtype=float), fast=False, polylines=False)


def predict_figure(design: EndEffectorDesign, figure: Figure, law=None) -> float:
    """The design's value of ``figure`` in the figure's unit (module doc)."""
    from ..mpam import get_model

    law = get_model(design.muscle.law) if law is None else law
    name = getattr(law, "name", None)
    muscle = design.muscle
    scale = FIGURE_KINDS[figure.kind][1]
    if figure.kind == "free_contraction":
        si = float(law.contraction(muscle, figure.pressure_kpa * KPA, 0.0))
    elif figure.kind == "stiffness":
        si = _free_stiffness(law, muscle, figure.pressure_kpa * KPA)
    elif figure.kind == "bending_deflection":
        si = figure.force_n * design.beam_length ** 3 / (3.0 * design.flexural_rigidity)
    elif figure.kind in ("tip_deflection", "tip_lateral"):
        pose = rod_pose(design, [v * KPA for v in figure.pressures_kpa], name)
        si = float(pose.deflection_m) if figure.kind == "tip_deflection" else \
            float(np.hypot(*np.asarray(pose.tip_m)[:2]))
    else:
        from ..kinematics.contact import blocked_tip_force

        si = blocked_tip_force(design, [figure.pressure_kpa * KPA, 0.0, 0.0],
                               mpam_model=name).blocked_force_n
    return si / scale
