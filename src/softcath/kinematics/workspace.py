"""Workspace of the tip over the whole pressure range (section 5.1, Fig. 20 and 21).

:func:`single_muscle_curve` is the deflection-vs-pressure curve of one muscle
(Fig. 20), the look-up table the inverse kinematics interpolates.
:func:`workspace` samples every pair of muscles over ``[0, p_max]^2`` and
returns the tip surface, its front-view projection and the paper's hexagon
(Fig. 21): with ``A_i`` the projected deflection of muscle ``i`` alone at the
largest pressure and ``e_i`` its direction, the hexagon has the vertices
``A_i e_i`` and ``A_i e_i + A_j e_j`` for neighbouring muscles, in
counter-clockwise order starting at R.

Every muscle shares one geometry, so the single-muscle equilibria on the
pressure grid are computed once and reused for every pair.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..design import EndEffectorDesign
from ..errors import InputError, check_choice
from ..units import KPA
from . import equilibrium as eq
from . import pose as ps
from .batch import assemble, solve_rows
from .inputs import PaperSettings, check_pressures
from .placement import unit_dirs

__all__ = ["SingleMuscleCurve", "WorkspaceResult", "single_muscle_curve", "workspace",
           "model_workspace", "hexagon_vertices"]


@dataclass(frozen=True)
class SingleMuscleCurve:
    """One muscle alone over a range of pressures (arrays of shape ``(N,)`` unless said)."""

    muscle_index: int
    pressures_pa: np.ndarray     #: Pa
    tip_m: np.ndarray            #: (N, 3) m
    projected_tip_m: np.ndarray  #: (N, 2) m, front view (x, y)
    deflection_m: np.ndarray     #: m, distance of the tip from its un-actuated position
    radial_m: np.ndarray         #: m, distance of the tip from the axis (|projected_tip_m|)
    force_n: np.ndarray          #: N, equilibrium axial load
    contraction_m: np.ndarray    #: m, equilibrium contraction
    converged: np.ndarray


@dataclass(frozen=True)
class WorkspaceResult:
    """The sampled workspace and the hexagon of Fig. 21 (m, rad)."""

    A_m: np.ndarray              #: (3,) m, projected deflection of R, G, B alone at p_max
    directions_rad: np.ndarray   #: (3,) rad, direction e_1..e_3 of that deflection, from +x
    hexagon_m: np.ndarray        #: (6, 2) m, vertices, counter-clockwise from A_R e_R
    max_deflection_m: float      #: m, largest distance of the tip from its un-actuated position
    max_radial_m: float          #: m, largest distance of the tip from the axis
    pair_corners_m: np.ndarray   #: (3, 2) m, modelled tip of pairs (R,G), (G,B), (B,R) at p_max
    pressures_pa: np.ndarray     #: (M, 3) the sampled pressure triples (Pa)
    tips_m: np.ndarray           #: (M, 3) m, the tip surface
    deflection_m: np.ndarray     #: (M,) m
    converged: bool
    curve_pressures_pa: np.ndarray  #: (K,) Pa, grid of the single-muscle curves (Fig. 20)
    curve_deflection_m: np.ndarray  #: (K,) m, deflection of one muscle alone (all share it)
    combine: str = ps.DEFAULT_COMBINE  #: how the pairs were combined (solve_pose's combine)
    #: pairs whose equivalent force eq. (10)'s geometry cannot balance (then not converged)
    at_limit: int = 0

    @property
    def projected_m(self) -> np.ndarray:
        """The tip surface seen from the front, (M, 2) m."""
        return self.tips_m[:, :2]


def _grid_equilibria(design, pressures, method, contraction):
    p = np.asarray(pressures, dtype=float)
    opts = PaperSettings(method=method, contraction=contraction,
                         tolerance=eq.DEFAULT_TOLERANCE,
                         max_iterations=eq.DEFAULT_MAX_ITERATIONS)
    forces, contr, u, conv, back2, musc2 = solve_rows(
        design, np.stack([p, np.zeros_like(p), np.zeros_like(p)], axis=-1), opts)
    return forces[:, 0], contr[:, 0], u[:, 0], conv, back2[0], musc2[0]


def single_muscle_curve(design: EndEffectorDesign, muscle_index: int, pressures_pa, *,
                        method: str = "fast", contraction: eq.ContractionFn | None = None
                        ) -> SingleMuscleCurve:
    """Tip of muscle ``muscle_index`` (0 R, 1 G, 2 B) alone at each pressure (Fig. 20)."""
    check_choice("method", method, ps.POSE_METHODS)
    if isinstance(muscle_index, bool) or muscle_index not in (0, 1, 2):
        raise InputError(f"muscle_index must be 0 (R), 1 (G) or 2 (B), got {muscle_index!r}")
    p = np.atleast_1d(np.asarray(pressures_pa, dtype=float))
    if p.ndim != 1:
        raise InputError(f"pressures need shape (N,), got {p.shape}")
    triple = np.zeros((p.size, 3))
    triple[:, muscle_index] = p
    check_pressures(design, triple)
    if contraction is None:
        contraction = eq.default_contraction(design, method)
    res = ps.solve_pose(design, triple, method, contraction=contraction, polylines=False)
    return SingleMuscleCurve(muscle_index, p, res.tip_m, res.tip_m[:, :2], res.deflection_m,
                             np.hypot(res.tip_m[:, 0], res.tip_m[:, 1]),
                             res.forces_n[:, muscle_index], res.contractions_m[:, muscle_index],
                             res.converged)


#: Most pressures per axis :func:`workspace` samples (3 x 400^2 = 480,000 poses; the
#: default is 58): a bound, so that a typo fails with a message instead of running out of memory.
MAX_SAMPLES = 400


def _check_samples(samples) -> None:
    if isinstance(samples, bool) or not isinstance(samples, (int, np.integer)) \
            or not 2 <= samples <= MAX_SAMPLES:
        raise InputError(f"samples = {samples!r} pressures per axis is out of range; allowed "
                         f"whole numbers [2, {MAX_SAMPLES}] (3 x samples^2 poses)")


def workspace(design: EndEffectorDesign, *, samples: int = 58, method: str = "fast",
              contraction: eq.ContractionFn | None = None,
              max_pressure_pa: float | None = None,
              combine: str = ps.DEFAULT_COMBINE) -> WorkspaceResult:
    """Sample all pairs of muscles on a ``samples x samples`` grid of [0, p_max] (Fig. 21).

    ``samples = 58`` gives 3 x 58^2 = 10,092 pressure pairs. ``max_pressure_pa``
    defaults to the design's largest pressure (827 kPa for the paper's).
    ``combine`` is :func:`~softcath.kinematics.solve_pose`'s (how a pair is combined).
    """
    check_choice("method", method, ps.POSE_METHODS)
    check_choice("combine", combine, ps.COMBINE_METHODS)
    _check_samples(samples)
    pmax = design.max_pressure if max_pressure_pa is None else float(max_pressure_pa)
    if not (np.isfinite(pmax) and 0 < pmax <= design.max_pressure):
        raise InputError(f"max pressure = {pmax / KPA:.6g} kPa is out of range; allowed "
                         f"(0, {design.max_pressure / KPA:.6g}] kPa")
    if contraction is None:
        contraction = eq.default_contraction(design, method)
    grid = np.linspace(0.0, pmax, int(samples))
    f, c, u, conv, b2, m2 = _grid_equilibria(design, grid, method, contraction)
    s = grid.size
    ii, jj = np.meshgrid(np.arange(s), np.arange(s), indexing="ij")
    ii, jj = ii.ravel(), jj.ravel()
    dirs = unit_dirs(design)
    pressures, tips, corners = [], [], []
    limited = 0
    for a, b in ((0, 1), (1, 2), (2, 0)):
        rows = ii.size
        forces = np.zeros((rows, 3))
        uu = np.ones((rows, 3))
        forces[:, a], forces[:, b] = f[ii], f[jj]
        uu[:, a], uu[:, b] = u[ii], u[jj]
        # Only the tip is kept: compose the last three nodes (tip and tangent).
        back2 = [None, None, None]
        back2[a], back2[b] = b2[ii, -3:], b2[jj, -3:]
        musc2 = [None, None, None]
        musc2[a], musc2[b] = m2[ii, -3:], m2[jj, -3:]
        back, _, _, _, lim = assemble(design, method, forces, uu, back2, musc2, last=3,
                                          combine=combine)
        limited += int(lim.sum())
        ptrip = np.zeros((rows, 3))
        ptrip[:, a], ptrip[:, b] = grid[ii], grid[jj]
        pressures.append(ptrip)
        tips.append(back[:, -1])
        corners.append(back[-1, -1, :2])  # both at p_max (last grid row)
    pressures = np.concatenate(pressures)
    tips = np.concatenate(tips)
    top = np.array([0.0, 0.0, design.backbone_length])
    defl = np.linalg.norm(tips - top, axis=-1)
    # A_i, e_i from one muscle alone at p_max: the planar profile turned to each muscle.
    r_max = b2[-1, -1, 0]
    A = np.full(3, abs(r_max))
    directions = np.arctan2(np.sign(r_max) * dirs[:, 1], np.sign(r_max) * dirs[:, 0])
    return WorkspaceResult(
        A_m=A, directions_rad=directions, hexagon_m=hexagon_vertices(A, directions),
        max_deflection_m=float(defl.max()), max_radial_m=float(np.hypot(tips[:, 0],
                                                                    tips[:, 1]).max()),
        pair_corners_m=np.array(corners), pressures_pa=pressures, tips_m=tips, deflection_m=defl,
        converged=bool(np.all(conv)) and limited == 0, curve_pressures_pa=grid,
        curve_deflection_m=np.hypot(b2[:, -1, 0], b2[:, -1, 1] - design.backbone_length),
        combine=combine, at_limit=limited)


def hexagon_vertices(A: np.ndarray, directions: np.ndarray) -> np.ndarray:
    """Fig. 21's hexagon: ``A_i e_i`` and ``A_i e_i + A_j e_j``, counter-clockwise from R."""
    vec = A[:, None] * np.stack([np.cos(directions), np.sin(directions)], axis=-1)
    order = [0] + sorted((1, 2), key=lambda k: (directions[k] - directions[0]) % (2 * np.pi))
    hexagon = []
    for n_, k in enumerate(order):
        nxt = order[(n_ + 1) % 3]
        hexagon.append(vec[k])
        hexagon.append(vec[k] + vec[nxt])
    return np.array(hexagon)


def model_workspace(design: EndEffectorDesign, model, *, samples: int = 58,
                    max_pressure_pa: float | None = None) -> WorkspaceResult:
    """:func:`workspace` for any backbone model (:class:`~.models.BackboneModel`).

    Pairs of muscles on a ``samples x samples`` grid of ``[0, p_max]`` through
    the model's fast ``tips``; ``A_i`` and ``e_i`` from each muscle alone at
    ``p_max``; the single-muscle curve (Fig. 20) of muscle R.
    """
    _check_samples(samples)
    pmax = design.max_pressure if max_pressure_pa is None else float(max_pressure_pa)
    if not (np.isfinite(pmax) and 0 < pmax <= design.max_pressure):
        raise InputError(f"max pressure = {pmax / KPA:.6g} kPa is out of range; allowed "
                         f"(0, {design.max_pressure / KPA:.6g}] kPa")
    grid = np.linspace(0.0, pmax, int(samples))
    ii, jj = np.meshgrid(np.arange(grid.size), np.arange(grid.size), indexing="ij")
    ii, jj = ii.ravel(), jj.ravel()
    pressures = []
    for a, b in ((0, 1), (1, 2), (2, 0)):
        ptrip = np.zeros((ii.size, 3))
        ptrip[:, a], ptrip[:, b] = grid[ii], grid[jj]
        pressures.append(ptrip)
    pressures = np.concatenate(pressures)
    tips, conv = model.tips(design, pressures)
    alone = np.diag(np.full(3, pmax))
    corners_p = np.array([[pmax, pmax, 0.0], [0.0, pmax, pmax], [pmax, 0.0, pmax]])
    curve_p = np.zeros((grid.size, 3))
    curve_p[:, 0] = grid
    extra, extra_conv = model.tips(design, np.concatenate([alone, corners_p, curve_p]))
    single, corners, curve = extra[:3], extra[3:6], extra[6:]
    A = np.hypot(single[:, 0], single[:, 1])
    directions = np.arctan2(single[:, 1], single[:, 0])
    top = np.array([0.0, 0.0, design.backbone_length])
    defl = np.linalg.norm(tips - top, axis=-1)
    return WorkspaceResult(
        A_m=A, directions_rad=directions, hexagon_m=hexagon_vertices(A, directions),
        max_deflection_m=float(defl.max()),
        max_radial_m=float(np.hypot(tips[:, 0], tips[:, 1]).max()),
        pair_corners_m=corners[:, :2], pressures_pa=pressures, tips_m=tips, deflection_m=defl,
        converged=bool(np.all(conv) and np.all(extra_conv)), curve_pressures_pa=grid,
        curve_deflection_m=np.linalg.norm(curve - top, axis=-1), combine=model.name,
        at_limit=0)
