"""Forward kinematics: pressures in R, G, B -> 3-D pose of backbone and muscles (section 4).

:func:`solve_pose` is the entry point. For each pressurised muscle it finds
the muscle-beam equilibrium (:mod:`~softcath.kinematics.equilibrium`, Table 1)
and the planar profile of eq. (10) (:mod:`~softcath.kinematics.segments`),
places it in 3-D in the plane of that muscle (angles R 307.5, G 219, B 75 deg
from +x, section 4), and combines the muscles:

* **one muscle** — its own profile: the tip bends toward the muscle, in the
  plane through the axis and the muscle;
* **two or three muscles, ``combine="moment"``** (the default) — the muscles'
  moments add as vectors (eq. (14); each force from the muscle's own
  equilibrium, step 1). The resultant gives the plane of bending (the
  hypothetical actuator's direction, eq. (15)) and an equivalent actuator
  force ``|M| / a``; the backbone takes the eq. (10) profile that the
  cantilever relation ``F* = 3 EI delta_e / (L^2 a)`` (step 4) ties to that
  force, embedded in that plane. The backbone keeps its length (section 4:
  "assumed to be of constant length"), the pose does not depend on the order
  of the muscles, is continuous as any pressure goes to zero and equals the
  single-muscle pose for one muscle;
* **two muscles, ``combine="paper"``** — steps 1-7 of section 4 (eq. (14)-(17)):
  the bending plane from eq. (15), the second muscle's node displacements
  rotated by the first muscle's tangent rotation (eq. (16)-(17), Rodrigues),
  and each node put where the line from the first muscle's node along the
  rotated displacement meets that plane. The paper applies the muscles in an
  order ("d_1 followed by d_2") and the result depends on it; softcath
  averages the two orders with weights ``F_i / (F_i + F_j)``. This
  construction does not keep the backbone's length (54.1 mm instead of 45 mm
  at G = B = 827 kPa; docs/kinematics.md). For three muscles (not covered by
  the paper) the resultant is reproduced by the two muscles that bound its
  sector with equivalent forces ``G_i, G_j >= 0``.

Every function takes one pressure triple (shape ``(3,)``) or a batch
``(N, 3)``; a batch is evaluated in chunks so that memory stays bounded.

The parts, one job each: :mod:`.result` (:class:`PoseResult`),
:mod:`.placement` (3-D placement of planar profiles and muscles),
:mod:`.combine_moment` and :mod:`.combine_paper` (the two combinations),
:mod:`.batch` (rows in numpy, chunking) and :mod:`.scalar` (one triple in
plain floats). This module is the paper scheme's entry point; the backbone
model protocol that puts it beside the Cosserat rod is :mod:`.models`.
"""

from __future__ import annotations

import numpy as np

from ..design import EndEffectorDesign
from ..errors import InputError, check_choice
from . import equilibrium as eq
from . import segments as seg
from .batch import solve_batch
from .combine_moment import deflection_limit
from .inputs import PaperSettings, check_pressures
from .placement import resultant_direction, straight_pose
from .result import COMBINE_METHODS, DEFAULT_COMBINE, PoseResult
from .scalar import SCALAR_ROWS, solve_scalar, stack_scalars

__all__ = ["PoseResult", "solve_pose", "POSE_METHODS", "COMBINE_METHODS", "DEFAULT_COMBINE",
           "SCALAR_ROWS", "straight_pose", "resultant_direction", "deflection_limit"]

#: Methods of :func:`solve_pose` (the segment solver used inside).
POSE_METHODS = seg.SEGMENT_METHODS


def solve_pose(design: EndEffectorDesign, pressures_pa, method: str = "fast", *,
               segments: int | None = None, contraction: eq.ContractionFn | None = None,
               polylines: bool = True, muscles: bool = True, chunk_size: int = 32768,
               tolerance: float = eq.DEFAULT_TOLERANCE,
               max_iterations: int = eq.DEFAULT_MAX_ITERATIONS,
               accelerate: bool = True, combine: str = DEFAULT_COMBINE,
               table: bool = True) -> PoseResult:
    """Pose of the end-effector for pressures in R, G, B (Pa), section 4.

    ``pressures_pa``: shape (3,) or (N, 3), each in [0, design.max_pressure]
    (above it is refused: nothing unsafe is modelled as if it were allowed).
    ``method``: ``"fast"`` (closed-form eq. (10)), ``"optimization"`` (SLSQP on
    eq. (10), the paper's), ``"four-bar"`` (eq. (11)-(13) as printed).
    ``segments`` overrides ``design.segments``. ``contraction`` is the MPAM
    model ``(pressure_pa, force_n) -> contraction_m`` (default: the improved
    model of :mod:`softcath.mpam`). ``muscles=False`` leaves the muscle
    polylines out of a batch (``muscles`` is then None; most of a full pose's
    memory traffic is the three muscles). ``polylines=False`` keeps only tip,
    tangent and deflection (for very large batches; ``backbone`` and
    ``muscles`` are then None). ``accelerate=False`` runs the paper's plain
    fixed-point iteration instead of the bracketed secant steps after the
    first two (:func:`~softcath.kinematics.equilibrium.solve_equilibrium`).
    ``combine`` (two or three muscles): ``"moment"`` (default) bends the
    inextensible backbone by the resultant moment of eq. (14) in the plane of
    eq. (15); ``"paper"`` is section 4's steps 1-7 (eq. (16)-(17)), which do not
    keep the backbone's length (module docstring, docs/kinematics.md).
    ``table``: the fast method reads eq. (10)'s ``delta_e`` from the geometry's
    cached table (built once, ~15 ms) inside the iterations; ``False`` uses the
    closed form throughout (a one-off design, e.g. one row of a design sweep).
    """
    check_choice("method", method, POSE_METHODS)
    check_choice("combine", combine, COMBINE_METHODS)
    if segments is not None:
        if isinstance(segments, bool) or not isinstance(segments, (int, np.integer)) \
                or segments < 1:
            raise InputError(f"segments must be a whole number >= 1, got {segments!r}")
        if segments != design.segments:
            design = design.replace(segments=int(segments))
    p = check_pressures(design, pressures_pa)
    if contraction is None:
        contraction = eq.default_contraction(design, method)
    opts = PaperSettings(method=method, contraction=contraction, tolerance=tolerance,
                         max_iterations=max_iterations, accelerate=accelerate,
                         combine=combine, table=table)
    if p.ndim == 1:
        return solve_scalar(design, p, opts)
    if 0 < p.shape[0] <= SCALAR_ROWS:
        return stack_scalars(design, p, opts, polylines, muscles)
    return solve_batch(design, p, opts, polylines=polylines, muscles=muscles,
                       chunk_size=chunk_size)

