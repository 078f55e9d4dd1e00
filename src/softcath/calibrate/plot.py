"""Pictures of a calibration: measurements against the model before and after the fit."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..plotting import pyplot, save_figure
from ..units import KPA, MM
from .data import MuscleTable, TipTable
from .fit import CalibrationResult, resolve_model

__all__ = ["plot_calibration"]


def _muscle_panel(ax, table: MuscleTable, result: CalibrationResult, model) -> None:
    from .fit import _muscle_for

    lengths = np.where(np.isnan(table.length), -1.0, table.length)
    groups = sorted({(float(L), float(f)) for L, f in zip(lengths, np.round(table.force, 6),
                                                        strict=True)})
    colours = ["tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown"]
    p_line = np.linspace(0.0, float(np.max(table.pressure)), 80)
    for g, (L, f) in enumerate(groups[:len(colours)]):
        c = colours[g]
        sel = (lengths == L) & (np.round(table.force, 6) == f)
        lm = np.nan if L < 0 else L
        label = (f"{(result.design.muscle.length if L < 0 else L) / MM:g} mm, {f:g} N")
        ax.plot(table.pressure[sel] / KPA, table.contraction[sel] / MM, "x", color=c,
                label=f"measured ({label})")
        for design, style in ((result.start_design, ":"), (result.design, "-")):
            muscle = _muscle_for(design, lm)
            ax.plot(p_line / KPA, np.asarray(model.contraction(muscle, p_line, f)) / MM,
                    style, color=c, lw=1)
    ax.plot([], [], "k:", lw=1, label="model before")
    ax.plot([], [], "k-", lw=1, label="model after")
    ax.set_xlabel("pressure (kPa)")
    ax.set_ylabel("contraction (mm)")
    ax.legend(fontsize=7)
    ax.set_title(f"{Path(table.source).name}: MPAM contraction")


def _tip_panel(ax, table: TipTable, result: CalibrationResult, model) -> None:
    from .fit import _tip_prediction

    before, _ = _tip_prediction(result.start_design, model, table.pressures)
    after, _ = _tip_prediction(result.design, model, table.pressures)
    m = table.tip / MM
    ax.plot(m[:, 0], m[:, 1], "kx", label="measured")
    ax.plot(before[:, 0] / MM, before[:, 1] / MM, "o", mfc="none", color="0.6",
            label="model before")
    ax.plot(after[:, 0] / MM, after[:, 1] / MM, "o", mfc="none", color="tab:red",
            label="model after")
    for k in range(len(m)):
        ax.plot([m[k, 0], after[k, 0] / MM], [m[k, 1], after[k, 1] / MM], "-",
                color="tab:red", lw=0.5)
    ax.set_aspect("equal")
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.legend(fontsize=7)
    ax.set_title(f"{Path(table.source).name}: tip, front view")


def plot_calibration(result: CalibrationResult, datasets, path: str | Path) -> Path:
    """One panel per data set: measured points, the model at the start and after the fit."""
    plt = pyplot()

    model = result.muscle_model
    if model is None:
        _, model = resolve_model(result.model)
    n = len(datasets)
    fig, axes = plt.subplots(1, n, figsize=(5.5 * n, 4.5), squeeze=False)
    for ax, d in zip(axes[0], datasets, strict=True):
        if isinstance(d, MuscleTable):
            _muscle_panel(ax, d, result, model)
        else:
            _tip_panel(ax, d, result, model)
    fig.suptitle(f"calibration ({result.model} model): RMS {result.rms_before_mm:.3g} mm -> "
                 f"{result.rms_after_mm:.3g} mm", fontsize=10)
    fig.tight_layout()
    return save_figure(fig, path)
