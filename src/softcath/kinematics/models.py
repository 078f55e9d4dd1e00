"""Backbone models behind one small interface: the paper's scheme and the Cosserat rod.

A backbone model turns pressures (and, where it can, an external tip wrench)
into a :class:`~softcath.kinematics.result.PoseResult`. Everything downstream
(workspace, inverse kinematics, the control loop, the command line) asks for
a model by name and uses only :class:`BackboneModel`, so a third model is one
new module and one line in :data:`_FACTORIES`.

============  ==================================================================
``rod``       Cosserat rod of the inner spring with the three MPAMs as guided,
              length-dependent tendons (:mod:`.rod`, fast path :mod:`.rod_fast`)
``paper``     the paper's section 4 scheme: eq. (10) segments, the muscle-beam
              iteration of Table 1, eq. (14)-(17) for two muscles (:mod:`.pose`)
============  ==================================================================

:func:`forward_pose` is the entry point for one call; :func:`get_backbone_model`
returns the model object (which caches per-design work such as the rod's
table).
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from ..design import EndEffectorDesign
from ..errors import InputError, check_choice
from .result import PoseResult

__all__ = ["BackboneModel", "PaperModel", "RodModel", "BACKBONE_MODELS", "DEFAULT_BACKBONE",
           "get_backbone_model", "forward_pose"]


@runtime_checkable
class BackboneModel(Protocol):
    """What every backbone model provides (SI; pressures in order R, G, B)."""

    #: the model's name (one of :data:`BACKBONE_MODELS`)
    name: str
    #: whether :meth:`pose` accepts an external tip wrench
    takes_wrench: bool

    def pose(self, design: EndEffectorDesign, pressures_pa, *, tip_force_n=None,
             tip_moment_nm=None, fast: bool = True, polylines: bool = True) -> PoseResult:
        """The pose for a pressure triple (3,) or rows (N, 3); ``fast`` may use a table."""
        ...

    def tips(self, design: EndEffectorDesign, pressures_pa) -> tuple[np.ndarray, np.ndarray]:
        """Tips (N, 3) m and converged flags (N,) for rows of pressures (the fast path)."""
        ...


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

        if _has_load(tip_force_n) or _has_load(tip_moment_nm):
            raise InputError("the paper model takes no tip force; use --model rod")
        opts = dict(self.options)
        if not polylines:
            opts["polylines"] = False
        return solve_pose(design, pressures_pa, **opts)

    def tips(self, design, pressures_pa):
        from .pose import solve_pose

        res = solve_pose(design, np.asarray(pressures_pa, dtype=float).reshape(-1, 3),
                         polylines=False, **self.options)
        return (np.asarray(res.tip, dtype=float).reshape(-1, 3),
                np.asarray(res.converged, bool).reshape(-1))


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

        if _has_load(tip_force_n) or _has_load(tip_moment_nm):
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
        from .inputs import check_pressures

        check_pressures(design, p)
        return self.table(design).tips(p), np.ones(p.shape[0], dtype=bool)


def _has_load(v) -> bool:
    return v is not None and bool(np.any(np.asarray(v, dtype=float) != 0.0))


_FACTORIES = {"rod": RodModel, "paper": PaperModel}

#: Names of the backbone models, in the order the command line lists them.
BACKBONE_MODELS: tuple[str, ...] = tuple(_FACTORIES)

#: The model used when none is named; docs/kinematics.md says why.
DEFAULT_BACKBONE = "paper"


def get_backbone_model(name: str = DEFAULT_BACKBONE, **options) -> BackboneModel:
    """The backbone model ``name`` with its options (see each model's class)."""
    check_choice("model", name, BACKBONE_MODELS)
    return _FACTORIES[name](**options)


def forward_pose(design: EndEffectorDesign, pressures_pa, *, model: str = DEFAULT_BACKBONE,
                 tip_force_n=None, tip_moment_nm=None, fast: bool = True,
                 polylines: bool = True, **options) -> PoseResult:
    """One call: the pose of ``model`` for pressures (Pa) and an optional tip wrench.

    ``tip_force_n`` (N) and ``tip_moment_nm`` (N m), each (3,) in the base
    frame, act on the catheter tip (rod model only). ``options`` go to the
    model (:class:`RodModel`, :class:`PaperModel`).
    """
    return get_backbone_model(model, **options).pose(
        design, pressures_pa, tip_force_n=tip_force_n, tip_moment_nm=tip_moment_nm,
        fast=fast, polylines=polylines)
