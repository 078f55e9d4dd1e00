"""Backbone models behind one small interface, found by name in a registry.

A backbone model turns pressures (and, where it can, an external tip wrench)
into a :class:`~softcath.kinematics.result.PoseResult`. Everything downstream
(workspace, inverse kinematics, the control loop, sweeps, the command line)
asks for a model by name and uses only :class:`BackboneModel`, so a third
model is one new module: a class with this interface, and one
:func:`register_backbone_model` call (below for a built-in one, or in your own
code before it is named).

============  ==================================================================
``rod``       Cosserat rod of the inner spring with the three MPAMs as guided,
              length-dependent tendons (:mod:`.rod_model`; :mod:`.rod`,
              fast path :mod:`.rod_fast`)
``paper``     the paper's section 4 scheme: eq. (10) segments, the muscle-beam
              iteration of Table 1, eq. (14)-(17) for two muscles
              (:mod:`.paper_model`; :mod:`.pose`)
============  ==================================================================

:func:`forward_pose` is the entry point for one call; :func:`get_backbone_model`
returns the model object (which caches per-design work such as the rod's
table).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Protocol, runtime_checkable

import numpy as np

from ..design import EndEffectorDesign
from ..errors import check_choice
from ..registry import NamesView, Registry
from .result import PoseResult

__all__ = ["BackboneModel", "BACKBONE_MODELS", "DEFAULT_BACKBONE", "register_backbone_model",
           "backbone_model_names", "get_backbone_model", "forward_pose"]


@runtime_checkable
class BackboneModel(Protocol):
    """What every backbone model provides (SI; pressures in order R, G, B)."""

    #: the model's name (the one it is registered under)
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


_REGISTRY = Registry("backbone model", "package.module:Factory")


def register_backbone_model(name: str, factory: Callable[..., BackboneModel] | str, *,
                            replace: bool = False) -> None:
    """Make ``get_backbone_model(name)`` (and ``--model NAME``) give this model.

    ``factory(**options)`` returns a :class:`BackboneModel` whose ``name`` is
    ``name`` (checked when it is made); the string ``"package.module:Factory"``
    is imported only when the model is first asked for. Registering a taken
    name is refused unless ``replace``.
    """
    _REGISTRY.register(name, factory, replace=replace)


def backbone_model_names() -> tuple[str, ...]:
    """The registered backbone models, in the order they were registered."""
    return tuple(_REGISTRY.names())


register_backbone_model("rod", "softcath.kinematics.rod_model:RodModel")
register_backbone_model("paper", "softcath.kinematics.paper_model:PaperModel")

#: Names of the backbone models (a live view: models registered later are in it too).
BACKBONE_MODELS: Sequence[str] = NamesView(backbone_model_names)

#: The model used when none is named; docs/kinematics.md says why.
DEFAULT_BACKBONE = "rod"


def get_backbone_model(name: str = DEFAULT_BACKBONE, **options) -> BackboneModel:
    """The backbone model ``name`` with its options (see each model's class)."""
    check_choice("model", name, backbone_model_names())
    model = _REGISTRY.factory(name)(**options)
    if not isinstance(model, BackboneModel):
        raise TypeError(f"backbone model {name!r} does not satisfy "
                        "softcath.kinematics.BackboneModel (name, takes_wrench, pose, tips)")
    if model.name != name:
        raise TypeError(f"backbone model registered as {name!r} calls itself {model.name!r}")
    return model


def forward_pose(design: EndEffectorDesign, pressures_pa, *, model: str = DEFAULT_BACKBONE,
                 tip_force_n=None, tip_moment_nm=None, fast: bool = True,
                 polylines: bool = True, **options) -> PoseResult:
    """One call: the pose of ``model`` for pressures (Pa) and an optional tip wrench.

    ``tip_force_n`` (N) and ``tip_moment_nm`` (N m), each (3,) in the base
    frame, act on the catheter tip (rod model only). ``options`` go to the
    model (:class:`~.rod_model.RodModel`, :class:`~.paper_model.PaperModel`).
    """
    return get_backbone_model(model, **options).pose(
        design, pressures_pa, tip_force_n=tip_force_n, tip_moment_nm=tip_moment_nm,
        fast=fast, polylines=polylines)
