"""Polyline geometry shared by the vision pipeline: arc length, resampling, distances.

Everything here works in any unit and any dimension (2-D image tracks in pixels,
3-D backbones in metres). :func:`polyline_distance` is the vectorized
point-to-curve distance used to score a reconstruction against ground truth or
against the model (the paper's Fig. 15-18 compare the two profiles this way);
:func:`polyline_distance_reference` is its plain loop, kept to test it against.
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError

__all__ = [
    "arc_length",
    "resample_polyline",
    "polyline_distance",
    "polyline_distance_reference",
    "constant_curvature_backbone",
]


def _as_polyline(name: str, points) -> np.ndarray:
    p = np.asarray(points, dtype=float)
    if p.ndim != 2 or p.shape[0] < 2:
        raise InputError(f"{name} must be an (n, d) array of at least 2 points, got shape "
                         f"{p.shape}")
    if not np.all(np.isfinite(p)):
        raise InputError(f"{name} has non-finite coordinates")
    return p


def arc_length(points) -> np.ndarray:
    """Cumulative arc length at each vertex of a polyline, starting at 0."""
    p = _as_polyline("polyline", points)
    seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
    return np.concatenate([[0.0], np.cumsum(seg)])


def resample_polyline(points, count: int) -> np.ndarray:
    """``count`` points spaced evenly in arc length along a polyline (ends kept)."""
    p = _as_polyline("polyline", points)
    if count < 2:
        raise InputError(f"count must be at least 2, got {count}")
    s = arc_length(p)
    if s[-1] == 0.0:
        return np.repeat(p[:1], count, axis=0)
    # Drop repeated vertices so that np.interp sees a strictly increasing abscissa.
    keep = np.concatenate([[True], np.diff(s) > 0])
    s, p = s[keep], p[keep]
    targets = np.linspace(0.0, s[-1], count)
    return np.stack([np.interp(targets, s, p[:, k]) for k in range(p.shape[1])], axis=1)


def polyline_distance(points, polyline) -> np.ndarray:
    """Distance from each of ``points`` (m, d) to the polyline (n, d), vectorized.

    The distance to a polyline is the smallest distance to any of its segments
    (ends included), so a point beyond an end is measured to that end.
    """
    q = np.asarray(points, dtype=float)
    single = q.ndim == 1
    q = np.atleast_2d(q)
    p = _as_polyline("polyline", polyline)
    if q.shape[1] != p.shape[1]:
        raise InputError(f"points have {q.shape[1]} coordinates but the polyline has "
                         f"{p.shape[1]}")
    a = p[:-1]                      # (n-1, d) segment starts
    ab = p[1:] - a                  # (n-1, d) segment vectors
    len2 = np.einsum("ij,ij->i", ab, ab)
    len2 = np.where(len2 > 0.0, len2, 1.0)  # a zero-length segment behaves as its start point
    aq = q[:, None, :] - a[None, :, :]      # (m, n-1, d)
    t = np.clip(np.einsum("mnd,nd->mn", aq, ab) / len2, 0.0, 1.0)
    diff = aq - t[..., None] * ab[None, :, :]
    d = np.sqrt(np.min(np.einsum("mnd,mnd->mn", diff, diff), axis=1))
    return d[0] if single else d


def polyline_distance_reference(points, polyline) -> np.ndarray:
    """Plain-loop version of :func:`polyline_distance` (for tests)."""
    q = np.atleast_2d(np.asarray(points, dtype=float))
    p = np.asarray(polyline, dtype=float)
    out = np.empty(len(q))
    for i, x in enumerate(q):
        best = np.inf
        for a, b in zip(p[:-1], p[1:], strict=True):
            ab = b - a
            denom = float(ab @ ab)
            t = 0.0 if denom == 0.0 else min(1.0, max(0.0, float((x - a) @ ab) / denom))
            best = min(best, float(np.linalg.norm(x - (a + t * ab))))
        out[i] = best
    return out


def constant_curvature_backbone(length: float, bend: float, plane: float = 0.0,
                                count: int = 16) -> np.ndarray:
    """A circular-arc backbone from the base along +z, ``count`` points, metres.

    ``length`` is the arc length (m), ``bend`` the total bending angle (rad)
    between the base and tip tangents, ``plane`` the direction of bending from
    +x (rad), as in the frames of docs/architecture.md. The planar arc is the forward
    kinematics' closed form (:func:`softcath.kinematics.constant_curvature_profile`,
    curvature (l0 - la) / (a l0)), turned into the bending plane; the vision
    tests use it as ground truth independent of the segment solver.
    """
    from ..kinematics import constant_curvature_profile

    if not (np.isfinite(length) and length > 0.0):
        raise InputError(f"length must be a positive number of m, got {length!r}")
    if count < 2:
        raise InputError(f"count must be at least 2, got {count}")
    if not (np.isfinite(bend) and np.isfinite(plane)):
        raise InputError(f"bend and plane must be finite angles in rad, got {bend!r}, {plane!r}")
    # Any muscle offset a gives the same arc; this one keeps the muscle length
    # la = l0 (1 - bend a / l0) at least l0 / 2, as the closed form requires la > 0.
    a = length / (2.0 * max(abs(bend), 1.0))
    la = length * (1.0 - bend * a / length)
    rz = constant_curvature_profile(count - 1, length, a, la).backbone
    r, z = rz[:, 0], rz[:, 1]
    return np.stack([r * np.cos(plane), r * np.sin(plane), z], axis=1)
