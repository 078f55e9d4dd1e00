"""Rows of pressure triples at once: equilibria, profiles and their combination, in numpy.

:func:`solve_rows` solves every pressurised muscle's equilibrium and planar
profile for R rows, :func:`assemble` places and combines them (one muscle:
its own profile; two or three: :mod:`.combine_moment` or
:mod:`.combine_paper`), :func:`solve_chunk` does both for one chunk of a
large batch and :func:`solve_batch` splits a batch into chunks so that
memory stays bounded.
"""

from __future__ import annotations

import numpy as np

from ..design import EndEffectorDesign
from . import equilibrium as eq
from .combine_moment import moment_lengths
from .combine_paper import paper_pairs
from .inputs import PaperSettings
from .placement import (
    embed,
    frame_muscles,
    node_heights,
    planar_profiles,
    resultant_direction,
    resultant_muscles,
    single_muscles,
    straight_pose,
    unit_dirs,
)
from .result import DEFAULT_COMBINE, PoseResult

__all__ = ["solve_rows", "assemble", "solve_chunk", "solve_batch"]


def assemble(design: EndEffectorDesign, method: str, forces: np.ndarray, u: np.ndarray,
              back2: list, musc2: list, last: int | None = None,
              out_back: np.ndarray | None = None, out_musc: np.ndarray | None = None,
              muscles: bool = True, combine: str = DEFAULT_COMBINE, table: bool = True):
    """Poses of R rows: backbone (R, n+1, 3), muscles (R, 3, n+1, 3), bending plane (R, 2),
    equivalent force (R,) and the rows at the geometric limit (R,).

    ``forces`` and ``u`` are (R, 3); ``back2[k]``/``musc2[k]`` the planar
    profiles of muscle k (R, n+1, 2), or None where that muscle is idle in all
    rows. With ``last=k`` the profiles hold only the last k nodes, only those
    nodes are composed (each node is composed on its own, steps 6-7, or is a
    node of one planar profile) and the muscles are not built (None).
    ``out_back``/``out_musc`` receive the result when given (so that a chunked
    batch writes straight into its output). ``combine``: see
    :data:`~.result.COMBINE_METHODS`; ``table``: see :class:`~.inputs.PaperSettings`.
    """
    rows = forces.shape[0]
    dirs = unit_dirs(design)
    z = node_heights(design, last)
    nk = z.shape[0]
    back = np.empty((rows, nk, 3)) if out_back is None else out_back
    active = forces > 0
    count = active.sum(axis=1)
    idle = count == 0
    back[idle] = z
    plane = resultant_direction(design, forces)
    keep_muscles = last is None and muscles
    if keep_muscles:
        musc_all = np.empty((rows, 3, nk, 3)) if out_musc is None else out_musc
        musc_all[idle] = straight_pose(design)[1]
    # One muscle: its own profile.
    for k in range(3):
        sel = np.flatnonzero((count == 1) & active[:, k])
        if sel.size == 0:
            continue
        if sel.size == rows:  # every row is this muscle's: no gathers, write in place
            embed(back2[k], dirs[k], out=back)
            if keep_muscles:
                single_muscles(back, embed(musc2[k], dirs[k]), k, design, out=musc_all)
            continue
        b3 = embed(back2[k][sel], dirs[k])
        back[sel] = b3
        if keep_muscles:
            musc_all[sel] = single_muscles(b3, embed(musc2[k][sel], dirs[k]), k, design)
    multi = np.flatnonzero(count >= 2)
    m_all = forces @ dirs                           # eq. (14) divided by a
    feq_all = np.hypot(m_all[:, 0], m_all[:, 1])
    at_limit = np.zeros(rows, dtype=bool)
    if multi.size and combine == "moment":
        ueq, er, lim = moment_lengths(design, method, forces[multi], u[multi], m_all[multi],
                                      feq_all[multi], table)
        at_limit[multi] = lim
        pb, pm = planar_profiles(design, method, ueq, last)
        b3 = embed(pb, er)
        back[multi] = b3
        if keep_muscles:
            musc_all[multi] = resultant_muscles(b3, embed(pm, er), er, design)
    elif multi.size:
        comp = paper_pairs(design, method, forces, u, back2, multi, z, last, table)
        back[multi] = comp
        if keep_muscles:
            musc_all[multi] = frame_muscles(comp, design)
    return back, (musc_all if keep_muscles else None), plane, feq_all, at_limit


def solve_rows(design: EndEffectorDesign, p: np.ndarray, opts: PaperSettings,
               last: int | None = None):
    """Equilibria and planar profiles of every muscle for rows of pressures (R, 3).

    Returns forces, contractions, length ratios ``u = l_a / l0`` and the
    converged flags (each (R, 3) or (R,)), and per muscle its planar backbone
    and muscle profiles (R, k, 2) or None where it is idle in every row.
    """
    method = opts.method
    rows = p.shape[0]
    forces = np.zeros((rows, 3))
    contr = np.zeros((rows, 3))
    u = np.ones((rows, 3))
    conv = np.ones(rows, dtype=bool)
    back2: list = [None, None, None]
    musc2: list = [None, None, None]
    n = design.segments
    for k in range(3):
        sel = np.flatnonzero(p[:, k] > 0)
        if sel.size == 0:
            continue
        res = eq.solve_equilibrium_batch(design, p[sel, k], opts.contraction, method=method,
                                         tolerance=opts.tolerance,
                                         max_iterations=opts.max_iterations,
                                         accelerate=opts.accelerate, table=opts.table)
        forces[sel, k] = res.force_n
        contr[sel, k] = res.contraction_m
        u[sel, k] = res.muscle_length_m / design.backbone_length
        conv[sel] &= res.converged
        b, m = planar_profiles(design, method, u[sel, k], last)
        if sel.size == rows:
            back2[k], musc2[k] = b, m
            continue
        # Rows where this muscle is idle keep the straight profile.
        bk = np.zeros((rows, n + 1, 2))
        bk[:, :, 1] = np.linspace(0.0, design.backbone_length, n + 1)
        if last is not None:
            bk = bk[:, -last:].copy()
        mk = bk.copy()
        mk[:, :, 0] = design.muscle_offset
        bk[sel], mk[sel] = b, m
        back2[k], musc2[k] = bk, mk
    return forces, contr, u, conv, back2, musc2


def solve_chunk(design: EndEffectorDesign, p: np.ndarray, opts: PaperSettings,
                polylines: bool, muscles: bool = True, out_back: np.ndarray | None = None,
                out_musc: np.ndarray | None = None) -> dict:
    """One chunk of rows: the fields of a batch :class:`PoseResult` as a dict."""
    last = None if polylines else 3  # the tip and its tangent need the last nodes only
    forces, contr, u, conv, back2, musc2 = solve_rows(design, p, opts, last)
    back, musc, plane, feq, lim = assemble(design, opts.method, forces, u, back2, musc2, last,
                                           out_back, out_musc, muscles=muscles,
                                           combine=opts.combine, table=opts.table)
    tip = back[:, -1]
    tan = back[:, -1] - back[:, -2]
    tan = tan / np.linalg.norm(tan, axis=-1, keepdims=True)
    defl = np.linalg.norm(tip - np.array([0.0, 0.0, design.backbone_length]), axis=-1)
    return {"tip_m": tip, "tangent": tan, "deflection_m": defl,
            "backbone_m": back if polylines else None,
            "muscles_m": musc if polylines and muscles else None,
            "converged": conv & ~lim, "bending_plane": plane, "forces_n": forces,
            "contractions_m": contr, "equivalent_force_n": feq, "at_limit": lim}


def solve_batch(design: EndEffectorDesign, p: np.ndarray, opts: PaperSettings, *,
                polylines: bool = True, muscles: bool = True,
                chunk_size: int = 32768) -> PoseResult:
    """A batch (N, 3) of checked pressures in chunks of ``chunk_size`` rows."""
    size = max(1, int(chunk_size))
    n_rows, nn = p.shape[0], design.segments + 1
    # The polylines are the bulk of the output: chunks write straight into them.
    big_back = np.empty((n_rows, nn, 3)) if polylines else None
    big_musc = np.empty((n_rows, 3, nn, 3)) if polylines and muscles else None
    chunks = [solve_chunk(design, p[start:start + size], opts, polylines, muscles,
                          None if big_back is None else big_back[start:start + size],
                          None if big_musc is None else big_musc[start:start + size])
              for start in range(0, n_rows, size)]
    if not chunks:  # N = 0
        n = design.segments
        empty = np.zeros((0, 3))
        return PoseResult(
            pressures_pa=p, tip_m=empty, tangent=empty, deflection_m=np.zeros(0),
            backbone_m=np.zeros((0, n + 1, 3)) if polylines else None,
            muscles_m=np.zeros((0, 3, n + 1, 3)) if polylines and muscles else None,
            converged=np.zeros(0, dtype=bool), bending_plane=np.zeros((0, 2)), forces_n=empty,
            contractions_m=empty, method=opts.method, segments=n, combine=opts.combine,
            equivalent_force_n=np.zeros(0), at_limit=np.zeros(0, dtype=bool))
    fields = {k: (np.concatenate([c[k] for c in chunks]) if len(chunks) > 1 else chunks[0][k])
              for k in chunks[0] if k not in ("backbone_m", "muscles_m")}
    return PoseResult(pressures_pa=p, backbone_m=big_back, muscles_m=big_musc, method=opts.method,
                      segments=design.segments, combine=opts.combine, **fields)
