"""Lines and circles traced through the workspace, and how smoothly pressures follow (Fig. 26, 27).

Section 5.3 drives the tip along a line (Fig. 26) and, with the thumb-stick,
around a circle (Fig. 27), and lists the pressures of R, G and B at each
point. :func:`trace` does the same with either inverse-kinematics method and
measures what matters for the hardware: the largest change of any set-point
between neighbouring points, and where it happens. Inside a sector the
pressures change smoothly with the target; where a muscle switches on or off
they step by at least the pressure at which it starts to deflect (the
minimum working pressure rule of :mod:`softcath.inverse.table`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import InputError, check_finite
from ..plotting import legend_below, pyplot, save_figure
from ..units import KPA, MM
from .accuracy import angle_between
from .hexagon import ProjectedWorkspace
from .solve import IKResult, IKSolver

__all__ = ["Trace", "line_targets", "circle_targets", "default_line", "default_circle",
           "trace", "plot_trace"]


@dataclass(frozen=True)
class Trace:
    """Inverse kinematics along a path of targets.

    Attributes:
        shape: ``"line"``, ``"circle"`` or ``"path"``.
        result: the :class:`~softcath.inverse.IKResult` of all targets (N rows).
        step_pa: (N-1,) the largest change of any muscle's set-point from one
            point to the next, Pa.
        spacing_m: (N-1,) distance between neighbouring targets, m.
        worst_step_pa: max of ``step_pa``, Pa.
        worst_step_index: i such that the worst step is from point i to i+1.
        smooth_step_pa: the largest step between points where the same muscles
            are on (no muscle switches), Pa.
        error_m: (N,) distance from the predicted tip to the target in the front view, m.
        angle_error_rad: (N,) angle between the predicted tip and the target
            seen from the origin, rad.
    """

    shape: str
    result: IKResult
    step_pa: np.ndarray
    spacing_m: np.ndarray
    worst_step_pa: float
    worst_step_index: int
    smooth_step_pa: float
    error_m: np.ndarray
    angle_error_rad: np.ndarray


def _check_points(points: int) -> int:
    if isinstance(points, bool) or not isinstance(points, (int, np.integer)) or \
            not 2 <= points <= 100_000:
        raise InputError(f"points = {points!r} is out of range; allowed whole numbers "
                         "[2, 100000]")
    return int(points)


def line_targets(start_m, end_m, points: int = 41) -> np.ndarray:
    """``points`` targets evenly spaced from ``start_m`` to ``end_m`` (both (2,) m)."""
    n = _check_points(points)
    a = check_finite("line start", start_m, "m").reshape(2)
    b = check_finite("line end", end_m, "m").reshape(2)
    t = np.linspace(0.0, 1.0, n)[:, None]
    return a + t * (b - a)


def circle_targets(center_m, radius_m: float, points: int = 72) -> np.ndarray:
    """``points`` targets evenly spaced on a circle (the first point is not repeated)."""
    n = _check_points(points)
    c = check_finite("circle centre", center_m, "m").reshape(2)
    r = float(check_finite("circle radius", radius_m, "m"))
    if r <= 0:
        raise InputError(f"circle radius = {r / MM:.6g} mm must be > 0 mm")
    ang = np.linspace(0.0, 2 * math.pi, n, endpoint=False)
    return c + r * np.stack([np.cos(ang), np.sin(ang)], axis=1)


def default_line(ws: ProjectedWorkspace, points: int = 41) -> np.ndarray:
    """A line across the workspace, like Fig. 26: the chord between the points 90 % of
    the way to the boundary at 195 and -15 degrees (150 degrees apart, so the chord
    passes beside the origin, not through it)."""
    a = 0.9 * ws.boundary_point(math.radians(195.0))
    b = 0.9 * ws.boundary_point(math.radians(-15.0))
    return line_targets(a, b, points)


def default_circle(ws: ProjectedWorkspace, points: int = 72) -> np.ndarray:
    """A circle about the origin at 80 % of the hexagon's inradius (inside every sector),
    like Fig. 27."""
    return circle_targets(np.zeros(2), 0.8 * ws.inradius_m, points)


def trace(solver: IKSolver, targets_m, method: str = "model", shape: str = "path") -> Trace:
    """Inverse kinematics along ``targets_m`` (N, 2) m, with the step and error figures."""
    v = check_finite("targets", targets_m, "m")
    if v.ndim != 2 or v.shape[1] != 2 or len(v) < 2:
        raise InputError(f"a path needs at least two (x, y) targets; got shape {v.shape}")
    res = solver.solve(v, method, predict="model")
    p = res.pressures_pa
    step = np.max(np.abs(np.diff(p, axis=0)), axis=1)
    spacing = np.linalg.norm(np.diff(v, axis=0), axis=1)
    on = p > 0
    same = np.all(on[1:] == on[:-1], axis=1)
    tip = res.predicted_tip_m[:, :2]
    err = np.linalg.norm(tip - v, axis=1)
    ang = angle_between(v, tip)
    k = int(np.argmax(step))
    return Trace(shape, res, step, spacing, float(step[k]), k,
                 float(np.max(step[same])) if np.any(same) else 0.0, err, ang)


def plot_trace(tr: Trace, ws: ProjectedWorkspace, path: str, title: str = "") -> None:
    """Front view (hexagon, targets, predicted tips) and the three pressures along the path."""
    plt = pyplot()

    res = tr.result
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(11, 4.8))
    hexagon = np.vstack([ws.vertices_m, ws.vertices_m[:1]]) / MM
    ax.plot(hexagon[:, 0], hexagon[:, 1], "k-", lw=1, label="hexagon (Fig. 21)")
    for e, a, c in zip(ws.units, ws.reach_m, ("tab:red", "tab:green", "tab:blue"), strict=True):
        ax.plot([0, e[0] * a / MM], [0, e[1] * a / MM], color=c, lw=1)
    t = res.target_m / MM
    tip = res.predicted_tip_m[:, :2] / MM
    ax.plot(t[:, 0], t[:, 1], "kx", ms=5, label="target")
    ax.plot(tip[:, 0], tip[:, 1], "o", mfc="none", color="tab:purple", ms=5,
            label=f"forward kinematics ({res.method})")
    ax.set_aspect("equal")
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    legend_below(ax, ncol=3)
    ax.set_title(title or f"{tr.shape}, {res.method} method")
    idx = np.arange(len(t))
    for m, c in enumerate(("tab:red", "tab:green", "tab:blue")):
        bx.plot(idx, res.pressures_pa[:, m] / KPA, ".-", color=c, label="RGB"[m])
    bx.set_xlabel("point along the path")
    bx.set_ylabel("pressure (kPa)")
    bx.set_title(f"worst step {tr.worst_step_pa / KPA:.0f} kPa "
                 f"(without switching: {tr.smooth_step_pa / KPA:.0f} kPa)")
    bx.legend(fontsize=8)
    fig.tight_layout()
    save_figure(fig, path)
