"""The guided-tendon arc: the closed form the calibration uses for the rod backbone.

Paper: Ashwin K. P. and A. Ghosal, "A soft-robotic end-effector for
independently actuating endoscopic catheters", ASME Journal of Mechanisms and
Robotics (JMR-19-1015), sections 2 and 4. The outer spring's coils guide each
MPAM at the offset ``a`` along the whole backbone. A tendon routed parallel to
the backbone at a fixed offset carries one tension along its length, so the
moment on every section is the same, a sum_i F_i u_i, and an inextensible
Kirchhoff rod clamped at the base bends into the circular arc

    EI kappa = a sum_i F_i u_i                       (kappa: the curvature vector)

(Rucker & Webster's tendon-robot statics for straight routing and no external
load; the exact special case of a Cosserat rod with guided tendons, without
its axial shortening). Each muscle's path on that arc has the length
L_i = L (1 - a kappa . u_i), and its tension is the MPAM law's force at that
length and its pressure, F_i = max(F(P_i, L_i), 0) (a slack muscle carries
nothing; a passive one stretched by the bend pulls back). The two equations
are solved together for kappa (a 2-vector in the cross-section).

The tip is that of the arc of length L = the backbone's: lateral
(1 - cos(kappa L)) / kappa toward the bend, axial sin(kappa L) / kappa.

The blocked tip force of section 5.3 (the lateral force that holds the tip on
the un-actuated axis) is taken in the small-deflection beam: a tip moment M
and a tip force Ft give zero deflection when M L^2 / 2EI = Ft L^3 / 3EI, so
Ft = 3 M / (2 L), with the muscle at the length the S-shaped backbone leaves
it (tip rotation M L / 4EI).

Everything is SI. Used by :mod:`softcath.calibrate.figures` until the rod
solver of the kinematics gives the same (it must: this is its exact special
case).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..design import EndEffectorDesign
from ..errors import ConvergenceError

__all__ = ["ArcPose", "guided_arc", "blocked_tip_force"]


@dataclass(frozen=True)
class ArcPose:
    """The guided-arc pose for one pressure triple (SI)."""

    pressures: tuple[float, float, float]   #: Pa, R G B
    curvature: np.ndarray                   #: (2,) curvature vector in the cross-section (1/m)
    forces: tuple[float, float, float]      #: N, each muscle's tension
    lengths: tuple[float, float, float]     #: m, each muscle's path length on the arc
    tip: np.ndarray                         #: (3,) tip of the backbone (m)
    converged: bool
    residual: float                         #: |EI kappa - a sum F u| (N m)
    backbone_length: float                  #: m, the un-actuated tip's height

    @property
    def deflection(self) -> float:
        """Distance of the tip from the un-actuated tip (m), the paper's delta_e."""
        return float(np.linalg.norm(self.tip - np.array([0.0, 0.0, self.backbone_length])))

    @property
    def lateral(self) -> float:
        """Distance of the tip from the un-actuated axis, front view (m)."""
        return float(np.hypot(self.tip[0], self.tip[1]))


def _directions(design: EndEffectorDesign) -> np.ndarray:
    ang = np.asarray(design.muscle_angles, dtype=float)
    return np.stack([np.cos(ang), np.sin(ang)], axis=1)


def _law(design: EndEffectorDesign, model):
    from ..mpam import get_model

    return get_model(design.muscle.law if model is None else model)


def guided_arc(design: EndEffectorDesign, pressures_pa, *, model=None) -> ArcPose:
    """The arc of the guided backbone for pressures (Pa) of R, G, B (module doc)."""
    from scipy.optimize import root

    law = _law(design, model)
    muscle = design.muscle
    p = np.asarray(pressures_pa, dtype=float).reshape(3)
    u = _directions(design)
    a, ei, length = design.muscle_offset, design.flexural_rigidity, design.backbone_length
    lm0 = muscle.length
    # Muscle paths are bounded by the law's domain: from the braid's lock to the
    # bore closing (docs/mpam-model.md). Keep curvatures inside it.
    la_lo = 2.0 * muscle.frustum_length + (muscle.length - 2.0 * muscle.frustum_length) \
        / (math.cos(muscle.braid_angle) * math.sqrt(3.0))
    k_max = (1.0 - la_lo / lm0) / a * 0.999

    def forces(kv):
        strain = a * (u @ kv)
        lengths = lm0 * (1.0 - np.clip(strain, -0.05, 1.0 - la_lo / lm0))
        f = np.asarray(law.force(muscle, p, lengths), dtype=float)
        return np.maximum(f, 0.0), lengths

    def g(kv):
        f, _ = forces(kv)
        return (ei * kv - a * (u.T @ f)) / (ei / length)

    # Start from the moment of the muscles held straight.
    f0, _ = forces(np.zeros(2))
    k0 = a * (u.T @ f0) / ei
    if np.linalg.norm(k0) > k_max:
        k0 *= k_max / np.linalg.norm(k0)
    sol = root(g, k0 * 0.5, method="hybr", options={"xtol": 1e-13})
    kv = np.asarray(sol.x, dtype=float)
    f, lengths = forces(kv)
    res = float(np.linalg.norm(ei * kv - a * (u.T @ f)))
    ok = bool(sol.success) and res < 1e-9
    kappa = float(np.linalg.norm(kv))
    if kappa * length < 1e-12:
        tip = np.array([0.0, 0.0, length])
    else:
        th = kappa * length
        d = kv / kappa
        lat = (1.0 - math.cos(th)) / kappa
        tip = np.array([lat * d[0], lat * d[1], math.sin(th) / kappa])
    pose = ArcPose(pressures=tuple(float(v) for v in p), curvature=kv,
                   forces=tuple(float(v) for v in f), lengths=tuple(float(v) for v in lengths),
                   tip=tip, converged=ok, residual=res, backbone_length=length)
    return pose


def blocked_tip_force(design: EndEffectorDesign, pressure_pa: float, *, model=None) -> float:
    """Lateral tip force (N) that holds one muscle's tip on the axis (module doc)."""
    from scipy.optimize import brentq

    law = _law(design, model)
    muscle = design.muscle
    a, ei, length = design.muscle_offset, design.flexural_rigidity, design.backbone_length

    def g(f):
        rotation = a * f * length / (4.0 * ei)
        lm = muscle.length * (1.0 - a * rotation / length)
        return float(law.force(muscle, pressure_pa, lm)) - f

    f_hi = float(law.force(muscle, pressure_pa, muscle.length))
    if f_hi <= 0.0:
        return 0.0
    if g(f_hi) > 0.0:  # pragma: no cover - the muscle only weakens as it shortens
        raise ConvergenceError("blocked tip force: the muscle force grows as it shortens")
    f = brentq(g, 0.0, f_hi, xtol=1e-12)
    return 1.5 * a * f / length
