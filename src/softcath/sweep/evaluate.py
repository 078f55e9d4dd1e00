"""The figures of one design: workspace size, largest deflection, tip force (section 4-5).

For each design the muscle-beam equilibrium of one muscle is solved at every
pressure of the grid, as one vectorised batch (:func:`softcath.kinematics.
single_muscle_curve`, Fig. 20); every muscle shares the geometry, so one
curve serves all three, and its tip at p_max gives the hexagon of Fig. 21
(:class:`softcath.inverse.ProjectedWorkspace`):

==========================  ===================================================
``workspace_area_mm2``      area of the projected hexagon of Fig. 21 (vertices
                            ``A_i e_i`` and ``A_i e_i + A_j e_j``), shoelace formula
``hexagon_radius_mm``       its farthest vertex, ``max{A_i, |A_i e_i + A_j e_j|}``
                            (section 5.2, the thumb-stick scale)
``max_deflection_mm``       largest distance of the tip from the un-actuated tip
                            over the pressures (one muscle)
``max_radial_mm``           largest distance of the tip from the axis (Fig. 20:
                            "about 25 mm ... at 827 kPa")
``tip_force_n``             blocked lateral force at the tip at the largest pressure:
                            the muscle held at its rest length pulls with
                            ``F_b = force(p_max, l_0)``, a moment ``F_b a`` about the
                            base, which the paper's beam (section 4, step 4:
                            ``delta_e = M L^2 / 3 EI``, a tip load ``M / L``) takes as a
                            tip load ``F_b a / L`` (section 5.3 measured 0.2 N)
``muscle_force_n``          equilibrium load of the muscle at p_max (Table 1's F*)
``contraction_mm``          equilibrium contraction at p_max
``free_contraction_mm``     contraction at p_max without load
==========================  ===================================================

The MPAM model is the model's direct (vectorised) solve, not the bicubic
table of :func:`softcath.mpam.fast_contraction`: a table takes seconds to
build per muscle and a sweep changes the muscle with every design.

That is the backbone model ``paper`` (the paper's section 4 scheme). Any other
backbone model (``backbone="rod"``, :mod:`softcath.kinematics.models`) is
asked through its interface, exactly (``pose(..., fast=False)``: for the rod
the uniform arc, no table per design), with the MPAM law given by name
(``mpam_model`` of the model), and its figures are its own: each muscle alone
at ``p_max`` gives ``A_i`` and ``e_i`` of the hexagon (a passive muscle the
bend stretches pulls back, so the three can differ); deflection and radial
distance are those of the tip of the guided part; ``tip_force_n`` is the
blocked lateral force on the catheter tip
(:func:`softcath.kinematics.blocked_tip_force`, rod solves under a tip
force) for a model that takes a wrench, NaN for one that does not.

:func:`evaluate_design_reference` computes the same figures one pressure at a
time with the scalar solvers and the hexagon of
:func:`softcath.kinematics.workspace`; a test holds the two together.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from ..design import EndEffectorDesign, MuscleGeometry
from ..errors import SoftcathError
from ..units import KPA, MM

__all__ = ["FIGURES", "CURVE_COLUMNS", "evaluate_design", "evaluate_design_reference",
           "evaluate_chunk", "polygon_area", "model_instance"]

#: Per-design figures (column name with its unit -> meaning); see the module docstring.
FIGURES: dict[str, str] = {
    "workspace_area_mm2": "area of the projected workspace hexagon (Fig. 21)",
    "hexagon_radius_mm": "farthest hexagon vertex (section 5.2)",
    "max_deflection_mm": "largest tip displacement, one muscle (Fig. 20)",
    "max_radial_mm": "largest distance of the tip from the axis (Fig. 20)",
    "tip_force_n": "blocked lateral tip force at the largest pressure (section 5.3)",
    "muscle_force_n": "equilibrium muscle load at the largest pressure (Table 1 F*)",
    "contraction_mm": "equilibrium contraction at the largest pressure",
    "free_contraction_mm": "free contraction at the largest pressure",
}

#: Per-pressure columns of a design's curve (with ``--curves``).
CURVE_COLUMNS = ("pressure_kpa", "deflection_mm", "radial_mm", "force_n", "contraction_mm")


def model_instance(model):
    """The MPAM model object for a name (or the object itself)."""
    if isinstance(model, str):
        from ..mpam import get_model

        return get_model(model)
    return model


def polygon_area(vertices: np.ndarray) -> float:
    """Area of a simple polygon (n, 2), any orientation (shoelace formula)."""
    v = np.asarray(vertices, dtype=float)
    x, y = v[:, 0], v[:, 1]
    return 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))


@lru_cache(maxsize=256)
def _blocked_force(muscle: MuscleGeometry, pressure: float, model) -> float:
    # Cached per muscle: sweeps of the offset, EI, angles or segments share it.
    from ..errors import InputError

    try:
        return float(model_instance(model).force(muscle, pressure, muscle.length))
    except InputError:
        # The muscle lengthens at this pressure (below its critical pressure):
        # held at l_0 it pushes rather than pulls; no contracting force.
        return 0.0


def _contraction_fn(muscle: MuscleGeometry, model):
    m = model_instance(model)

    def contraction(p, f):
        return m.contraction(muscle, p, f)

    return contraction


def _nan_figures(curves: bool, n: int, error: str) -> dict:
    out = {k: math.nan for k in FIGURES}
    out["converged"] = False
    out["error"] = error
    if curves:
        out["curve"] = {c: np.full(n, np.nan) for c in CURVE_COLUMNS}
    return out


def _hexagon(design: EndEffectorDesign, reach: float, tip_xy) -> np.ndarray | None:
    """Fig. 21's hexagon from one muscle's tip at p_max (all three share the geometry).

    Muscle k deflects like R turned by its angle difference: the same reach, the
    direction ``angle_k + (direction of R's tip - angle_R)``. The vertices come
    from the inverse kinematics' own :class:`~softcath.inverse.ProjectedWorkspace`;
    None when it refuses (no deflection, or directions that do not surround
    the axis, where the paper's hexagon is not defined).
    """
    from ..errors import InputError
    from ..inverse.hexagon import ProjectedWorkspace

    angles = np.asarray(design.muscle_angles)
    turn = math.atan2(float(tip_xy[1]), float(tip_xy[0])) - angles[0]
    try:
        return ProjectedWorkspace(np.full(3, reach), angles + turn).vertices_m
    except InputError:
        return None


def _evaluate_backbone(design: EndEffectorDesign, p: np.ndarray, law: str, backbone: str,
                       curves: bool) -> dict:
    """:func:`evaluate_design` for a backbone model other than the paper's (module doc)."""
    from ..inverse.hexagon import ProjectedWorkspace
    from ..kinematics import blocked_tip_force, get_backbone_model

    k = int(np.argmax(p))
    pmax = float(p[k])
    try:
        bm = get_backbone_model(backbone, mpam_model=law)
        rows = np.zeros((p.size + 3, 3))
        rows[:p.size, 0] = p
        rows[p.size:] = np.diag(np.full(3, pmax))
        pose = bm.pose(design, rows, fast=False, polylines=False)
        tips = np.asarray(pose.tip_m, dtype=float)
        free = float(np.asarray(model_instance(law).contraction(design.muscle, pmax, 0.0)))
        tip_force = (blocked_tip_force(design, rows[p.size], mpam_model=law).blocked_force_n
                     if bm.takes_wrench else math.nan)
    except (SoftcathError, ValueError, ArithmeticError) as exc:
        return _nan_figures(curves, p.size, f"{type(exc).__name__}: {exc}")
    top = np.array([0.0, 0.0, design.backbone_length])
    curve, alone = tips[:p.size], tips[p.size:]
    deflection = np.linalg.norm(curve - top, axis=-1)
    radial = np.hypot(curve[:, 0], curve[:, 1])
    try:
        hexagon = ProjectedWorkspace(np.hypot(alone[:, 0], alone[:, 1]),
                                     np.arctan2(alone[:, 1], alone[:, 0])).vertices_m
    except SoftcathError:
        hexagon = None
    force = np.asarray(pose.forces_n, dtype=float)[:p.size, 0]
    contraction = design.muscle.length - np.asarray(pose.mpam_lengths_m, dtype=float)[:p.size, 0]
    out = {
        "workspace_area_mm2": math.nan if hexagon is None else polygon_area(hexagon) / MM**2,
        "hexagon_radius_mm": math.nan if hexagon is None else
        float(np.max(np.linalg.norm(hexagon, axis=1))) / MM,
        "max_deflection_mm": float(np.max(deflection)) / MM,
        "max_radial_mm": float(np.max(radial)) / MM,
        "tip_force_n": tip_force,
        "muscle_force_n": float(force[k]),
        "contraction_mm": float(contraction[k]) / MM,
        "free_contraction_mm": free / MM,
        "converged": bool(np.all(pose.converged)),
        "error": "",
    }
    if curves:
        out["curve"] = {"pressure_kpa": p / KPA, "deflection_mm": deflection / MM,
                        "radial_mm": radial / MM, "force_n": force.copy(),
                        "contraction_mm": contraction / MM}
    return out


def evaluate_design(design: EndEffectorDesign, pressures_pa, model, *,
                    curves: bool = False, backbone: str | None = None) -> dict:
    """The figures of :data:`FIGURES` for one design (a dict of floats, ``converged``, ``error``).

    ``pressures_pa``: the grid (N,) in [0, design.max_pressure]; its largest
    value is "p_max" of the figures. A design the model cannot solve (a
    contraction that leaves no muscle) gets NaN figures and the reason in
    ``error``; a design without a hexagon (no deflection at p_max, or muscles
    that do not surround the axis) NaN workspace figures. ``backbone``: the
    backbone model (``"paper"``, ``"rod"``, ...; module doc; default
    :data:`softcath.kinematics.models.DEFAULT_BACKBONE`); with one other than
    the paper's, ``model`` is the name of the MPAM law.
    """
    from ..kinematics import single_muscle_curve
    from ..kinematics.models import DEFAULT_BACKBONE

    backbone = DEFAULT_BACKBONE if backbone is None else backbone
    p = np.asarray(pressures_pa, dtype=float)
    if backbone != "paper":
        return _evaluate_backbone(design, p, model, backbone, curves)
    k = int(np.argmax(p))
    pmax = float(p[k])
    contraction = _contraction_fn(design.muscle, model)
    try:
        curve = single_muscle_curve(design, 0, p, contraction=contraction)
        free = float(np.asarray(contraction(pmax, 0.0)))
        blocked = _blocked_force(design.muscle, pmax, model)
    except (SoftcathError, ValueError, ArithmeticError) as exc:
        return _nan_figures(curves, p.size, f"{type(exc).__name__}: {exc}")
    hexagon = _hexagon(design, float(curve.radial_m[k]), curve.projected_tip_m[k])
    out = {
        "workspace_area_mm2": math.nan if hexagon is None else polygon_area(hexagon) / MM**2,
        "hexagon_radius_mm": math.nan if hexagon is None else
        float(np.max(np.linalg.norm(hexagon, axis=1))) / MM,
        "max_deflection_mm": float(np.max(curve.deflection_m)) / MM,
        "max_radial_mm": float(np.max(curve.radial_m)) / MM,
        "tip_force_n": blocked * design.muscle_offset / design.beam_length,
        "muscle_force_n": float(curve.force_n[k]),
        "contraction_mm": float(curve.contraction_m[k]) / MM,
        "free_contraction_mm": free / MM,
        "converged": bool(np.all(curve.converged)),
        "error": "",
    }
    if curves:
        out["curve"] = {"pressure_kpa": p / KPA, "deflection_mm": curve.deflection_m / MM,
                        "radial_mm": curve.radial_m / MM, "force_n": curve.force_n.copy(),
                        "contraction_mm": curve.contraction_m / MM}
    return out


def evaluate_design_reference(design: EndEffectorDesign, pressures_pa, model) -> dict:
    """:func:`evaluate_design` one pressure at a time (scalar solvers; the reference).

    The hexagon comes from :func:`softcath.kinematics.workspace` (each muscle
    solved on its own at p_max, the kinematics' construction of Fig. 21).
    """
    from ..kinematics import solve_pose, workspace

    p = [float(v) for v in np.asarray(pressures_pa, dtype=float)]
    contraction = _contraction_fn(design.muscle, model)
    defl, radial = [], []
    for v in p:
        pose = solve_pose(design, [v, 0.0, 0.0], contraction=contraction)
        defl.append(float(pose.deflection_m))
        radial.append(math.hypot(float(pose.tip_m[0]), float(pose.tip_m[1])))
    pmax = max(p)
    last = solve_pose(design, [pmax, 0.0, 0.0], contraction=contraction)
    hexagon = workspace(design, samples=2, contraction=contraction,
                        max_pressure_pa=pmax).hexagon_m
    m = model_instance(model)
    try:
        blocked = float(m.force(design.muscle, pmax, design.muscle.length))
    except ValueError:
        blocked = 0.0
    eq = last.equilibria[0]
    return {
        "workspace_area_mm2": polygon_area(hexagon) / MM**2,
        "hexagon_radius_mm": max(math.hypot(*v) for v in hexagon) / MM,
        "max_deflection_mm": max(defl) / MM,
        "max_radial_mm": max(radial) / MM,
        "tip_force_n": blocked * design.muscle_offset / design.beam_length,
        "muscle_force_n": eq.force_n,
        "contraction_mm": eq.contraction_m / MM,
        "free_contraction_mm": float(m.contraction(design.muscle, pmax, 0.0)) / MM,
    }


def evaluate_chunk(designs, pressures_pa, model, curves: bool = False,
                   backbone: str | None = None) -> dict:
    """:func:`evaluate_design` for a list of designs; arrays in the order given.

    This is the unit of work of a sweep, locally and on a Dask cluster alike.
    """
    rows = [evaluate_design(d, pressures_pa, model, curves=curves, backbone=backbone)
            for d in designs]
    out: dict = {k: np.array([r[k] for r in rows], dtype=float) for k in FIGURES}
    out["converged"] = np.array([r["converged"] for r in rows], dtype=bool)
    out["error"] = [r["error"] for r in rows]
    if curves:
        out["curve"] = {c: np.stack([r["curve"][c] for r in rows]) for c in CURVE_COLUMNS}
    return out
