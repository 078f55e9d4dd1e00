"""The backbone model ``paper``: the section 4 scheme behind :class:`~.models.BackboneModel`.

Eq. (10) segments, the muscle-beam iteration of Table 1 and eq. (14)-(17) for
two muscles (:func:`~.pose.solve_pose`), unchanged; it knows no external load.
Paper: Ashwin K. P. and A. Ghosal, "A soft-robotic end-effector for
independently actuating endoscopic catheters", ASME Journal of Mechanisms and
Robotics (JMR-19-1015), section 4.
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError
from .inputs import has_tip_load
from .result import PoseResult

__all__ = ["PaperModel"]


class PaperModel:
    """The paper's scheme (:func:`~softcath.kinematics.pose.solve_pose`), unchanged.

    ``options`` are passed to ``solve_pose`` (``method``, ``combine``,
    ``segments``, ``contraction``, ``table``, ...). It knows no external load.
    """

    name = "paper"
    takes_wrench = False

    def __init__(self, **options) -> None:
        self.options = options

    def pose(self, design, pressures_pa, *, tip_force_n=None, tip_moment_nm=None,
             fast: bool = True, polylines: bool = True) -> PoseResult:
        from .pose import solve_pose

        if has_tip_load(tip_force_n, tip_moment_nm):
            raise InputError("the paper model takes no tip force; use --model rod")
        opts = dict(self.options)
        if not polylines:
            opts["polylines"] = False
        return solve_pose(design, pressures_pa, **opts)

    def tips(self, design, pressures_pa):
        from .pose import solve_pose

        res = solve_pose(design, np.asarray(pressures_pa, dtype=float).reshape(-1, 3),
                         polylines=False, **self.options)
        return (np.asarray(res.tip_m, dtype=float).reshape(-1, 3),
                np.asarray(res.converged, bool).reshape(-1))
