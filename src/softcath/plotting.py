"""The one place softcath sets up matplotlib (the ``plot`` extra) and writes a figure.

Every figure is drawn headless (the Agg back-end, so plots work on a server or
in CI) and written as a PNG whose folder is created if needed.
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["pyplot", "save_figure", "legend_below", "fit_3d_box", "view_across_bend"]


def pyplot():
    """``matplotlib.pyplot`` on the Agg back-end, imported only when a plot is asked for."""
    from .extras import require

    require("plot", what="drawing a plot")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig, path: str | Path, dpi: int = 110) -> Path:
    """Write ``fig`` to ``path`` (creating its folder), close it, and return the path."""
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=dpi)
    pyplot().close(fig)
    return out


def legend_below(ax, ncol: int = 2, gap: float = 0.14):
    """The axes' legend under its x label: inside, a legend hides part of a workspace
    drawing (a hexagon's corner, a vertex label) wherever it is put."""
    return ax.legend(loc="upper center", bbox_to_anchor=(0.5, -gap), ncol=ncol, fontsize=8,
                     frameon=False)


def fit_3d_box(ax, points, margin: float = 3.0, min_width: float = 20.0) -> None:
    """3-D axis limits around ``points`` (n, 3, mm) with equal scales on all three axes.

    A box of the whole reach (+-45 mm) makes a 20 mm bend look like a twitch;
    this one spans the drawn curves plus ``margin`` mm (z from the base up; x
    and y at least ``min_width`` mm, so a straight pose is not a line).
    """
    import numpy as np
    from matplotlib.ticker import MaxNLocator

    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    lo = pts.min(axis=0) - margin
    hi = pts.max(axis=0) + margin
    lo[2] = min(lo[2], 0.0)
    grow = np.maximum(min_width - (hi[:2] - lo[:2]), 0.0) / 2
    lo[:2] -= grow
    hi[:2] += grow
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(lo[2], hi[2])
    ax.set_box_aspect(hi - lo)
    for axis in (ax.xaxis, ax.yaxis, ax.zaxis):
        axis.set_major_locator(MaxNLocator(4))


def view_across_bend(ax, tip_xy, turn_deg: float = 30.0, elev_deg: float = 18.0) -> None:
    """Turn a 3-D axes to look across the bending plane (the plane of the axis and
    ``tip_xy``), turned ``turn_deg`` for depth, so the bend is seen side-on."""
    import math

    x, y = float(tip_xy[0]), float(tip_xy[1])
    plane = math.degrees(math.atan2(y, x)) if math.hypot(x, y) > 0 else 0.0
    ax.view_init(elev=elev_deg, azim=plane - 90 + turn_deg)
