"""One pressure triple on the scalar path: plain floats where numpy's call overhead dominates.

The control loop and the inverse kinematics call the forward kinematics
one pose at a time; numpy's per-call overhead (about a microsecond an
operation) would dominate there, so the common cases (one muscle, the
resultant-moment combination with the closed-form segment solver) are
written in plain :mod:`math` and a few whole-array products. A small batch
(:data:`SCALAR_ROWS` rows or fewer) goes through here row by row
(:func:`stack_scalars`). Tests hold this path and :mod:`.batch` together.
"""

from __future__ import annotations

import math

import numpy as np

from ..design import EndEffectorDesign
from . import equilibrium as eq
from . import segments as seg
from .batch import assemble
from .combine_moment import deflection_limit, invert_force_scalar, moment_lengths
from .inputs import PaperSettings
from .placement import planar_profiles, resultant_direction, resultant_muscles, single_constants
from .result import PoseResult

__all__ = ["SCALAR_ROWS", "solve_scalar", "stack_scalars"]

#: Batches of at most this many rows are solved row by row on the scalar path:
#: the batch path pays a fixed ~3-4 ms of numpy call overhead however few rows
#: it gets, the scalar path ~0.05-0.15 ms a pose (docs/performance.md).
SCALAR_ROWS = 16


def stack_scalars(design: EndEffectorDesign, p: np.ndarray, opts: PaperSettings,
                  polylines: bool = True, muscles: bool = True) -> PoseResult:
    """A small batch (R, 3) as scalar solves, stacked into the batch layout."""
    rows = [solve_scalar(design, row, opts) for row in p]

    def stack(name, dtype=float):
        if getattr(rows[0], name) is None:
            return None
        return np.array([np.asarray(getattr(r, name), dtype=dtype) for r in rows])

    return PoseResult(
        pressures_pa=p, tip_m=stack("tip_m"), tangent=stack("tangent"),
        deflection_m=stack("deflection_m"), backbone_m=stack("backbone_m") if polylines else None,
        muscles_m=stack("muscles_m") if polylines and muscles else None,
        converged=stack("converged", bool), bending_plane=stack("bending_plane"),
        forces_n=stack("forces_n"), contractions_m=stack("contractions_m"), method=opts.method,
        segments=design.segments, combine=opts.combine,
        equivalent_force_n=stack("equivalent_force_n"), at_limit=stack("at_limit", bool))


def solve_scalar(design: EndEffectorDesign, p: np.ndarray, opts: PaperSettings) -> PoseResult:
    """One pressure triple: the per-muscle iterations are kept; a single muscle in plain math."""
    n, l0, a = design.segments, design.backbone_length, design.muscle_offset
    method, combine, table = opts.method, opts.combine, opts.table
    equilibria: list = [None, None, None]
    forces_l = [0.0, 0.0, 0.0]
    contr_l = [0.0, 0.0, 0.0]
    u_l = [1.0, 1.0, 1.0]
    conv = True
    for k, pk in enumerate(p.tolist()):
        if pk > 0:
            e = eq.solve_equilibrium(design, pk, opts.contraction, method=method,
                                     tolerance=opts.tolerance,
                                     max_iterations=opts.max_iterations,
                                     accelerate=opts.accelerate, table=table)
            equilibria[k] = e
            forces_l[k] = e.force_n
            contr_l[k] = e.contraction_m
            u_l[k] = e.muscle_length_m / l0
            conv = conv and e.converged
    forces, contr, u = np.array(forces_l), np.array(contr_l), np.array(u_l)
    active = [k for k in range(3) if forces_l[k] > 0]
    at_limit = False
    if len(active) == 1 and method == "fast":
        # The hot path (one muscle): plain floats for the segments, then a few
        # whole-array operations with per-design constants.
        k = active[0]
        b, m, _ = seg.profile_math(n, l0, a, u_l[k] * l0)
        emb, mix, sin_perp = single_constants(design.muscle_angles, a, k)
        bm3 = np.array(b + m).reshape(2, n + 1, 2) @ emb  # backbone, active muscle
        back = bm3[0]
        # single_muscles as one product: muscle j = (1 - c_j) backbone + c_j active + s_j.
        musc = (mix @ bm3.reshape(2, -1)).reshape(3, n + 1, 3) + sin_perp[:, None, :]
        plane = emb[0, :2]
        r1, z1, r0, z0 = b[-2], b[-1], b[-4], b[-3]
        tr, tz = r1 - r0, z1 - z0
        tn = math.hypot(tr, tz)
        cx, sy = emb[0, 0], emb[0, 1]
        return PoseResult(
            pressures_pa=p, tip_m=back[-1],
            tangent=np.array([tr * cx / tn, tr * sy / tn, tz / tn]),
            deflection_m=np.float64(math.hypot(r1, z1 - l0)), backbone_m=back, muscles_m=musc,
            converged=np.bool_(conv), bending_plane=plane, forces_n=forces, contractions_m=contr,
            method=method, segments=n, equilibria=tuple(equilibria), combine=combine,
            equivalent_force_n=np.float64(forces_l[k]), at_limit=np.bool_(False))
    if len(active) >= 2 and combine == "moment":
        # The equivalent actuator needs no per-muscle profile: one inversion, one profile.
        ang = design.muscle_angles
        mx = sum(forces_l[k] * math.cos(ang[k]) for k in active)
        my = sum(forces_l[k] * math.sin(ang[k]) for k in active)
        feq = math.hypot(mx, my)
        if method == "fast":
            # moment_lengths in plain floats (the control loop and the IK call this).
            erx, ery = (mx / feq, my / feq) if feq > 0.0 else (math.cos(ang[0]),
                                                               math.sin(ang[0]))
            elong = sum(forces_l[k] * (1.0 - u_l[k]) for k in active) < 0.0
            u_c, d_c, u_e, d_e = deflection_limit(design, method)
            at_limit = feq > eq.beam_gain(design) * (d_e if elong else d_c)
            ueq = invert_force_scalar(design, method, feq, u_e if elong else u_c, table) \
                if feq > 0.0 else 1.0
            b, m, _ = seg.profile_math(n, l0, a, ueq * l0)
            bm3 = np.array(b + m).reshape(2, n + 1, 2) @ np.array(
                [[erx, ery, 0.0], [0.0, 0.0, 1.0]])
            back = bm3[0]
            # resultant_muscles as one product, like the single-muscle path.
            cos = [erx * math.cos(t) + ery * math.sin(t) for t in ang]
            sin = [a * (erx * math.sin(t) - ery * math.cos(t)) for t in ang]
            mix = np.array([[1.0 - cj, cj] for cj in cos])
            off = np.array([[-ery * sj, erx * sj, 0.0] for sj in sin])
            musc = (mix @ bm3.reshape(2, -1)).reshape(3, n + 1, 3) + off[:, None, :]
        else:
            ueq, er, lim = moment_lengths(design, method, forces[None], u[None],
                                          np.array([[mx, my]]), np.array([feq]), table)
            at_limit = bool(lim[0])
            pb, pm = planar_profiles(design, method, ueq)
            bm3 = np.stack([pb[0], pm[0]]) @ np.array([[er[0, 0], er[0, 1], 0.0],
                                                       [0.0, 0.0, 1.0]])
            back = bm3[0]
            musc = resultant_muscles(bm3[:1], bm3[1:], er, design)[0]
        plane = resultant_direction(design, forces)
        conv = conv and not at_limit
    else:
        back2: list = [None, None, None]
        musc2: list = [None, None, None]
        for k in active:
            b2, m2 = planar_profiles(design, method, np.array([u[k]]))
            back2[k], musc2[k] = b2, m2
        bb, mm, pl, fq, lim = assemble(design, method, forces[None], u[None], back2, musc2,
                                       combine=combine, table=table)
        back, musc, plane, feq = bb[0], mm[0], pl[0], float(fq[0])
        at_limit = bool(lim[0])
        conv = conv and not at_limit
    tip = back[-1]
    tan = back[-1] - back[-2]
    tan = tan / math.sqrt(float(tan @ tan))
    dz = tip - np.array([0.0, 0.0, l0])
    return PoseResult(
        pressures_pa=p, tip_m=tip, tangent=tan, deflection_m=np.float64(math.sqrt(float(dz @ dz))),
        backbone_m=back, muscles_m=musc, converged=np.bool_(conv),
        bending_plane=np.asarray(plane, dtype=float), forces_n=forces, contractions_m=contr,
        method=method, segments=n, equilibria=tuple(equilibria), combine=combine,
        equivalent_force_n=np.float64(feq), at_limit=np.bool_(at_limit))
