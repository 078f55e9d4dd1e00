"""Figures of the forward kinematics (matplotlib, Agg): the pose (Fig. 15-18) and the
workspace (Fig. 20 and 21). Lengths are drawn in mm, pressures in kPa.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..design import MUSCLE_NAMES, EndEffectorDesign
from ..plotting import fit_3d_box, legend_below, pyplot, save_figure, view_across_bend
from ..units import KPA, MM
from .pose import PoseResult, straight_pose
from .workspace import WorkspaceResult

__all__ = ["plot_pose", "plot_workspace"]

_COLOURS = {"R": "tab:red", "G": "tab:green", "B": "tab:blue"}


def _figure(width: float, height: float):
    plt = pyplot()
    return plt, plt.figure(figsize=(width, height))


def plot_pose(design: EndEffectorDesign, pose: PoseResult, path: str | Path,
              paper_deflection_mm: float | None = None, paper_source: str = "") -> Path:
    """Two views of one pose, like Fig. 15-18: 3-D, and the side view in the bending plane.

    ``paper_deflection_mm`` (the paper's stated tip deflection, e.g. Table 1's
    20.4 mm for Fig. 15) is drawn on the side view as the arc of tips that far
    from the un-actuated tip, so the model's tip can be read against it.
    """
    plt, fig = _figure(11, 5)
    back = pose.backbone_m / MM
    musc = pose.muscles_m / MM
    s_back, _ = straight_pose(design.replace(segments=pose.segments))
    s_back = s_back / MM
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    ax.plot(*s_back.T, color="0.7", ls="--", label="un-actuated")
    ax.plot(*back.T, color="k", lw=2.5, marker="o", ms=2.5, label="backbone")
    for j, name in enumerate(MUSCLE_NAMES):
        kpa = pose.pressures_pa[j] / KPA
        ax.plot(*musc[j].T, color=_COLOURS[name], lw=1.5,
                label=f"MPAM {name} ({kpa:.0f} kPa)")
    fit_3d_box(ax, np.vstack([back, s_back, musc.reshape(-1, 3)]))
    view_across_bend(ax, pose.tip_m[:2])
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.set_zlabel("z (mm)")
    ax.set_title("pose in the base frame")
    # One legend for both views, under them, where it hides no curve.
    fig.legend(*ax.get_legend_handles_labels(), loc="lower center", ncol=5, fontsize=8,
               frameon=False)
    # Side view: the plane through the axis and the tip (the plane of bending).
    ax2 = fig.add_subplot(1, 2, 2)
    tip = pose.tip_m[:2]
    if np.hypot(*tip) > 1e-12:
        e = tip / np.hypot(*tip)
    else:
        e = np.array([1.0, 0.0])
    ax2.plot(s_back[:, 0] * 0, s_back[:, 2], color="0.7", ls="--")
    ax2.plot(back[:, :2] @ e, back[:, 2], color="k", lw=2.5, marker="o", ms=3)
    for j, name in enumerate(MUSCLE_NAMES):
        ax2.plot(musc[j, :, :2] @ e, musc[j, :, 2], color=_COLOURS[name], lw=1.2)
    title = f"side view: tip deflection {pose.deflection_m / MM:.1f} mm"
    if paper_deflection_mm is not None:
        rest = s_back[-1, 2]
        ang = np.linspace(-0.5 * np.pi, 0.1 * np.pi, 60)
        ax2.plot(paper_deflection_mm * np.cos(ang), rest + paper_deflection_mm * np.sin(ang),
                 color="tab:purple", ls=":", lw=1.5,
                 label=f"paper: {paper_deflection_mm:g} mm from the rest tip"
                       + (f" ({paper_source})" if paper_source else ""))
        ax2.legend(loc="lower left", fontsize=7, framealpha=0.8)
        title += f" (paper {paper_deflection_mm:g} mm)"
    ax2.set_aspect("equal")
    ax2.set_xlabel("in the bending plane, toward the tip (mm)")
    ax2.set_ylabel("z (mm)")
    ax2.grid(alpha=0.3)
    ax2.set_title(title)
    fig.suptitle(f"softcath fk ({pose.method}, {pose.segments} segments)")
    fig.tight_layout(rect=(0, 0.06, 1, 1))
    return save_figure(fig, path)


def plot_workspace(design: EndEffectorDesign, ws: WorkspaceResult, path: str | Path) -> Path:
    """Fig. 20 (deflection against pressure) and Fig. 21 (front view of the workspace)."""
    plt, fig = _figure(11, 5)
    ax = fig.add_subplot(1, 2, 1)
    ax.plot(ws.curve_pressures_pa / KPA, ws.curve_deflection_m / MM, color="k", marker=".")
    ax.axvline(design.max_pressure / KPA, color="0.6", ls=":")
    ax.set_xlabel("pressure (kPa)")
    ax.set_ylabel("tip deflection from the initial position (mm)")
    ax.set_title("one muscle alone (Fig. 20); R, G and B share it")
    ax.grid(alpha=0.3)
    ax2 = fig.add_subplot(1, 2, 2)
    proj = ws.projected_m / MM
    dots = ax2.scatter(proj[:, 0], proj[:, 1], s=1, c=ws.deflection_m / MM, cmap="viridis",
                       label="modelled tip, pairs of muscles")
    fig.colorbar(dots, ax=ax2, shrink=0.8, label="tip deflection (mm)")
    hexa = np.vstack([ws.hexagon_m, ws.hexagon_m[:1]]) / MM
    ax2.plot(hexa[:, 0], hexa[:, 1], color="k", lw=1.5, label="hexagon A_i e_i (Fig. 21)")
    for j, name in enumerate(MUSCLE_NAMES):
        v = ws.A_m[j] * np.array([np.cos(ws.directions_rad[j]), np.sin(ws.directions_rad[j])]) / MM
        ax2.annotate("", xy=v, xytext=(0, 0),
                     arrowprops={"arrowstyle": "->", "color": _COLOURS[name], "lw": 2})
        ax2.text(*(v * 1.08), f"A_{name}", color=_COLOURS[name], ha="center")
    ax2.set_aspect("equal")
    ax2.set_xlabel("x (mm)")
    ax2.set_ylabel("y (mm)")
    ax2.grid(alpha=0.3)
    legend_below(ax2)
    ax2.set_title("front view of the workspace (Fig. 21)")
    fig.tight_layout()
    return save_figure(fig, path)
