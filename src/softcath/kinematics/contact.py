"""Tip force and contact on the rod model (section 5.3: the tissue-safety argument).

Section 5.3 measured "the maximum lateral force generated at the tip of the
end-effector" as 0.2 N. Here: :func:`blocked_tip_force` is the lateral force
on the catheter tip that holds it on the un-actuated axis against the
pressurised muscles (the force the tip presses on tissue it cannot push
aside), :func:`tip_stiffness` the lateral stiffness of the tip about its free
pose; the pose under any tip force is ``solve_rod(..., tip_force_n=...)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..design import EndEffectorDesign
from .inputs import check_pressures
from .result import PoseResult
from .rod import ROD_ELEMENTS, solve_rod

__all__ = ["TipForce", "blocked_tip_force", "tip_stiffness"]


@dataclass(frozen=True)
class TipForce:
    """The blocked lateral tip force and the free tip's stiffness for one pressure triple."""

    pressures_pa: np.ndarray       #: (3,) Pa
    free: PoseResult               #: the pose without a tip force
    blocked: PoseResult            #: the pose with the blocking force
    blocked_force_vector_n: np.ndarray  #: (3,) N on the catheter tip, holding it on the axis
    blocked_force_n: float         #: its magnitude (N)
    stiffness_n_per_m: float       #: lateral stiffness of the free tip (N/m)
    converged: bool


def _lateral(pose: PoseResult, direction: np.ndarray) -> float:
    """Signed lateral distance (m) of the catheter tip along ``direction`` (unit, in x-y)."""
    return float(np.asarray(pose.catheter_tip_m)[:2] @ direction)


def blocked_tip_force(design: EndEffectorDesign, pressures_pa, *,
                      mpam_model: str | None = None, elements: int = ROD_ELEMENTS,
                      tolerance_m: float = 1e-7, stiffness_step_n: float = 2e-3) -> TipForce:
    """The lateral force on the catheter tip that holds it on the un-actuated axis.

    The free pose bends in the plane of the muscles' resultant, and the
    blocking force acts mostly against that direction: its magnitude along it
    is first the root of the catheter tip's distance along the free bend,
    found by the secant method on a bracket (each step a rod solve with that
    tip force). The pose does not stay in that plane, though, when the passive
    muscles pull back (the braid-energy law's bladder): they sit 88.5 and
    127.5 deg either side of R, say, and the nearly straight blocked rod
    stretches them differently from the bent free one, which turns the bend
    (by 1.6 mm at the tip for R 413 + G 689.4 kPa). So both lateral components
    of the force are then refined by Newton's method on both lateral
    components of the tip, with a forward-difference Jacobian (two rod solves
    per step), until the tip is within ``tolerance_m`` of the axis. The
    stiffness is the central difference of the tip's lateral position for
    ``+-stiffness_step_n`` along the free bend about the free pose.
    """
    p = check_pressures(design, pressures_pa)
    if p.ndim != 1:
        raise ValueError("blocked_tip_force takes one pressure triple")

    def solve(force_n: np.ndarray) -> PoseResult:
        return solve_rod(design, p, tip_force_n=force_n, mpam_model=mpam_model,
                         elements=elements)

    free = solve(np.zeros(3))
    xy = np.asarray(free.catheter_tip_m)[:2]
    dist = float(np.hypot(*xy))
    if dist < 1e-12:
        angle = design.muscle_angles[0]
        direction = np.array([math.cos(angle), math.sin(angle)])
    else:
        direction = xy / dist
    push = np.array([-direction[0], -direction[1], 0.0])
    h = stiffness_step_n
    plus = _lateral(solve(push * -h), direction)
    minus = _lateral(solve(push * h), direction)
    stiffness = 2.0 * h / (plus - minus) if plus != minus else math.inf
    conv = bool(free.converged)
    if dist < 1e-12:
        return TipForce(p, free, free, np.zeros(3), 0.0, stiffness, conv)
    # Bracket: f = 0 gives +dist; grow f until the tip crosses the axis.
    lo, d_lo = 0.0, dist
    hi = max(dist * stiffness, 1e-3) if math.isfinite(stiffness) else 1e-3
    pose_hi = solve(push * hi)
    d_hi = _lateral(pose_hi, direction)
    for _ in range(30):
        if d_hi <= 0.0:
            break
        lo, d_lo = hi, d_hi
        hi *= 2.0
        pose_hi = solve(push * hi)
        d_hi = _lateral(pose_hi, direction)
    best = pose_hi
    f = hi
    for _ in range(60):
        f = hi - d_hi * (hi - lo) / (d_hi - d_lo)
        if not lo < f < hi:
            f = 0.5 * (lo + hi)
        best = solve(push * f)
        d = _lateral(best, direction)
        if abs(d) <= tolerance_m:
            break
        if d > 0.0:
            lo, d_lo = f, d
        else:
            hi, d_hi = f, d
    force, best = _hold_on_axis(solve, push * f, best, tolerance_m, h)
    off = float(np.hypot(*np.asarray(best.catheter_tip_m)[:2]))
    conv = conv and bool(best.converged) and off <= tolerance_m
    return TipForce(pressures_pa=p, free=free, blocked=best, blocked_force_vector_n=force,
                    blocked_force_n=float(np.linalg.norm(force)),
                    stiffness_n_per_m=float(stiffness), converged=conv)


def _hold_on_axis(solve, force: np.ndarray, pose: PoseResult, tolerance_m: float,
                  step_n: float, max_steps: int = 12) -> tuple[np.ndarray, PoseResult]:
    """Newton's method on the lateral force (x, y) for the catheter tip's (x, y) = 0."""
    force = force.copy()
    for _ in range(max_steps):
        tip = np.asarray(pose.catheter_tip_m)[:2]
        if np.hypot(*tip) <= tolerance_m:
            break
        jac = np.empty((2, 2))
        for k in range(2):
            nudged = force.copy()
            nudged[k] += step_n
            jac[:, k] = (np.asarray(solve(nudged).catheter_tip_m)[:2] - tip) / step_n
        force[:2] -= np.linalg.solve(jac, tip)
        pose = solve(force)
    return force, pose


def tip_stiffness(design: EndEffectorDesign, pressures_pa, **kw) -> float:
    """Lateral stiffness (N/m) of the catheter tip about its free pose (rod model)."""
    return blocked_tip_force(design, pressures_pa, **kw).stiffness_n_per_m
