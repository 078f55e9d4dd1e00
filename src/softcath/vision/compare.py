"""The model against the measurement (paper, section 4.1 and Fig. 15-18).

The paper sets the computed pose of the end-effector beside the
reconstructed one and reports the largest error at the tip ("about 1 mm",
Fig. 15-17). :func:`compare_pose` does the same for any measured pose: it
runs the forward kinematics (:func:`softcath.kinematics.solve_pose`) at the
pressures the measurement was taken at, and reports

- ``tip_error``: distance between the measured tip (the marker) and the
  model's tip;
- ``errors``: distance of every measured backbone point from the model's
  backbone (a curve; points past its ends measured to the end), and their
  largest (``max_error``) and RMS values.

:func:`plot_comparison` draws both backbones in 3-D and in the three views,
as Fig. 15-18 do.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..plotting import fit_3d_box, pyplot, save_figure, view_across_bend
from ..units import MM
from .geometry import polyline_distance
from .reconstruct import Reconstruction

__all__ = ["Comparison", "compare_with_model", "compare_pose", "plot_comparison"]


@dataclass(frozen=True)
class Comparison:
    """Measured and modelled pose side by side. Metres; pressures in Pa.

    Attributes:
        measured_backbone_m, measured_tip_m: from the reconstruction.
        model_backbone_m, model_tip_m: from the model.
        errors_m: (n,) distance of each measured backbone point from the model's curve.
        tip_error_m, max_error_m, rms_error_m: the figures of the comparison.
        pressures_pa: (3,) the pressures R, G, B the model was run at (NaN if not known).
        model_converged: the model's equilibrium iteration met its tolerance.
    """

    measured_backbone_m: np.ndarray
    measured_tip_m: np.ndarray
    model_backbone_m: np.ndarray
    model_tip_m: np.ndarray
    errors_m: np.ndarray
    tip_error_m: float
    max_error_m: float
    rms_error_m: float
    pressures_pa: np.ndarray
    model_converged: bool


def compare_with_model(measured: Reconstruction, model_backbone, model_tip=None, *,
                       pressures=None, model_converged: bool = True) -> Comparison:
    """Compare a reconstruction with a model backbone (n, 3) in metres, base frame."""
    mb = np.asarray(model_backbone, dtype=float)
    if mb.ndim != 2 or mb.shape[1] != 3 or len(mb) < 2:
        raise InputError(f"model backbone must be an (n, 3) array, got shape {mb.shape}")
    mt = mb[-1] if model_tip is None else np.asarray(model_tip, dtype=float)
    err = polyline_distance(measured.backbone_m, mb)
    p = np.full(3, np.nan) if pressures is None else np.asarray(pressures, dtype=float)
    return Comparison(measured_backbone_m=measured.backbone_m, measured_tip_m=measured.tip_m,
                      model_backbone_m=mb, model_tip_m=mt, errors_m=err,
                      tip_error_m=float(np.linalg.norm(measured.tip_m - mt)),
                      max_error_m=float(err.max()), rms_error_m=float(np.sqrt(np.mean(err**2))),
                      pressures_pa=p, model_converged=bool(model_converged))


def compare_pose(design, pressures_pa, measured: Reconstruction, **solve_kwargs) -> Comparison:
    """Run the forward kinematics at ``pressures_pa`` (R, G, B) and compare.

    ``solve_kwargs`` go to :func:`softcath.kinematics.solve_pose` (``method``,
    ``segments``).
    """
    from ..kinematics import solve_pose

    p = np.asarray(pressures_pa, dtype=float)
    if p.shape != (3,):
        raise InputError(f"need 3 pressures (R, G, B) in kPa, got shape {p.shape}")
    pose = solve_pose(design, p, **solve_kwargs)
    return compare_with_model(measured, pose.backbone_m, pose.tip_m, pressures=p,
                              model_converged=bool(pose.converged))


def plot_comparison(comp: Comparison, path: str | Path, title: str | None = None) -> Path:
    """Write a PNG of both backbones: 3-D and the front (x-y) and two side views (mm)."""
    plt = pyplot()

    meas, model = comp.measured_backbone_m / MM, comp.model_backbone_m / MM
    fig = plt.figure(figsize=(10, 8.5))
    ax3 = fig.add_subplot(2, 2, 1, projection="3d")
    ax3.plot(*model.T, "-o", color="tab:blue", ms=3, label="model")
    ax3.plot(*meas.T, "-", color="tab:red", lw=2, label="measured")
    ax3.scatter(*(comp.measured_tip_m / MM), color="tab:red", s=30)
    fit_3d_box(ax3, np.vstack([meas, model]))
    view_across_bend(ax3, comp.model_tip_m[:2])
    ax3.set_xlabel("x (mm)")
    ax3.set_ylabel("y (mm)")
    ax3.set_zlabel("z (mm)")
    ax3.legend(loc="upper left", fontsize=8)
    views = [((0, 1), "front view (x-y)"), ((0, 2), "side view (x-z)"),
             ((1, 2), "side view (y-z)")]
    for k, ((a, b), label) in enumerate(views):
        ax = fig.add_subplot(2, 2, k + 2)
        ax.plot(model[:, a], model[:, b], "-o", color="tab:blue", ms=3, label="model")
        ax.plot(meas[:, a], meas[:, b], "-", color="tab:red", lw=2, label="measured")
        ax.plot(comp.model_tip_m[a] / MM, comp.model_tip_m[b] / MM, "s", color="tab:blue")
        ax.plot(comp.measured_tip_m[a] / MM, comp.measured_tip_m[b] / MM, "o", color="tab:red")
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel(f"{'xyz'[a]} (mm)")
        ax.set_ylabel(f"{'xyz'[b]} (mm)")
        ax.grid(True, alpha=0.3)
        ax.set_title(label, fontsize=9)
    head = title or "model against measurement"
    fig.suptitle(f"{head}\ntip error {comp.tip_error_m / MM:.2f} mm, largest backbone error "
                 f"{comp.max_error_m / MM:.2f} mm, RMS {comp.rms_error_m / MM:.2f} mm", fontsize=10)
    fig.tight_layout()
    return save_figure(fig, path)
