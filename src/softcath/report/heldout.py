"""Fitted and held-out figures: both backbone models against what the paper states.

Paper: Ashwin K. P. and A. Ghosal, "A soft-robotic end-effector for
independently actuating endoscopic catheters", ASME Journal of Mechanisms and
Robotics (JMR-19-1015). The physical preset is calibrated on five figures the
paper MEASURED (``data/calibration/paper_figures.toml``); every other figure
is held out, and this table says how far each model lands from each:

* ``rod``: the Cosserat rod of the inner spring with each MPAM a tendon
  guided at offset ``a``, its tension the MPAM law's force at its path length
  (``softcath.kinematics.models``, ``--model rod``), with the physical design
  (``paper_prototype``: a inside the body, the braid-energy law, no friction);
* ``paper``: the paper's scheme (eq. (10) and the iteration of section 4,
  :func:`softcath.kinematics.solve_pose`) with the values it needs to
  reproduce Table 1 (``paper_scheme``: a = 4.5 mm, braid friction).

Nothing here is typed in: the paper's numbers and sources come from
:data:`softcath.paper.PAPER`, the conditions from
:data:`softcath.paper.CONDITIONS`, the fitted figures from the calibration
data file itself.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..design import PAPER_PROTOTYPE, PAPER_SCHEME, EndEffectorDesign
from ..paper import condition, paper
from ..units import KPA, MM

__all__ = ["HeldOutRow", "held_out_table", "format_held_out"]


@dataclass(frozen=True)
class HeldOutRow:
    """One figure: the paper's value and each model's, in ``unit``."""

    key: str
    what: str
    unit: str
    paper: float
    source: str
    fitted: bool          #: the physical preset was calibrated on it (else held out)
    rod: float
    paper_scheme: float

    def error(self, which: str) -> float:
        """Model minus paper, in ``unit`` (``which``: ``"rod"`` or ``"paper"``)."""
        return (self.rod if which == "rod" else self.paper_scheme) - self.paper

    def relative(self, which: str) -> float:
        return self.error(which) / self.paper if self.paper else math.nan


def _paper_pose(design: EndEffectorDesign, p_kpa):
    from ..kinematics import solve_pose

    return solve_pose(design, np.asarray(p_kpa, dtype=float) * KPA, polylines=False)


def _rod_pose(design: EndEffectorDesign, p_kpa):
    from ..calibrate.figures import rod_pose

    return rod_pose(design, np.asarray(p_kpa, dtype=float) * KPA)


def _onset_kpa(design: EndEffectorDesign, model: str) -> float:
    """The pressure (kPa, 1 kPa steps) at which muscle R alone first moves the tip 0.1 mm."""
    from ..kinematics import forward_pose

    grid = np.arange(0.0, design.max_pressure / KPA + 0.5, 1.0)
    p = np.zeros((grid.size, 3))
    p[:, 0] = grid * KPA
    deflection = np.asarray(forward_pose(design, p, model=model).deflection_m)
    moved = np.flatnonzero(deflection >= 0.1 * MM)
    return float(grid[moved[0]]) if moved.size else math.nan


def _angle_to_j(direction) -> float:
    """Angle (deg) between the plane through k and ``direction`` (x, y) and the j axis."""
    x, y = float(direction[0]), float(direction[1])
    return math.degrees(math.acos(min(1.0, abs(y) / math.hypot(x, y))))


def _hexagon_ratio(tips_single, tip_pair) -> float:
    """|reached pair corner| / |A_i e_i + A_j e_j| (Fig. 21's corner), in %."""
    corner = np.asarray(tips_single[0])[:2] + np.asarray(tips_single[1])[:2]
    return 100.0 * float(np.linalg.norm(np.asarray(tip_pair)[:2]) / np.linalg.norm(corner))


def held_out_table(rod_design: EndEffectorDesign = PAPER_PROTOTYPE,
                   scheme_design: EndEffectorDesign = PAPER_SCHEME) -> tuple[HeldOutRow, ...]:
    """Every fitted and held-out figure, for the rod model and the paper's scheme."""
    from importlib import resources

    from ..calibrate.figures import load_figures, predict_figure
    from ..mpam import get_model, stiffness_curve

    p100, p413, pmax = condition("p_100psi"), condition("p_fig18_r"), condition("p_max")
    rows: list[HeldOutRow] = []

    # --- fitted: the paper's measured figures, as the calibration saw them.
    path = resources.files("softcath").joinpath("data", "calibration", "paper_figures.toml")
    scheme_law = get_model(scheme_design.muscle.law)
    for k, fig in enumerate(load_figures(path).figures):
        rod = predict_figure(rod_design, fig)
        if fig.kind == "tip_deflection":
            scheme = float(_paper_pose(scheme_design, fig.pressures_kpa).deflection_m) / MM
        elif fig.kind == "stiffness":
            # The paper-scheme's load path is the friction-held braid: its tangent at
            # zero load (softcath.mpam.stiffness_curve), as the report's Fig. 8.
            curve = stiffness_curve(scheme_law, scheme_design.muscle, fig.pressure_kpa * KPA)
            scheme = curve.tangent_n_per_m * MM
        else:
            scheme = predict_figure(scheme_design, fig, scheme_law)
        rows.append(HeldOutRow(f"fitted.{k}.{fig.kind}", fig.label(), fig.unit, fig.value,
                               fig.source, True, rod, scheme))

    # --- held out
    # The abstract's working range starts at 137 kPa: where the muscles, which
    # elongate below their critical pressure (Fig. 3), start to bend the tip.
    v = paper("mpam.working_low")
    rows.append(HeldOutRow(v.key, "one muscle first moves the tip 0.1 mm (range's low end)",
                           v.unit, v.value, v.source, False,
                           _onset_kpa(rod_design, "rod"), _onset_kpa(scheme_design, "paper")))

    rod_max = _rod_pose(rod_design, [pmax, 0, 0])
    sch_max = _paper_pose(scheme_design, [pmax, 0, 0])
    # Fig. 20 measures the catheter's tip, which the rod carries on its rigid tip
    # link (section 4.1: the holder extends the tip to 55 mm); the paper's scheme
    # has only the 45 mm backbone.
    v = paper("ws.max_radial")
    cath = rod_max.catheter_tip_m if rod_max.catheter_tip_m is not None else rod_max.tip_m
    rows.append(HeldOutRow(v.key, v.label + " (rod: catheter tip)", v.unit, v.value, v.source,
                           False, float(np.hypot(*np.asarray(cath)[:2])) / MM,
                           float(np.hypot(*sch_max.tip_m[:2])) / MM))

    rod_413 = _rod_pose(rod_design, [p413, 0, 0])
    sch_413 = _paper_pose(scheme_design, [p413, 0, 0])
    v = paper("fig18.deflection_r")
    rows.append(HeldOutRow(v.key, v.label, v.unit, v.value, v.source, False,
                           float(rod_413.deflection_m) / MM, float(sch_413.deflection_m) / MM))
    v = paper("fig18.force_r")
    rows.append(HeldOutRow(v.key, "equilibrium force, R at 413 kPa", v.unit, v.value,
                           v.source, False, float(rod_413.forces_n[0]), float(sch_413.forces_n[0])))

    # Eq. (15): the plane of bending for R 413 + G 689 kPa (Fig. 18).
    rod_18 = _rod_pose(rod_design, [p413, p100, 0])
    sch_18 = _paper_pose(scheme_design, [p413, p100, 0])
    u = np.stack([np.cos(rod_design.muscle_angles), np.sin(rod_design.muscle_angles)], axis=1)
    v = paper("fig18.angle")
    rows.append(HeldOutRow(v.key, v.label + " (R 413, G 689 kPa)", v.unit, v.value, v.source,
                           False, _angle_to_j(u.T @ np.asarray(rod_18.forces_n)),
                           math.degrees(float(sch_18.bending_plane_angle_to_j_rad))))

    # Fig. 21: the hexagon spanned by the single-muscle reaches; its R-G corner
    # against the tip reached with R and G both at the largest pressure.
    rod_g = _rod_pose(rod_design, [0, pmax, 0])
    sch_g = _paper_pose(scheme_design, [0, pmax, 0])
    rod_rg = _rod_pose(rod_design, [pmax, pmax, 0])
    sch_rg = _paper_pose(scheme_design, [pmax, pmax, 0])
    rows.append(HeldOutRow(
        "ws.hexagon_corner", "R+G corner reached at 827 kPa, % of the hexagon's "
        "A_R e_R + A_G e_G", "%", 100.0, "section 5.1, Fig. 21 (the workspace is that hexagon)",
        False, _hexagon_ratio([rod_max.tip_m, rod_g.tip_m], rod_rg.tip_m),
        _hexagon_ratio([sch_max.tip_m, sch_g.tip_m], sch_rg.tip_m)))

    # Section 5.3: the largest lateral tip force, measured (on the catheter tip).
    from ..kinematics.contact import blocked_tip_force

    v = paper("ws.tip_force")
    blocked = float(scheme_law.force(scheme_design.muscle, pmax * KPA,
                                     scheme_design.muscle.length))
    rows.append(HeldOutRow(v.key, v.label + " (827 kPa)", v.unit, v.value, v.source, False,
                           blocked_tip_force(rod_design, [pmax * KPA, 0.0, 0.0]).blocked_force_n,
                           blocked * scheme_design.muscle_offset / scheme_design.beam_length))

    # Section 2: a hemisphere section of radius 45 mm: the farthest tip from the base.
    pairs = ([pmax, 0, 0], [0, pmax, 0], [0, 0, pmax], [pmax, pmax, 0], [0, pmax, pmax],
             [pmax, 0, pmax])
    rod_far = max(float(np.linalg.norm(_rod_pose(rod_design, p).tip_m)) for p in pairs)
    sch_far = max(float(np.linalg.norm(_paper_pose(scheme_design, p).tip_m)) for p in pairs)
    v = paper("ws.hemisphere")
    rows.append(HeldOutRow(v.key, v.label, v.unit, v.value, v.source, False, rod_far / MM,
                           sch_far / MM))
    return tuple(rows)


def format_held_out(rows) -> str:
    """The table as fixed-width text (the terminal and docs/reproduction.md)."""
    head = (f"{'':3} {'figure':<58} {'unit':>5} {'paper':>7} {'rod':>8} {'err':>7} "
            f"{'paper-scheme':>12} {'err':>7}")
    lines = [head]
    for r in rows:
        mark = "fit" if r.fitted else "out"
        what = r.what if len(r.what) <= 58 else r.what[:57] + "~"
        lines.append(f"{mark:3} {what:<58} {r.unit:>5} {r.paper:>7.4g} {r.rod:>8.4g} "
                     f"{r.error('rod'):>+7.3g} {r.paper_scheme:>12.4g} "
                     f"{r.error('paper'):>+7.3g}")
    lines.append("fit: the physical preset was calibrated on it; out: held out. "
                 "err = model - paper.")
    return "\n".join(lines)
