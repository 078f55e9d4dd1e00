"""Inverse kinematics: a point of the camera's front view in, muscle pressures out (section 5).

- :mod:`~softcath.inverse.hexagon`: the projected workspace hexagon, its sectors,
  eq. (18) and the clamp of Fig. 25 (no forward model needed).
- :mod:`~softcath.inverse.table`: pressure <-> deflection look-up tables, cached on disk.
- :mod:`~softcath.inverse.surrogate`: each muscle pair's forward kinematics as bicubic
  tables, for Newton.
- :mod:`~softcath.inverse.model`: the model-based solver (batch and one-target paths).
- :mod:`~softcath.inverse.solve`: the paper's method and the model-based one
  (:func:`solve_ik`, :class:`IKSolver`).
- :mod:`~softcath.inverse.trajectory`: lines and circles traced through the workspace
  (Fig. 26, 27); :mod:`~softcath.inverse.accuracy`: both methods against forward
  kinematics.

See docs/inverse.md.
"""

from ..errors import ForwardUnavailable
from .forward import ForwardModel, KinematicsForward
from .hexagon import SECTOR_NAMES, SECTOR_PAIRS, Decomposition, ProjectedWorkspace
from .solve import METHODS, PREDICTIONS, IKResult, IKSolver, get_solver, solve_ik
from .table import PressureTable, TableSet

__all__ = [
    "SECTOR_NAMES",
    "SECTOR_PAIRS",
    "Decomposition",
    "ProjectedWorkspace",
    "PressureTable",
    "TableSet",
    "ForwardModel",
    "ForwardUnavailable",
    "KinematicsForward",
    "METHODS",
    "PREDICTIONS",
    "IKResult",
    "IKSolver",
    "get_solver",
    "solve_ik",
]
