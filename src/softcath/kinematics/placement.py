"""3-D placement: planar profiles turned into the muscle's plane, and the muscles around them.

Section 4: one muscle bends the backbone in the plane through the axis and
that muscle (angles R 307.5, G 219, B 75 deg from +x). The helpers here embed
a planar ``(r, z)`` profile in 3-D, place the three muscles around a backbone
(the outer spring's cross-section turns with the backbone), and give the
direction of eq. (15)'s hypothetical actuator.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from ..design import EndEffectorDesign
from . import segments as seg

__all__ = ["unit_dirs", "embed", "single_muscles", "single_constants", "rotate_min",
           "tangents", "frame_muscles", "planar_profiles", "node_heights",
           "resultant_direction", "straight_pose", "resultant_muscles"]

_K = np.array([0.0, 0.0, 1.0])


def unit_dirs(design: EndEffectorDesign) -> np.ndarray:
    ang = np.asarray(design.muscle_angles)
    return np.stack([np.cos(ang), np.sin(ang)], axis=-1)  # (3, 2)


def embed(profile2: np.ndarray, direction: np.ndarray, out: np.ndarray | None = None
           ) -> np.ndarray:
    """(…, n+1, 2) planar ``(r, z)`` -> (…, n+1, 3) with r along ``direction`` (…, 2)."""
    d = np.asarray(direction)
    if out is None:
        out = np.empty(profile2.shape[:-1] + (3,))
    if d.ndim == 1:
        r = profile2[..., 0]
        np.multiply(r, d[0], out=out[..., 0])
        np.multiply(r, d[1], out=out[..., 1])
        out[..., 2] = profile2[..., 1]
        return out
    d = d[..., None, :]
    out[..., 0] = profile2[..., 0] * d[..., 0]
    out[..., 1] = profile2[..., 0] * d[..., 1]
    out[..., 2] = profile2[..., 1]
    return out


def single_muscles(back3: np.ndarray, musc3: np.ndarray, k: int,
                    design: EndEffectorDesign, out: np.ndarray | None = None) -> np.ndarray:
    """All three muscles for a pose made by muscle ``k`` alone: (…, 3, n+1, 3).

    The active muscle is eq. (10)'s own. The cross-section of the outer spring
    turns in the plane of bending, so a passive muscle at angle difference
    ``dphi`` keeps ``cos(dphi)`` of the active link (rotated with it) and the
    ``sin(dphi)`` part perpendicular to the plane, unchanged.
    """
    _, mix, sin_perp = single_constants(design.muscle_angles, design.muscle_offset, k)
    # muscle j = backbone + cos(phi_j - phi_k) link + sin(phi_j - phi_k) a perp_k
    #          = (1 - c_j) backbone + c_j active + s_j
    shape = back3.shape
    if out is None:
        out = np.empty(shape[:-2] + (3,) + shape[-2:])
    for j in range(3):
        o = out[..., j, :, :]
        if j == k:
            o[...] = musc3
            continue
        np.multiply(back3, mix[j, 0], out=o)
        o += mix[j, 1] * musc3
        o += sin_perp[j]
    return out


@lru_cache(maxsize=64)
def single_constants(angles: tuple, a: float, k: int):
    """(2, 3) embedding of muscle k's plane, and its passive-muscle factors."""
    phi = angles[k]
    emb = np.array([[math.cos(phi), math.sin(phi), 0.0], [0.0, 0.0, 1.0]])
    cos_d, sin_perp = _passive_factors(angles, a)
    mix = np.stack([1.0 - cos_d[k], cos_d[k]], axis=-1)  # (3, 2)
    return emb, mix, sin_perp[k]


@lru_cache(maxsize=64)
def _passive_factors(angles: tuple, a: float):
    ang = np.asarray(angles)
    dphi = ang[None, :] - ang[:, None]           # [k, j] = phi_j - phi_k
    perp = np.stack([-np.sin(ang), np.cos(ang), np.zeros(3)], axis=-1)  # k x e_k
    sin_perp = np.sin(dphi)[:, :, None] * a * perp[:, None, :]          # [k, j, 3]
    return np.cos(dphi), sin_perp


def rotate_min(t: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Rotate ``d`` by the smallest rotation taking k onto unit ``t`` (both (…, 3)).

    This is eq. (16)-(17)'s ``R(q, beta)``: ``beta = arccos(t . k)`` and the
    axis ``q`` normal to k and t, written without trigonometry (Rodrigues with
    ``w = k x t``): ``R d = (k.t) d + w x d + w (w.d) / (1 + k.t)``.
    """
    c = t[..., 2]
    wx, wy = -t[..., 1], t[..., 0]               # w = k x t (its z is zero)
    dx, dy, dz = d[..., 0], d[..., 1], d[..., 2]
    f = (wx * dx + wy * dy) / (1.0 + c)
    out = np.empty(np.broadcast_shapes(t.shape, d.shape))
    out[..., 0] = c * dx + wy * dz + wx * f
    out[..., 1] = c * dy - wx * dz + wy * f
    out[..., 2] = c * dz + wx * dy - wy * dx
    return out


def tangents(nodes: np.ndarray) -> np.ndarray:
    """Unit direction of the segment ending at each node (k at the base), (…, n+1, 3)."""
    seg_ = np.diff(nodes, axis=-2)
    seg_ = seg_ / np.linalg.norm(seg_, axis=-1, keepdims=True)
    base = np.broadcast_to(_K, nodes.shape[:-2] + (1, 3))
    return np.concatenate([base, seg_], axis=-2)


def frame_muscles(backbone: np.ndarray, design: EndEffectorDesign) -> np.ndarray:
    """Muscles at offset a around a backbone, in the cross-section normal to its tangent."""
    t = tangents(backbone)
    u = unit_dirs(design)
    out = []
    for j in range(3):
        off = np.array([u[j, 0], u[j, 1], 0.0]) * design.muscle_offset
        out.append(backbone + rotate_min(t, np.broadcast_to(off, t.shape)))
    return np.stack(out, axis=-3)


def planar_profiles(design: EndEffectorDesign, method: str, u: np.ndarray, last: int | None = None):
    """Planar backbone and muscle nodes for length ratios ``u`` (R,), each (R, n+1, 2).

    ``last=k`` keeps only the last ``k`` nodes.
    """
    n, l0, a = design.segments, design.backbone_length, design.muscle_offset
    if method == "fast":
        back, musc, _ = seg.profile_numpy(n, l0, a, u * l0, last=last)
        return back, musc
    prof = seg.planar_profile(n, l0, a, u * l0, method)
    k = n + 1 if last is None else last
    return prof.backbone[..., -k:, :], prof.muscle[..., -k:, :]


def node_heights(design: EndEffectorDesign, last: int | None) -> np.ndarray:
    """Un-actuated positions of the (last ``last``) backbone nodes, (k, 3)."""
    n = design.segments
    z = np.zeros((n + 1, 3))
    z[:, 2] = np.linspace(0.0, design.backbone_length, n + 1)
    return z if last is None else z[-last:]


def resultant_direction(design: EndEffectorDesign, forces_n) -> np.ndarray:
    """Direction cosines ``(l_r, m_r)`` of the hypothetical actuator, eq. (15).

    ``l_r = sum(l_i F_i) / sum(F_i)``, ``m_r`` likewise, with ``(l_i, m_i)`` the
    direction of muscle ``i`` (its angle from +x). ``forces_n`` is (3,) or
    (N, 3) in order R, G, B; with two muscles this is the paper's eq. (15),
    with three its direct extension (the three moments of eq. (14) added).
    Not normalised, as in the paper; zero forces give (0, 0).
    """
    f = np.asarray(forces_n, dtype=float)
    tot = f.sum(axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(tot > 0, (f @ unit_dirs(design)) / np.where(tot > 0, tot, 1.0), 0.0)


def straight_pose(design: EndEffectorDesign) -> tuple[np.ndarray, np.ndarray]:
    """Backbone (n+1, 3) and muscles (3, n+1, 3) of the un-actuated end-effector."""
    n, l0 = design.segments, design.backbone_length
    back = np.zeros((n + 1, 3))
    back[:, 2] = np.linspace(0.0, l0, n + 1)
    u = unit_dirs(design)
    musc = np.stack([back + np.array([u[j, 0], u[j, 1], 0.0]) * design.muscle_offset
                     for j in range(3)])
    return back, musc


def resultant_muscles(back3: np.ndarray, act3: np.ndarray, er: np.ndarray,
                       design: EndEffectorDesign) -> np.ndarray:
    """The three muscles around a backbone bent by the equivalent actuator (R, 3, n+1, 3).

    ``act3`` is the equivalent actuator's eq. (10) node line (at ``a`` from the
    backbone in the plane of bending, direction ``er`` (R, 2)). As for one
    muscle (:func:`single_muscles`) the cross-section turns in the plane of
    bending: muscle ``j`` keeps ``cos(phi_j - phi_r)`` of the actuator's link
    and ``sin(phi_j - phi_r) a`` across the plane, so it stays at ``a`` from
    the backbone; with ``er`` along one muscle this is that muscle's placement.
    """
    ud = unit_dirs(design)
    cos = er @ ud.T                                          # (R, 3)
    sin = er[:, :1] * ud[:, 1] - er[:, 1:] * ud[:, 0]        # e_r x u_j
    perp = np.stack([-er[:, 1], er[:, 0], np.zeros(er.shape[0])], axis=-1)
    link = act3 - back3
    out = np.empty(back3.shape[:1] + (3,) + back3.shape[1:])
    for j in range(3):
        out[:, j] = (back3 + cos[:, j, None, None] * link
                     + (sin[:, j] * design.muscle_offset)[:, None, None] * perp[:, None, :])
    return out
