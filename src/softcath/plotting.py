"""The one place softcath sets up matplotlib (the ``plot`` extra) and writes a figure.

Every figure is drawn headless (the Agg back-end, so plots work on a server or
in CI) and written as a PNG whose folder is created if needed.
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["pyplot", "save_figure"]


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
