"""Rebuild the paper's comparisons from the model alone: figures, numbers and solve times.

:func:`build_report` computes, for one design (the paper's prototype by
default), every case the paper reports with the model, at the conditions the
paper states (:data:`~softcath.paper.CONDITIONS`):

1. MPAM statics — Fig. 6-7 (contraction vs pressure, 40 and 60 mm, every
   model of :mod:`softcath.mpam`), the 45 mm muscle with Table 1's points,
   Fig. 8 (force vs displacement at 758 kPa) and its stiffness;
2. Table 1 — the muscle-beam iteration for R at 689.4 kPa, row by row, and
   the geometry alone at the paper's l_a = 37.4 and 38.1 mm (eq. (10));
3. poses — Fig. 15 (R 689.4 kPa), 16 (G 551.6), 17 (R and G 689.4),
   18 (G 689.4, R 413) with the resultant direction of eq. (15);
4. workspace — Fig. 20 (deflection vs pressure), Fig. 21 (hexagon), the
   reach, and the blocked tip force (section 5.3);
5. inverse kinematics — Fig. 26 (a line) and Fig. 27 (a circle) with the
   pressures at every point, both methods, and the angle error at the
   farthest reach (section 5.2);
6. solve times against the paper's 0.04 s (MPAM) and 0.6 s (forward
   kinematics), measured in the same run.

Each comparison pairs a number computed now with the paper's from
:data:`~softcath.paper.PAPER`; nothing in the report is typed in.
:mod:`softcath.report.html` writes the page.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..design import EndEffectorDesign
from ..errors import InputError
from ..paper import CONDITIONS, PAPER, condition
from ..plotting import pyplot, save_figure
from ..units import KPA, MM, US

__all__ = ["Comparison", "Timing", "Section", "Report", "build_report", "Settings",
           "FULL", "QUICK"]


@dataclass(frozen=True)
class Settings:
    """How finely the report samples (the full setting is the default of each command)."""

    curve_points: int = 84          # pressures of the MPAM and Fig. 20 curves
    workspace_samples: int = 58     # softcath workspace's default grid (Fig. 21)
    line_points: int = 41           # softcath trace line's default (Fig. 26)
    circle_points: int = 72         # softcath trace circle's default (Fig. 27)
    survey_directions: int = 72     # softcath ik-accuracy's defaults (section 5.2)
    survey_rings: int = 10
    timing_min_s: float = 0.2       # softcath.bench.timeit_us's default


FULL = Settings()
QUICK = Settings(curve_points=30, workspace_samples=16, line_points=13, circle_points=24,
                 survey_directions=24, survey_rings=4, timing_min_s=0.03)


@dataclass(frozen=True)
class Comparison:
    """A number of softcath beside the paper's (``paper`` None where the paper has none)."""

    key: str
    label: str
    unit: str
    paper: float | None
    softcath: float | None
    source: str
    note: str = ""

    @property
    def difference(self) -> float | None:
        if self.paper is None or self.softcath is None or not math.isfinite(self.softcath):
            return None
        return self.softcath - self.paper

    @property
    def relative(self) -> float | None:
        d = self.difference
        if d is None or self.paper == 0:
            return None
        return d / abs(self.paper)

    def as_dict(self) -> dict:
        return {"key": self.key, "label": self.label, "unit": self.unit, "paper": self.paper,
                "softcath": self.softcath, "difference": self.difference,
                "relative": self.relative, "source": self.source, "note": self.note}


@dataclass(frozen=True)
class Timing:
    """A solve time of softcath against the paper's (seconds)."""

    key: str
    label: str
    paper_s: float
    softcath_s: float
    source: str
    note: str = ""

    @property
    def speedup(self) -> float:
        return self.paper_s / self.softcath_s if self.softcath_s > 0 else math.inf

    def as_dict(self) -> dict:
        return {"key": self.key, "label": self.label, "paper_s": self.paper_s,
                "softcath_s": self.softcath_s, "speedup": self.speedup,
                "source": self.source, "note": self.note}


@dataclass(frozen=True)
class Section:
    """One part of the report: text, figures, comparisons and extra tables."""

    key: str
    title: str
    intro: str
    figures: tuple[tuple[Path, str], ...]
    comparisons: tuple[Comparison, ...]
    tables: tuple[tuple[str, tuple[str, ...], tuple[tuple, ...]], ...] = ()


@dataclass(frozen=True)
class Report:
    """What :func:`build_report` wrote and computed."""

    out_dir: Path
    html_path: Path
    design: EndEffectorDesign
    model: str
    sections: tuple[Section, ...]
    timings: tuple[Timing, ...]
    not_reproducible: tuple
    elapsed_s: float
    quick: bool
    machine: dict = field(default_factory=dict)
    #: fitted and held-out figures, rod and paper-scheme (:mod:`softcath.report.heldout`)
    held_out: tuple = ()

    @property
    def figures(self) -> list[Path]:
        return [f for s in self.sections for f, _ in s.figures]

    @property
    def comparisons(self) -> list[Comparison]:
        return [c for s in self.sections for c in s.comparisons]

    def comparison(self, key: str) -> Comparison:
        for c in self.comparisons:
            if c.key == key:
                return c
        raise KeyError(key)


def _cmp(key: str, softcath: float | None, *, label: str | None = None, unit: str | None = None,
         note: str | None = None) -> Comparison:
    p = PAPER[key]
    value = None if softcath is None else float(softcath)
    return Comparison(key, label or p.label, p.unit if unit is None else unit, p.value, value,
                      p.source, p.note if note is None else note)


def _extra(key: str, label: str, unit: str, value: float, note: str = "") -> Comparison:
    """A softcath figure the paper gives no number for (shown without a difference)."""
    return Comparison(key, label, unit, None, float(value), "softcath", note)


def _kpa(key: str) -> float:
    c = CONDITIONS[key]
    if c.unit != "kPa":  # pragma: no cover - the table's own consistency
        raise InputError(f"condition {key} is in {c.unit}, not kPa")
    return c.value * KPA


# --------------------------------------------------------------------------- sections

def _mpam_section(design, model_name, st: Settings, out: Path) -> Section:
    from ..mpam import MODELS, get_model, stiffness_curve
    from ..mpam.plot import plot_curves, plot_stiffness

    pmax = design.max_pressure
    p = np.linspace(0.0, pmax, st.curve_points)
    figures = []
    comps = []
    model = get_model(model_name)
    for key, fig in (("l_fig6", "Fig. 6"), ("l_fig7", "Fig. 7"), ("l_fig8", "Fig. 6-7, 45 mm")):
        muscle = design.muscle.replace(length=condition(key) * MM)
        curves = {name: np.asarray(get_model(name).contraction(muscle, p)) / MM
                  for name in MODELS}
        crit = float(np.asarray(model.critical_pressure(muscle, 0.0))) / KPA \
            if hasattr(model, "critical_pressure") else None
        loaded = None
        if key == "l_fig8":
            loaded = np.asarray(model.contraction(muscle, p, condition("load_table1"))) / MM
        name = f"mpam_{condition(key):g}mm.png"
        plot_curves(muscle, out / name, p / KPA, curves, critical_kpa=crit, loaded_mm=loaded)
        figures.append((out / name, f"{fig}: contraction against pressure, "
                                    f"{condition(key):g} mm MPAM, every model"))
    m45 = design.muscle.replace(length=condition("l_fig8") * MM)
    p100 = _kpa("p_100psi")
    comps.append(_cmp("mpam.free_contraction",
                      float(np.asarray(model.contraction(m45, p100, 0.0))) / MM))
    comps.append(_cmp("mpam.loaded_contraction",
                      float(np.asarray(model.contraction(m45, p100,
                                                         condition("load_table1")))) / MM))
    comps.append(_cmp("mpam.max_contraction_pct",
                      float(np.asarray(model.contraction(m45, pmax, 0.0))) / m45.length * 100))
    if hasattr(model, "critical_pressure"):
        # Section 3 states the behaviour (Fig. 3: 'initially elongates'), not the
        # pressure; the abstract's working range starts at 137 kPa.
        comps.append(_cmp("mpam.working_low",
                          float(np.asarray(model.critical_pressure(m45, 0.0))) / KPA,
                          label="critical pressure without load: the muscle elongates below "
                                "it (against the working range's low end)",
                          note="softcath: the model's critical pressure; the held-out table "
                               "compares the pressure at which one muscle moves the tip"))
    p8 = _kpa("p_fig8")
    curves8 = {}
    force = None
    stiff_model = None
    for name in MODELS:
        try:
            sc = stiffness_curve(get_model(name), m45, p8)
        except InputError:
            continue
        curves8[name] = sc.displacement_m / MM
        force = sc.force_n
        if name == model_name:
            stiff_model = sc
    if force is not None:
        plot_stiffness(m45, out / "fig08_stiffness.png", p8 / KPA, force, curves8)
        figures.append((out / "fig08_stiffness.png",
                        "Fig. 8: axial force against displacement at 758 kPa, 45 mm"))
    if stiff_model is not None:
        k = stiff_model.tangent_n_per_m * MM
        comps.append(_cmp("mpam.stiffness_model", k))
        comps.append(_cmp("mpam.stiffness_measured", k))
    return Section("mpam", "MPAM statics (section 3, Fig. 6-8)",
                   f"Every model of softcath.mpam for the paper's muscle; the numbers use the "
                   f"'{model_name}' model.", tuple(figures), tuple(comps))


def _table1_section(design, contraction, out: Path) -> Section:
    from ..kinematics import planar_profile, solve_equilibrium

    e = solve_equilibrium(design, _kpa("p_100psi"), contraction)
    rows = e.iterations
    comps = []
    for i, key in ((0, "1"), (1, "2")):
        if i >= len(rows):
            break
        r = rows[i]
        comps.append(_cmp(f"table1.{key}.force", r.force_n))
        comps.append(_cmp(f"table1.{key}.contraction", r.contraction_m / MM))
        comps.append(_cmp(f"table1.{key}.deflection", r.deflection_m / MM))
        comps.append(_cmp(f"table1.{key}.force_star", r.force_star_n))
    comps.append(_cmp("table1.final.force", e.force_n))
    comps.append(_cmp("table1.final.contraction", e.contraction_m / MM))
    comps.append(_cmp("table1.final.deflection", e.deflection_m / MM))
    comps.append(_extra("table1.iterations", "steps to converge (|F* - F| below the 1e-6 mm "
                        "tolerance in deflection)", "", len(rows),
                        "the paper lists three rows"))
    n, l0, a = design.segments, design.backbone_length, design.muscle_offset
    for key, la in (("fk.geometry_first", "la_first"), ("fk.geometry_final", "la_final")):
        prof = planar_profile(n, l0, a, condition(la) * MM)
        tip = prof.tip
        comps.append(_cmp(key, math.hypot(float(tip[0]), float(tip[1]) - l0) / MM))
    table_rows = tuple((k + 1, f"{r.force_n:.3f}", f"{r.contraction_m / MM:.3f}",
                        f"{r.deflection_m / MM:.3f}", f"{r.force_star_n:.3f}")
                       for k, r in enumerate(rows))
    fig = out / "table1_iteration.png"
    _plot_table1(rows, fig)
    return Section("table1", "Table 1: the muscle-beam iteration (section 4.1)",
                   "R at 689.4 kPa, 15 segments: contraction at the load, pose, tip deflection, "
                   "the load F* that deflection needs, repeated. softcath takes the paper's "
                   "two plain steps, then bracketed secant steps (docs/kinematics.md).",
                   ((fig, "Table 1: the iteration, softcath (lines) and the paper (markers)"),),
                   tuple(comps),
                   (("softcath's iteration", ("step", "F (N)", "contraction (mm)",
                                              "tip deflection (mm)", "F* (N)"), table_rows),))


def _plot_table1(rows, path: Path) -> None:
    plt = pyplot()

    k = np.arange(1, len(rows) + 1)
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(10, 3.8))
    ax.plot(k, [r.deflection_m / MM for r in rows], "k.-", label="softcath tip deflection")
    ax.plot(k, [r.contraction_m / MM for r in rows], "b.-", label="softcath contraction")
    paper_d = [PAPER["table1.1.deflection"].value, PAPER["table1.2.deflection"].value,
               PAPER["table1.final.deflection"].value]
    paper_c = [PAPER["table1.1.contraction"].value, PAPER["table1.2.contraction"].value,
               PAPER["table1.final.contraction"].value]
    ax.plot([1, 2, 3], paper_d, "ks", mfc="none", label="paper (Table 1)")
    ax.plot([1, 2, 3], paper_c, "bs", mfc="none")
    ax.set_xlabel("step")
    ax.set_ylabel("mm")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    bx.plot(k, [r.force_n for r in rows], "k.-", label="load F")
    bx.plot(k, [r.force_star_n for r in rows], "r.-", label="F* the pose needs")
    bx.plot([1, 2, 3], [PAPER["table1.1.force"].value, PAPER["table1.2.force"].value,
                        PAPER["table1.final.force"].value], "ks", mfc="none", label="paper F")
    bx.plot([1, 2, 3], [PAPER["table1.1.force_star"].value, PAPER["table1.2.force_star"].value,
                        PAPER["table1.final.force"].value], "rs", mfc="none", label="paper F*")
    bx.set_xlabel("step")
    bx.set_ylabel("N")
    bx.legend(fontsize=8)
    bx.grid(alpha=0.3)
    fig.tight_layout()
    save_figure(fig, path)


def _poses_section(design, contraction, out: Path) -> Section:
    from ..kinematics import solve_pose
    from ..kinematics.plot import plot_pose

    p100, p16, p18 = _kpa("p_100psi"), _kpa("p_fig16"), _kpa("p_fig18_r")
    cases = (
        ("fig15", "Fig. 15: R at 689.4 kPa", (p100, 0.0, 0.0)),
        ("fig16", "Fig. 16: G at 551.6 kPa", (0.0, p16, 0.0)),
        ("fig17", "Fig. 17: R and G at 689.4 kPa", (p100, p100, 0.0)),
        ("fig18", "Fig. 18: G at 689.4 kPa, R at 413 kPa", (p18, p100, 0.0)),
    )
    figures, comps, rows = [], [], []
    poses = {}
    # The paper states a tip deflection for Fig. 15 only (Table 1's converged 20.4 mm);
    # for Fig. 16-18 it gives the error against its measurement (about 1 mm), no value.
    stated = {"fig15": (PAPER["table1.final.deflection"].value, "Table 1")}
    for key, caption, pr in cases:
        pose = solve_pose(design, list(pr), contraction=contraction)
        poses[key] = pose
        path = out / f"{key}_pose.png"
        plot_pose(design, pose, path, *stated.get(key, (None, "")))
        figures.append((path, caption + ("" if key in stated else
                                         "; the paper states no tip deflection for it")))
        tip = pose.tip_m / MM
        ang = float(pose.bending_plane_angle_to_j_rad)
        rows.append((caption.split(":")[0], " ".join(f"{v:.0f}" for v in np.asarray(pr) / KPA),
                     " ".join(f"{v:.2f}" for v in tip), f"{float(pose.deflection_m) / MM:.2f}",
                     f"{math.hypot(tip[0], tip[1]):.2f}",
                     "-" if math.isnan(ang) else f"{math.degrees(ang):.2f}",
                     "yes" if bool(pose.converged) else "NO"))
    comps.append(_extra("fig15.deflection", "Fig. 15: tip deflection, R at 689.4 kPa", "mm",
                        float(poses["fig15"].deflection_m) / MM,
                        "paper: Table 1's 20.4 mm (compared in Table 1)"))
    comps.append(_extra("fig16.deflection", "Fig. 16: tip deflection, G at 551.6 kPa", "mm",
                        float(poses["fig16"].deflection_m) / MM))
    comps.append(_extra("fig17.deflection", "Fig. 17: tip deflection, R and G at 689.4 kPa",
                        "mm", float(poses["fig17"].deflection_m) / MM,
                        "resultant-moment combination (the default, inextensible backbone)"))
    f17_paper = solve_pose(design, list(cases[2][2]), contraction=contraction, combine="paper")
    comps.append(_extra("fig17.deflection_paper", "Fig. 17: tip deflection, R and G at "
                        "689.4 kPa, the paper's steps 1-7", "mm",
                        float(f17_paper.deflection_m) / MM,
                        "section 4's construction; its backbone is "
                        f"{_backbone_mm(f17_paper):.2f} mm long, not 45 mm "
                        "(docs/kinematics.md section 3)"))
    f18 = poses["fig18"]
    comps.append(_cmp("fig18.force_g", float(f18.forces_n[1])))
    comps.append(_cmp("fig18.force_r", float(f18.forces_n[0])))
    single = solve_pose(design, [p18, 0.0, 0.0], contraction=contraction)
    comps.append(_cmp("fig18.deflection_r", float(single.deflection_m) / MM))
    comps.append(_cmp("fig18.l_r", float(f18.bending_plane[0])))
    comps.append(_cmp("fig18.m_r", float(f18.bending_plane[1])))
    comps.append(_cmp("fig18.angle", math.degrees(float(f18.bending_plane_angle_to_j_rad))))
    return Section("poses", "Poses (section 4.1, Fig. 15-18)",
                   "The paper's four measured cases, computed. The paper's comparison with the "
                   "measured poses (about 1 mm at the tip) needs the device; eq. (15)'s "
                   "numbers follow with 1.51 N on G and 1.17 N on R (docs/kinematics.md). "
                   "Two muscles are combined by their resultant moment on an inextensible "
                   "backbone (softcath's default); eq. (15)'s numbers and the forces are the "
                   "same with the paper's steps 1-7, whose Fig. 17 deflection is given too.",
                   tuple(figures), tuple(comps),
                   (("the poses", ("case", "R G B (kPa)", "tip x y z (mm)",
                                   "deflection (mm)", "from the axis (mm)",
                                   "plane to j (deg)", "converged"), tuple(rows)),))


def _workspace_section(design, model_name, contraction, st: Settings, out: Path) -> Section:
    from ..kinematics import single_muscle_curve, workspace
    from ..kinematics.plot import plot_workspace
    from ..sweep.evaluate import evaluate_design

    pmax = design.max_pressure
    p = np.linspace(0.0, pmax, st.curve_points)
    curve = single_muscle_curve(design, 0, p, contraction=contraction)
    ws = workspace(design, samples=st.workspace_samples, contraction=contraction)
    fig20 = out / "fig20_deflection.png"
    _plot_fig20(curve, fig20)
    fig21 = out / "fig20_21_workspace.png"
    plot_workspace(design, ws, fig21)
    base_dist = float(np.max(np.linalg.norm(ws.tips_m, axis=1))) / MM
    ws_paper = workspace(design, samples=st.workspace_samples, contraction=contraction,
                         combine="paper")
    comps = [
        _cmp("ws.max_radial", float(curve.radial_m[-1]) / MM),
        _extra("ws.max_deflection", "largest tip displacement from the un-actuated tip "
               "(pairs of muscles)", "mm", ws.max_deflection_m / MM),
        _cmp("ws.hemisphere", base_dist,
             note="softcath: largest distance of the modelled tip from the base; the "
                  "backbone's length by construction with the default resultant-moment "
                  "combination (the paper's steps 1-7 reach "
                  f"{np.max(np.linalg.norm(ws_paper.tips_m, axis=1)) / MM:.1f} mm, a "
                  "stretched backbone)"),
        _extra("ws.hexagon_radius", "farthest hexagon vertex max{A_i, |A_i e_i + A_j e_j|} "
               "(section 5.2)", "mm", float(np.max(np.linalg.norm(ws.hexagon_m, axis=1))) / MM),
        _extra("ws.pair_corner", "modelled tip of a pair at 827 kPa, from the axis", "mm",
               float(np.max(np.linalg.norm(ws.pair_corners_m, axis=1))) / MM,
               "resultant-moment combination; the hexagon's corners and the paper's "
               "steps 1-7: docs/kinematics.md section 4"),
        _extra("ws.pair_corner_paper", "modelled tip of a pair at 827 kPa, from the axis, the "
               "paper's steps 1-7", "mm",
               float(np.max(np.linalg.norm(ws_paper.pair_corners_m, axis=1))) / MM),
    ]
    fig = evaluate_design(design, np.array([0.0, pmax]), model_name)
    comps.append(_cmp("ws.tip_force", fig["tip_force_n"]))
    return Section("workspace", "Workspace (section 5.1, Fig. 20-21) and tip force (section 5.3)",
                   "One muscle over 0-827 kPa, and every pair of muscles on a grid of "
                   f"{st.workspace_samples} x {st.workspace_samples} pressures.",
                   ((fig20, "Fig. 20: tip deflection against pressure, one muscle"),
                    (fig21, "Fig. 20-21: deflection and the projected workspace")),
                   tuple(comps))


def _backbone_mm(pose) -> float:
    """Length of a pose's backbone polyline (mm): 45 mm unless the construction stretches it."""
    return float(np.sum(np.linalg.norm(np.diff(pose.backbone_m, axis=0), axis=1))) / MM


def _plot_fig20(curve, path: Path) -> None:
    plt = pyplot()

    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    ax.plot(curve.pressures_pa / KPA, curve.radial_m / MM, "k.-", label="softcath, from the axis")
    ax.plot(curve.pressures_pa / KPA, curve.deflection_m / MM, "b.-", lw=0.8,
            label="softcath, from the un-actuated tip")
    ref = PAPER["ws.max_radial"]
    ax.plot([condition("p_max")], [ref.value], "rs", label=f"paper: about {ref.value:g} mm "
            f"at {condition('p_max'):g} kPa")
    ax.set_xlabel("pressure (kPa)")
    ax.set_ylabel("tip deflection (mm)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title("Fig. 20: one muscle")
    fig.tight_layout()
    save_figure(fig, path)


class _ModelForward:
    """Forward kinematics with a chosen MPAM model, behind the inverse's ForwardModel protocol."""

    def __init__(self, design, model_name: str, contraction) -> None:
        from ..inverse.cache import source_fingerprint

        self.design = design
        self._contraction = contraction
        self.model_id = (f"softcath.report:{model_name}:"
                         f"{source_fingerprint('softcath.kinematics', 'softcath.mpam')}")

    def tips_converged(self, pressures_pa):
        from ..kinematics import solve_pose

        p = np.asarray(pressures_pa, dtype=float).reshape(-1, 3)
        res = solve_pose(self.design, p, contraction=self._contraction, polylines=False)
        return np.asarray(res.tip_m).reshape(-1, 3), np.asarray(res.converged, bool).reshape(-1)

    def tips(self, pressures_pa):
        return self.tips_converged(pressures_pa)[0]

    def pose(self, pressures_pa):
        from ..kinematics import solve_pose

        res = solve_pose(self.design, np.asarray(pressures_pa, float).reshape(3),
                         contraction=self._contraction)
        return np.asarray(res.tip_m), np.asarray(res.backbone_m)


def _ik_section(design, model_name, contraction, st: Settings, out: Path) -> Section:
    from ..inverse import trajectory as tj
    from ..inverse.accuracy import survey
    from ..inverse.solve import IKSolver, get_solver
    from ..kinematics.equilibrium import default_model_name

    if model_name == default_model_name(design):
        solver = get_solver(design)
    else:
        solver = IKSolver(design, forward=_ModelForward(design, model_name, contraction))
    ws = solver.workspace
    figures, comps, tables = [], [], []
    for shape, fig_no, targets in (
            ("line", "Fig. 26", tj.default_line(ws, st.line_points)),
            ("circle", "Fig. 27", tj.default_circle(ws, st.circle_points))):
        traces = {m: tj.trace(solver, targets, m, shape) for m in ("paper", "model")}
        path = out / f"{'fig26' if shape == 'line' else 'fig27'}_{shape}.png"
        tj.plot_trace(traces["paper"], ws, str(path),
                      title=f"{fig_no}: {shape}, the paper's method (section 5.1)")
        figures.append((path, f"{fig_no}: the tip along a {shape}, with the pressures"))
        tr = traces["paper"]
        res = tr.result
        two = int(np.sum(np.count_nonzero(res.pressures_pa > 0, axis=1) >= 2))
        one = int(np.sum(np.count_nonzero(res.pressures_pa > 0, axis=1) == 1))
        for m, t in traces.items():
            comps.append(_extra(f"{shape}.{m}.max_error", f"{fig_no}: largest tip-to-target "
                                f"distance, {m} method (forward kinematics)", "mm",
                                float(np.max(t.error_m)) / MM))
            comps.append(_extra(f"{shape}.{m}.worst_step", f"{fig_no}: largest set-point step "
                                f"between neighbouring points, {m} method", "kPa",
                                t.worst_step_pa / KPA))
        comps.append(_extra(f"{shape}.two_muscle_points", f"{fig_no}: points using two muscles "
                            "(the paper's blue crosses; one muscle: red)", "", two,
                            f"{one} points use one muscle"))
        rows = tuple((k, f"{res.target_m[k, 0] / MM:.2f}", f"{res.target_m[k, 1] / MM:.2f}",
                      f"({res.pressures_pa[k, 0] / KPA:.0f}, {res.pressures_pa[k, 1] / KPA:.0f}, "
                      f"{res.pressures_pa[k, 2] / KPA:.0f})",
                      f"{tr.error_m[k] / MM:.2f}")
                     for k in range(len(res.target_m)))
        tables.append((f"{fig_no}: pressures (R, G, B) at each point, the paper's method",
                       ("point", "x (mm)", "y (mm)", "R, G, B (kPa)", "tip error (mm)"), rows))
    sv = survey(solver, directions=st.survey_directions, rings=st.survey_rings)
    summary = sv.summary()
    comps.append(_cmp("ik.far_angle", summary["paper_far_reach_max_angle_deg"]))
    comps.append(_extra("ik.model_far_angle", "same, softcath's model-based method "
                        "(reachable targets)", "deg", summary["model_max_angle_deg"]))
    return Section("ik", "Inverse kinematics (section 5, Fig. 26-27)",
                   "The paper's pressures are printed only inside its figures; softcath lists "
                   "its own per point. Errors are against softcath's forward kinematics.",
                   tuple(figures), tuple(comps), tuple(tables))


def _timings(design, model_name, contraction, st: Settings) -> tuple[Timing, ...]:
    from ..bench import timeit_us
    from ..kinematics import solve_pose
    from ..mpam import get_model

    model = get_model(model_name)
    muscle = design.muscle
    p100 = _kpa("p_100psi")
    curve_p = np.linspace(0.0, design.max_pressure, st.curve_points)
    mpam_point = timeit_us(lambda: model.contraction(muscle, p100), min_time=st.timing_min_s)
    mpam_curve = timeit_us(lambda: model.contraction(muscle, curve_p), min_time=st.timing_min_s,
                           repeat=3)
    fk_fast = timeit_us(lambda: solve_pose(design, [p100, 0.0, 0.0], contraction=contraction),
                        min_time=st.timing_min_s)
    fk_slsqp = timeit_us(lambda: solve_pose(design, [p100, 0.0, 0.0], "optimization",
                                            contraction=contraction),
                         min_time=st.timing_min_s, repeat=3)
    tm, tf = PAPER["time.mpam"], PAPER["time.fk"]
    return (
        Timing("time.mpam.point", f"MPAM model, one pressure ({model_name}, direct solve)",
               tm.value, mpam_point * US, tm.source,
               "the paper's time may be for its whole curve: see the next row"),
        Timing("time.mpam.curve", f"MPAM model, a curve of {curve_p.size} pressures",
               tm.value, mpam_curve * US, tm.source),
        Timing("time.fk.fast", "forward kinematics, Table 1's case (closed-form eq. (10))",
               tf.value, fk_fast * US, tf.source),
        Timing("time.fk.slsqp", "forward kinematics, Table 1's case (SLSQP on eq. (10), the "
               "paper's method)", tf.value, fk_slsqp * US, tf.source),
    )


# --------------------------------------------------------------------------- entry point

def _held_out_section(rod_design: EndEffectorDesign) -> tuple[Section, tuple]:
    from .heldout import held_out_table

    rows = held_out_table(rod_design)
    table = tuple(("fitted" if r.fitted else "held out", r.what, r.unit, f"{r.paper:.4g}",
                   f"{r.rod:.4g}", f"{r.error('rod'):+.3g}", f"{r.paper_scheme:.4g}",
                   f"{r.error('paper'):+.3g}", r.source) for r in rows)
    intro = ("The physical preset (paper_prototype: the muscles inside the 8 mm body, the "
             "braid-energy MPAM law inside the braid's virtual-work bound, no friction) is "
             "calibrated on five figures the paper measured and judged on the rest. 'rod' is "
             "the Cosserat rod with that design (each MPAM a tendon guided by the outer "
             "spring, --model rod); 'paper-scheme' is eq. (10) and the "
             "section 4 iteration with the values that reproduce Table 1 (paper_scheme: "
             "a = 4.5 mm, braid friction). Error = model - paper. docs/reproduction.md says "
             "why each figure that is missed is missed.")
    header = ("", "figure", "unit", "paper", "rod", "rod error", "paper-scheme",
              "paper-scheme error", "source")
    section = Section("heldout", "Calibrated on what was measured, judged on the rest", intro,
                      (), (), (("fitted and held-out figures", header, table),))
    return section, rows


def build_report(design: EndEffectorDesign, out_dir: str | Path, *, quick: bool = False,
                 model: str | None = None, settings: Settings | None = None,
                 progress: Callable[[str], None] | None = None,
                 rod_design: EndEffectorDesign | None = None) -> Report:
    """Compute every comparison, write the PNG figures and ``index.html`` into ``out_dir``.

    ``design`` runs the paper's scheme (sections 3-5); the table of fitted and
    held-out figures puts the guided-rod model with ``rod_design`` (default:
    ``design``) beside the paper's scheme with the paper-scheme preset.
    """
    from ..bench import machine_info
    from ..errors import check_choice
    from ..kinematics.equilibrium import default_contraction, default_model_name
    from ..mpam import MODELS
    from .html import write_html

    t0 = time.perf_counter()
    model_name = default_model_name(design) if model is None else model
    check_choice("MPAM model", model_name, MODELS)
    st = settings or (QUICK if quick else FULL)
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise InputError(f"--out {str(out)!r} is a file; give a folder for the report")
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".write-test"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise InputError(f"cannot write the report to {str(out)!r}: "
                         f"{exc.strerror or exc}") from None
    say = progress or (lambda msg: None)
    contraction = default_contraction(design, "fast", model_name)
    say("MPAM statics (Fig. 6-8)")
    sections = [_mpam_section(design, model_name, st, out)]
    say("Table 1")
    sections.append(_table1_section(design, contraction, out))
    say("poses (Fig. 15-18)")
    sections.append(_poses_section(design, contraction, out))
    say("workspace (Fig. 20-21)")
    sections.append(_workspace_section(design, model_name, contraction, st, out))
    say("inverse kinematics (Fig. 26-27)")
    sections.append(_ik_section(design, model_name, contraction, st, out))
    say("fitted and held-out figures (rod and paper scheme)")
    held = _held_out_section(design if rod_design is None else rod_design)
    sections.append(held[0])
    say("solve times")
    timings = _timings(design, model_name, contraction, st)
    not_repro = tuple(v for v in PAPER.values() if not v.reproducible)
    rep = Report(out, out / "index.html", design, model_name, tuple(sections), timings,
                 not_repro, 0.0, st is QUICK or quick, machine_info())
    elapsed = time.perf_counter() - t0
    rep = Report(rep.out_dir, rep.html_path, design, model_name, rep.sections, timings,
                 not_repro, elapsed, rep.quick, rep.machine, held[1])
    write_html(rep)
    say(f"written to {rep.html_path}")
    return rep

