"""Figures of the MPAM models: the paper's Figs. 6-7 (pressure vs contraction) and Fig. 8.

matplotlib (the ``plot`` extra) with the Agg back-end; every function writes a
PNG and returns its path, creating the folder if needed.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..design import MuscleGeometry
from ..paper import condition, paper
from ..plotting import pyplot, save_figure
from ..units import MM

__all__ = ["plot_curves", "plot_stiffness", "paper_points"]

def paper_points() -> tuple[tuple[float, float, str], ...]:
    """The paper's reference points for the 45 mm muscle: (pressure kPa, contraction mm, label)."""
    free, loaded = paper("mpam.free_contraction"), paper("mpam.loaded_contraction")
    p, load = condition("p_100psi"), condition("load_table1")
    return (
        (p, free.value, f"{free.value} mm free ({free.source.split(' (')[0]})"),
        (p, loaded.value, f"{loaded.value} mm under {load} N (Table 1)"),
    )


def plot_curves(muscle: MuscleGeometry, path, pressures_kpa: np.ndarray,
                curves_mm: dict[str, np.ndarray], *, force_n: float = 0.0,
                critical_kpa: float | None = None, loaded_mm: np.ndarray | None = None) -> Path:
    """Contraction against pressure for each model (Figs. 6-7 style)."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7.0, 4.6), dpi=120)
    styles = {"improved": ("C3", "-", 2.2), "ideal": ("C0", "--", 1.4),
              "tondu": ("C2", "-.", 1.4), "hocking": ("C1", ":", 1.8)}
    for name, values in curves_mm.items():
        color, ls, lw = styles.get(name, ("k", "-", 1.0))
        ax.plot(pressures_kpa, values, ls, color=color, lw=lw, label=name)
    if loaded_mm is not None:
        ax.plot(pressures_kpa, loaded_mm, "-", color="C3", lw=1.0, alpha=0.6,
                label="improved, 1.69 N load")
    length_mm = muscle.length / MM
    if abs(length_mm - 45.0) < 1e-9:
        for p, c, label in paper_points():
            ax.plot([p], [c], "ks" if "free" in label else "k^", ms=6, label=f"paper: {label}")
        ax.axhspan(0.17 * length_mm, 0.23 * length_mm, xmin=0.9, color="0.85", zorder=0,
                   label="paper: ~20 % at 827 kPa")
    if critical_kpa is not None and critical_kpa > 0:
        ax.axvline(critical_kpa, color="C3", lw=0.8, ls=(0, (2, 3)))
        ax.annotate(f"critical {critical_kpa:.0f} kPa", (critical_kpa, 0.0),
                    textcoords="offset points", xytext=(4, 6), fontsize=8, color="C3")
    ax.axhline(0.0, color="0.5", lw=0.6)
    ax.set_xlabel("pressure (kPa)")
    ax.set_ylabel("contraction (mm)")
    load = f", load {force_n:g} N" if force_n else ""
    ax.set_title(f"MPAM {length_mm:g} mm{load}: contraction vs pressure")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="center right", framealpha=0.9)
    fig.tight_layout()
    return save_figure(fig, path, dpi=120)


def plot_stiffness(muscle: MuscleGeometry, path, pressure_kpa: float, force_n: np.ndarray,
                   displacement_mm: dict[str, np.ndarray]) -> Path:
    """Axial force against displacement from the free contracted length (Fig. 8 style)."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6.4, 4.4), dpi=120)
    for name, d in displacement_mm.items():
        ax.plot(d, force_n, lw=2.0 if name == "improved" else 1.2, label=name)
    top = float(np.max(force_n))
    for key, ls in (("mpam.stiffness_model", "--"), ("mpam.stiffness_measured", ":")):
        k = paper(key).value
        label = f"paper {'model' if key.endswith('model') else 'measured'} {k:g} N/mm"
        ax.plot([0.0, top / k], [0.0, top], "k", ls=ls, lw=1.0, label=label)
    ax.set_xlabel("axial displacement from the free contracted length (mm)")
    ax.set_ylabel("axial force (N)")
    ax.set_title(f"MPAM {muscle.length / MM:g} mm at {pressure_kpa:g} kPa (Fig. 8)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return save_figure(fig, path, dpi=120)
