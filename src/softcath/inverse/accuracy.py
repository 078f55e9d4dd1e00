"""How far each IK method's answer lands from its target, across the workspace (section 5.2).

The paper reports about 9 degrees between the predicted and the measured tip
"at the farthest reach" for its open-loop method. :func:`survey` measures the
model-side part of that error: targets on rays from the origin at fractions
of the way to the hexagon's boundary, each solved by both methods, and the
tip that forward kinematics predicts at those pressures compared with the
target (its distance in the front view, and its angle seen from the origin).
The experimental part (model versus the real device) is the forward model's
accuracy, reported by the forward-kinematics and vision parts.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..units import MM
from .solve import IKSolver

__all__ = ["AccuracySurvey", "survey", "angle_between"]


def angle_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Unsigned angle (rad) between 2-D vectors a and b (..., 2); 0 where either is zero."""
    cross = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
    dot = np.einsum("...i,...i->...", a, b)
    ang = np.abs(np.arctan2(cross, dot))
    nonzero = (np.linalg.norm(a, axis=-1) > 0) & (np.linalg.norm(b, axis=-1) > 0)
    return np.where(nonzero, ang, 0.0)


@dataclass(frozen=True)
class AccuracySurvey:
    """Errors of both methods on a polar grid of targets inside the hexagon.

    Attributes:
        targets_m: (N, 2) targets, m.
        fraction: (N,) how far each target is toward the hexagon's boundary (1: on it).
        paper_error_m, model_error_m: (N,) front-view distance from the
            forward-kinematics tip to the target, m.
        paper_angle_rad, model_angle_rad: (N,) angle between that tip and the
            target seen from the origin, rad.
        model_clamped: (N,) the target lies in the hexagon but outside the
            forward model's workspace (the model-based answer is moved onto it).
        model_converged: (N,) the model-based solver met its tolerance.
    """

    targets_m: np.ndarray
    fraction: np.ndarray
    paper_error_m: np.ndarray
    paper_angle_rad: np.ndarray
    model_error_m: np.ndarray
    model_angle_rad: np.ndarray
    model_clamped: np.ndarray
    model_converged: np.ndarray

    def summary(self) -> dict[str, float]:
        """The figures docs/inverse.md quotes, in mm and degrees."""
        far = self.fraction >= 1.0 - 1e-9
        reach = ~self.model_clamped

        def mx(a):
            return float(np.max(a)) if a.size else float("nan")

        def rms(a):
            return float(np.sqrt(np.mean(a**2))) if a.size else float("nan")

        return {
            "targets": int(len(self.targets_m)),
            "paper_max_angle_deg": math.degrees(mx(self.paper_angle_rad)),
            "paper_far_reach_max_angle_deg": math.degrees(mx(self.paper_angle_rad[far])),
            "paper_far_reach_mean_angle_deg":
                math.degrees(float(np.mean(self.paper_angle_rad[far]))) if far.any()
                else float("nan"),
            "paper_max_error_mm": mx(self.paper_error_m) / MM,
            "paper_rms_error_mm": rms(self.paper_error_m) / MM,
            "model_reachable_targets": int(reach.sum()),
            "model_max_error_mm": mx(self.model_error_m[reach]) / MM,
            "model_max_angle_deg": math.degrees(mx(self.model_angle_rad[reach])),
            "model_outside_workspace_targets": int(self.model_clamped.sum()),
            "model_outside_max_error_mm": mx(self.model_error_m[self.model_clamped]) / MM,
            "model_not_converged": int((~self.model_converged).sum()),
        }


def survey(solver: IKSolver, directions: int = 72, rings: int = 10) -> AccuracySurvey:
    """Both methods on ``directions`` rays x ``rings`` fractions (1/rings ... 1) of the hexagon."""
    for name, value, low in (("directions", directions, 3), ("rings", rings, 1)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or \
                not low <= value <= 2000:
            raise InputError(f"{name} = {value!r} is out of range; allowed whole numbers "
                             f"[{low}, 2000]")
    ang = np.linspace(0.0, 2 * math.pi, directions, endpoint=False)
    edge = solver.workspace.boundary_point(ang)  # (D, 2)
    frac = np.arange(1, rings + 1) / rings
    targets = (frac[:, None, None] * edge[None, :, :]).reshape(-1, 2)
    fraction = np.repeat(frac, directions)
    paper = solver.solve(targets, "paper", predict="model")
    model = solver.solve(targets, "model")
    pt = paper.predicted_tip_m[:, :2]
    mt = model.predicted_tip_m[:, :2]
    return AccuracySurvey(
        targets_m=targets, fraction=fraction,
        paper_error_m=np.linalg.norm(pt - targets, axis=1),
        paper_angle_rad=angle_between(targets, pt),
        model_error_m=np.linalg.norm(mt - targets, axis=1),
        model_angle_rad=angle_between(targets, mt),
        model_clamped=np.asarray(model.clamped, bool),
        model_converged=np.asarray(model.converged, bool))
