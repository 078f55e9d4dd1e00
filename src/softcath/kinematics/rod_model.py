"""The backbone model ``rod``: the Cosserat rod behind :class:`~.models.BackboneModel`.

Without a wrench it is the exact arc (:func:`~.rod.solve_uniform`) or the
design's fast table (:class:`~.rod_fast.RodTable`); with one, the discretised
rod (:func:`~.rod.solve_rod`).
"""

from __future__ import annotations

import numpy as np

from ..design import EndEffectorDesign
from .inputs import check_pressures, has_tip_load
from .result import PoseResult

__all__ = ["RodModel"]


class RodModel:
    """The Cosserat rod (:mod:`.rod`): exact arc without a wrench, discretised rod with one.

    ``fast=True`` (no wrench) reads the design's cached table
    (:class:`~.rod_fast.RodTable`, within ``max_error_m`` of the exact
    solution); ``fast=False`` solves: the uniform-strain equations without a
    wrench, the discretised rod (``elements``) with one. ``mpam_model``
    overrides the design's MPAM law.
    """

    name = "rod"
    takes_wrench = True

    def __init__(self, mpam_model: str | None = None, elements: int | None = None,
                 nodes: int | None = None) -> None:
        self.mpam_model = mpam_model
        self.elements = elements
        self.nodes = nodes

    def table(self, design: EndEffectorDesign):
        from .rod_fast import rod_table

        return rod_table(design, self.mpam_model)

    def pose(self, design, pressures_pa, *, tip_force_n=None, tip_moment_nm=None,
             fast: bool = True, polylines: bool = True) -> PoseResult:
        from . import rod

        if has_tip_load(tip_force_n, tip_moment_nm):
            kw = {} if self.elements is None else {"elements": self.elements}
            return rod.solve_rod(design, pressures_pa, tip_force_n=tip_force_n,
                                 tip_moment_nm=tip_moment_nm, mpam_model=self.mpam_model,
                                 **kw)
        if fast:
            return self.table(design).pose(pressures_pa, polylines=polylines)
        p = np.asarray(pressures_pa, dtype=float)
        state = rod.solve_uniform(design, p, mpam_model=self.mpam_model)
        return rod.uniform_result(design, state, nodes=self.nodes, polylines=polylines,
                                  single=p.ndim == 1)

    def tips(self, design, pressures_pa):
        p = np.asarray(pressures_pa, dtype=float).reshape(-1, 3)
        check_pressures(design, p)
        return self.table(design).tips(p), np.ones(p.shape[0], dtype=bool)
