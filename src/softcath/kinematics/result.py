"""The forward kinematics' result type, :class:`PoseResult`, and the combination names.

Every backbone model (:mod:`softcath.kinematics.models`) returns a
:class:`PoseResult`; its fields are in SI, in the base frame (z along the
un-actuated axis, muscle angles from +x, section 4).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["PoseResult", "COMBINE_METHODS", "DEFAULT_COMBINE"]

#: How :func:`solve_pose` combines two or three pressurised muscles: the resultant
#: moment and an inextensible backbone (``"moment"``), or the paper's steps 1-7 of
#: section 4 (``"paper"``, which stretches or shortens the backbone).
COMBINE_METHODS = ("moment", "paper")
DEFAULT_COMBINE = "moment"


@dataclass(eq=False)
class PoseResult:
    """The pose for one pressure triple (shapes as shown) or a batch (a leading ``N``).

    All lengths in m, forces in N, pressures in Pa, in the base frame (z along
    the un-actuated axis, muscle angles from +x). Treat it as read-only (it is
    not frozen only because a frozen dataclass costs microseconds to build,
    which the real-time scalar path cannot spare).
    """

    pressures_pa: np.ndarray     #: (3,) Pa, order R, G, B
    tip_m: np.ndarray            #: (3,) m, last backbone node
    tangent: np.ndarray          #: (3,) unit direction of the last backbone segment
    deflection_m: np.ndarray     #: () m, distance of the tip from its un-actuated position
    backbone_m: np.ndarray | None  #: (n+1, 3) m, backbone nodes, base first (None if not kept)
    muscles_m: np.ndarray | None  #: (3, n+1, 3) m, muscle nodes, order R, G, B
    converged: np.ndarray        #: () every equilibrium reached its tolerance
    bending_plane: np.ndarray    #: (2,) direction cosines (l_r, m_r) of eq. (15)
    forces_n: np.ndarray         #: (3,) equilibrium axial load of each muscle alone (N)
    contractions_m: np.ndarray   #: (3,) equilibrium contraction of each muscle (m)
    method: str = "fast"
    segments: int = 15
    #: per-muscle :class:`~softcath.kinematics.equilibrium.MuscleEquilibrium`
    #: (None for a muscle at zero pressure); only for a single pressure triple.
    equilibria: tuple | None = None
    #: how two or three muscles were combined (:data:`COMBINE_METHODS`)
    combine: str = DEFAULT_COMBINE
    #: () N, force of the equivalent actuator ``|sum F_k u_k|`` (eq. (14) divided by
    #: ``a``); the muscle's own force for one muscle, 0 with none
    equivalent_force_n: np.ndarray | None = None
    #: () the equivalent force exceeds what eq. (10)'s geometry can balance (the
    #: cantilever relation has no solution): the pose is the most bent one on the
    #: monotone branch and ``converged`` is False. Only ``combine="moment"``.
    at_limit: np.ndarray | None = None
    #: the backbone model that made the pose (:data:`softcath.kinematics.MODELS`)
    model: str = "paper"
    #: (3,) m, length of each muscle's fibre along the posed geometry (None: from
    #: the polylines, :meth:`fibre_length_m`)
    fibre_lengths_m: np.ndarray | None = None
    #: (3,) m, length the MPAM law gives each muscle at its force and pressure
    #: (None: ``l_m - contraction``, :meth:`mpam_length_m`)
    mpam_lengths_m: np.ndarray | None = None
    #: () the solver's residual in its own unit (the rod: largest force/moment
    #: balance error, N); NaN where the model reports none
    residual: np.ndarray | float = float("nan")
    #: (3,) m, end of the rigid tip link (catheter tip) where the model has one
    catheter_tip_m: np.ndarray | None = None

    @property
    def is_batch(self) -> bool:
        return self.tip_m.ndim == 2

    @property
    def projected_tip_m(self) -> np.ndarray:
        """The tip in the front view (x, y), the plane the inverse kinematics works in."""
        return self.tip_m[..., :2]

    @property
    def bending_plane_angle_to_j_rad(self) -> np.ndarray:
        """Angle between the plane of bending and the j (y) axis (rad), section 4.1.

        The plane contains k and ``a_r = (l_r, m_r)``; its angle with j is
        ``arccos(|m_r| / |(l_r, m_r)|)``, in [0, pi/2]. NaN without bending.
        """
        lr, mr = self.bending_plane[..., 0], self.bending_plane[..., 1]
        norm = np.hypot(lr, mr)
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(norm > 0, np.arccos(np.clip(np.abs(mr) / norm, 0, 1)), np.nan)

    def fibre_length_m(self) -> np.ndarray:
        """(3,) or (N, 3) m: each muscle's length along the pose (polyline if not stored)."""
        if self.fibre_lengths_m is not None:
            return self.fibre_lengths_m
        if self.muscles_m is None:
            raise ValueError("this pose keeps no muscle polylines (polylines/muscles=False)")
        return np.linalg.norm(np.diff(self.muscles_m, axis=-2), axis=-1).sum(axis=-1)

    def mpam_length_m(self, muscle_length_m: float) -> np.ndarray:
        """(3,) or (N, 3) m: the MPAM law's length of each muscle, ``l_m - contraction``."""
        if self.mpam_lengths_m is not None:
            return self.mpam_lengths_m
        return muscle_length_m - np.asarray(self.contractions_m)
