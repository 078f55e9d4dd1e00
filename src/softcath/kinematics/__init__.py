"""Forward kinematics of the MPAM end-effector (paper, section 4): pressures in, pose out.

The public interface (other parts build on these names):

* :func:`forward_pose` — pressures (and a tip wrench) -> :class:`PoseResult` for a
  named backbone model, ``"rod"`` (Cosserat rod with guided tendons,
  :mod:`.rod`) or ``"paper"`` (the paper's scheme); :func:`get_backbone_model`
  gives the model object behind the :class:`BackboneModel` interface
  (:mod:`.models`);
* :func:`blocked_tip_force` — the rod's blocked lateral tip force and tip stiffness;
* :func:`solve_pose` — pressures (Pa) of R, G, B, shape (3,) or (N, 3) ->
  :class:`PoseResult` (tip, tangent, backbone, muscles, deflection,
  bending plane, per-muscle equilibrium iterations);
* :func:`workspace` -> :class:`WorkspaceResult` (the hexagon of Fig. 21);
* :func:`single_muscle_curve` — one muscle's tip against pressure (Fig. 20).

The parts: :mod:`.segments` (eq. (8)-(13), the segment solver),
:mod:`.equilibrium` (the muscle-beam iteration, Table 1), :mod:`.pose` (the
paper scheme's entry point) with :mod:`.result`, :mod:`.placement`,
:mod:`.combine_moment`, :mod:`.combine_paper`, :mod:`.batch` and
:mod:`.scalar` (two and three muscles, eq. (14)-(17), 3-D placement), and
:mod:`.workspace`.
docs/kinematics.md explains the model and its choices.
"""

from .contact import TipForce, blocked_tip_force, tip_stiffness
from .equilibrium import (
    EquilibriumStep,
    MuscleEquilibrium,
    beam_gain,
    default_contraction,
    solve_equilibrium,
    solve_equilibrium_batch,
)
from .models import (
    BACKBONE_MODELS,
    DEFAULT_BACKBONE,
    BackboneModel,
    backbone_model_names,
    forward_pose,
    get_backbone_model,
    register_backbone_model,
)
from .paper_model import PaperModel
from .pose import (
    COMBINE_METHODS,
    DEFAULT_COMBINE,
    POSE_METHODS,
    PoseResult,
    deflection_limit,
    resultant_direction,
    solve_pose,
    straight_pose,
)
from .rod import solve_rod, solve_uniform
from .rod_model import RodModel
from .segments import (
    SEGMENT_METHODS,
    PlanarProfile,
    constant_curvature_profile,
    fourbar_angles,
    planar_profile,
)
from .workspace import (
    SingleMuscleCurve,
    WorkspaceResult,
    model_workspace,
    single_muscle_curve,
    workspace,
)

__all__ = [
    "forward_pose",
    "get_backbone_model",
    "register_backbone_model",
    "backbone_model_names",
    "BackboneModel",
    "BACKBONE_MODELS",
    "DEFAULT_BACKBONE",
    "PaperModel",
    "RodModel",
    "solve_rod",
    "solve_uniform",
    "blocked_tip_force",
    "tip_stiffness",
    "TipForce",
    "model_workspace",
    "solve_pose",
    "PoseResult",
    "POSE_METHODS",
    "COMBINE_METHODS",
    "DEFAULT_COMBINE",
    "deflection_limit",
    "straight_pose",
    "resultant_direction",
    "workspace",
    "WorkspaceResult",
    "single_muscle_curve",
    "SingleMuscleCurve",
    "solve_equilibrium",
    "solve_equilibrium_batch",
    "MuscleEquilibrium",
    "EquilibriumStep",
    "beam_gain",
    "default_contraction",
    "planar_profile",
    "PlanarProfile",
    "SEGMENT_METHODS",
    "constant_curvature_profile",
    "fourbar_angles",
]
