"""The forward model the inverse kinematics inverts: an adapter over :mod:`softcath.kinematics`.

Inverse kinematics never computes a pose itself; it asks a
:class:`ForwardModel` for tip positions at given pressures. The default,
:class:`KinematicsForward`, calls ``softcath.kinematics.solve_pose`` (section
4 of the paper: MPAM statics, the segment model and two-muscle superposition).
Any object with the same three members can stand in for it (a calibrated
model, or a closed-form model in tests).
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from ..design import EndEffectorDesign
from ..errors import ForwardUnavailable

__all__ = ["ForwardModel", "KinematicsForward", "tips_and_convergence"]


@runtime_checkable
class ForwardModel(Protocol):
    """What inverse kinematics needs from a forward model (all SI, pressures in order R, G, B)."""

    #: Names the model and its code version; part of the look-up tables' cache key.
    model_id: str

    def tips(self, pressures_pa: np.ndarray) -> np.ndarray:
        """Tip positions (N, 3) m for pressures (N, 3) Pa."""
        ...

    def pose(self, pressures_pa: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Tip (3,) m and backbone points (n+1, 3) m for one pressure triple (3,) Pa."""
        ...


def tips_and_convergence(forward: ForwardModel, pressures_pa) -> tuple[np.ndarray, np.ndarray]:
    """Tips (N, 3) and whether the model converged for each row (N,).

    Uses the model's ``tips_converged`` when it has one; a model without it is
    taken to always converge (a closed-form model, for instance).
    """
    p = np.asarray(pressures_pa, dtype=float).reshape(-1, 3)
    fn = getattr(forward, "tips_converged", None)
    if fn is None:
        return np.asarray(forward.tips(p), dtype=float), np.ones(len(p), bool)
    tips, conv = fn(p)
    return np.asarray(tips, dtype=float), np.asarray(conv, bool).reshape(-1)


class KinematicsForward:
    """A backbone model of :mod:`softcath.kinematics` behind the :class:`ForwardModel` protocol.

    Args:
        design: the end-effector.
        method: the paper model's segment solver (``"fast"``: the closed form).
        model: the backbone model, ``"paper"`` (``solve_pose``) or ``"rod"`` (the
            Cosserat rod; its tips come from its per-design table, which is
            cached on disk beside the inverse's own tables).
    """

    def __init__(self, design: EndEffectorDesign, method: str = "fast",
                 model: str = "paper") -> None:
        try:
            from .. import kinematics
            solve_pose = kinematics.solve_pose
            backbone = kinematics.get_backbone_model(model)
        except (ImportError, AttributeError) as exc:
            raise ForwardUnavailable(
                "inverse kinematics needs forward kinematics (softcath.kinematics.solve_pose), "
                f"which is not available: {exc}") from None
        from .cache import source_fingerprint

        self.design = design
        self.method = method
        self.model = model
        self._solve = solve_pose
        self._backbone = backbone
        tag = "" if model == "paper" else f"{model}:"
        self.model_id = (f"softcath.kinematics:{tag}{method}:"
                         f"{source_fingerprint('softcath.kinematics', 'softcath.mpam')}")
        self._rod_table = None

    def _table(self):
        """The rod's table (:func:`~softcath.kinematics.rod_fast.rod_table`)."""
        if self._rod_table is None:
            from ..kinematics.rod_fast import rod_table

            self._rod_table = rod_table(self.design)
        return self._rod_table

    def _result(self, pressures_pa):
        if self.model == "rod":
            return self._table().pose(pressures_pa)
        return self._solve(self.design, pressures_pa, method=self.method)

    def _tips_converged(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if self.model == "rod":
            from ..kinematics.inputs import check_pressures

            check_pressures(self.design, p)
            return self._table().tips(p), np.ones(p.shape[0], dtype=bool)
        res = self._solve(self.design, p, method=self.method, polylines=False)
        return (np.asarray(res.tip_m, dtype=float).reshape(-1, 3),
                np.asarray(res.converged, bool).reshape(-1))

    def tips(self, pressures_pa: np.ndarray) -> np.ndarray:
        return self._tips_converged(np.asarray(pressures_pa, dtype=float).reshape(-1, 3))[0]

    def tip_one(self, pressures_pa) -> tuple[float, float, float]:
        """One tip (m) for one triple within the design's limits, in plain floats where the
        model has them (the rod's table; a one-row call of the paper model otherwise)."""
        if self.model == "rod":
            return self._table().tip([float(c) for c in pressures_pa])
        return tuple(float(c) for c in self.tips(np.asarray(pressures_pa, float))[0])

    def tips_converged(self, pressures_pa: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Tips (N, 3) and ``PoseResult.converged`` (N,)."""
        return self._tips_converged(np.asarray(pressures_pa, dtype=float).reshape(-1, 3))

    def pose(self, pressures_pa: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        res = self._result(np.asarray(pressures_pa, dtype=float).reshape(3))
        return (np.asarray(res.tip_m, dtype=float).reshape(3),
                np.asarray(res.backbone_m, dtype=float))
