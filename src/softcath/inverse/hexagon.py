"""The projected workspace hexagon and its three sectors (paper, section 5.1, Fig. 21, 22, 25).

Pressurizing muscle ``i`` alone at the design's maximum pressure moves the tip
by ``A_i`` along the unit vector ``e_i`` of the front view (direction
``alpha_i`` from +x). The paper spans the projected workspace with the three
vectors ``A_i e_i``: sector ``S_k`` is the parallelogram of ``a_i e_i + a_j e_j``
with ``0 <= a_i <= A_i`` and ``0 <= a_j <= A_j`` for the pairs (i, j) = (R, G),
(G, B), (B, R); the three sectors together are the hexagon with vertices
``A_i e_i`` and ``A_i e_i + A_j e_j``.

What lives here, all with given ``A_i`` and ``alpha_i`` (no forward model):

- the sector test of section 5.2, ``theta_vi + theta_vj = alpha_j - alpha_i``
  (:func:`sector_of_reference` follows the paper's wording; :meth:`ProjectedWorkspace.decompose`
  is the fast equivalent, a sign test on the coefficients of eq. 18);
- the decomposition of eq. (18) into the deflections ``a_i``, ``a_j``
  (:func:`decompose_reference` is eq. 18 as printed);
- moving a target outside the hexagon to the boundary along the line to the
  origin (Fig. 25; :func:`clamp_reference` intersects that line with the
  hexagon's edges, the fast path scales by the larger of ``a_i/A_i``, ``a_j/A_j``);
- the thumb-stick scale of section 5.2, ``max{A_i, ||A_i e_i + A_j e_j||} / 512``.

Everything takes one point ``(2,)`` or a batch ``(N, 2)`` in metres.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..design import MUSCLE_NAMES
from ..errors import InputError, check_finite
from ..units import MM

__all__ = [
    "SECTOR_PAIRS",
    "SECTOR_NAMES",
    "ProjectedWorkspace",
    "Decomposition",
    "decompose_reference",
    "sector_of_reference",
    "clamp_reference",
]

#: Muscle index pairs (i, j) spanning sectors S_1, S_2, S_3 (section 5.1: j = 2, 3, 1).
SECTOR_PAIRS: tuple[tuple[int, int], ...] = ((0, 1), (1, 2), (2, 0))

#: Sector names as the command line prints them.
SECTOR_NAMES: tuple[str, ...] = tuple(f"{MUSCLE_NAMES[i]}-{MUSCLE_NAMES[j]}"
                                      for i, j in SECTOR_PAIRS)


def _wrap(angle: float) -> float:
    """Angle wrapped to (-pi, pi]."""
    a = math.remainder(angle, 2 * math.pi)
    return math.pi if a == -math.pi else a


@dataclass(frozen=True)
class Decomposition:
    """A target resolved into its sector and the deflections along e_i, e_j (eq. 18).

    Arrays are (N,) for a batch of N targets, 0-d for one target.

    Attributes:
        target_m: the target as given, (2,) or (N, 2), m.
        reached_m: the target after clamping to the hexagon (Fig. 25), m.
        sector: index k of sector S_{k+1} (0: R-G, 1: G-B, 2: B-R).
        deflections_m: deflections (a_R, a_G, a_B) of the clamped target, (3,) or
            (N, 3), m; the muscle outside the sector gets 0.
        clamped: True where the target was outside the hexagon.
        scale: max(a_i/A_i, a_j/A_j) of the target as given (> 1 outside).
    """

    target_m: np.ndarray
    reached_m: np.ndarray
    sector: np.ndarray
    deflections_m: np.ndarray
    clamped: np.ndarray
    scale: np.ndarray


@dataclass(frozen=True)
class ProjectedWorkspace:
    """The hexagonal front-view workspace spanned by ``A_i e_i`` (Fig. 21).

    Args:
        reach_m: A_R, A_G, A_B: the largest single-muscle tip deflection, m (> 0).
        directions_rad: alpha_R, alpha_G, alpha_B: the direction of each
            single-muscle deflection from +x, rad. Every sector must span less
            than 180 degrees and the three must go once around the axis.
    """

    reach_m: np.ndarray
    directions_rad: np.ndarray
    units: np.ndarray = field(init=False, repr=False)
    vertices_m: np.ndarray = field(init=False, repr=False)
    _matrix: np.ndarray = field(init=False, repr=False)
    _reach_pairs: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        reach = check_finite("reach_m", self.reach_m, "m").reshape(-1).copy()
        alpha = check_finite("directions_rad", self.directions_rad, "rad").reshape(-1).copy()
        if reach.shape != (3,) or alpha.shape != (3,):
            raise InputError("a projected workspace needs 3 reaches and 3 directions (R, G, B)")
        for name, a in zip(MUSCLE_NAMES, reach, strict=True):
            if not a > 0:
                raise InputError(f"reach A_{name} = {a / MM:.6g} mm must be > 0 mm")
        spans = [_wrap(alpha[j] - alpha[i]) for i, j in SECTOR_PAIRS]
        if not (all(s < 0 for s in spans) or all(s > 0 for s in spans)) or \
                abs(abs(sum(spans)) - 2 * math.pi) > 1e-9 or \
                max(abs(s) for s in spans) > math.pi - 1e-6:
            shown = ", ".join(f"{math.degrees(a):.6g}" for a in alpha)
            raise InputError(
                f"muscle directions ({shown}) deg do not surround the axis: each sector "
                "R-G, G-B, B-R must span between 0 and 180 deg, going once around")
        reach.setflags(write=False)
        alpha.setflags(write=False)
        units = np.stack([np.cos(alpha), np.sin(alpha)], axis=1)
        # Eq. (18) as a matrix per sector: (a_i, a_j) = M_k v. Precomputed once so
        # that the per-target work is one small matrix product.
        matrix = np.empty((3, 2, 2))
        for k, (i, j) in enumerate(SECTOR_PAIRS):
            s = math.sin(alpha[j] - alpha[i])
            matrix[k] = [[math.sin(alpha[j]) / s, -math.cos(alpha[j]) / s],
                         [-math.sin(alpha[i]) / s, math.cos(alpha[i]) / s]]
        vertices = []
        for i, j in SECTOR_PAIRS:
            vertices.append(reach[i] * units[i])
            vertices.append(reach[i] * units[i] + reach[j] * units[j])
        pairs = np.array([[reach[i], reach[j]] for i, j in SECTOR_PAIRS])
        for name, value in (("reach_m", reach), ("directions_rad", alpha), ("units", units),
                            ("vertices_m", np.array(vertices)), ("_matrix", matrix),
                            ("_reach_pairs", pairs)):
            if isinstance(value, np.ndarray):
                value.setflags(write=False)
            object.__setattr__(self, name, value)

    # ------------------------------------------------------------------ geometry

    @property
    def radius_m(self) -> float:
        """max{A_i, ||A_i e_i + A_j e_j||}: the farthest hexagon vertex (section 5.2), m."""
        return float(np.max(np.linalg.norm(self.vertices_m, axis=1)))

    @property
    def inradius_m(self) -> float:
        """Distance from the origin to the nearest hexagon edge, m (the largest centred circle)."""
        v = self.vertices_m
        w = np.roll(v, -1, axis=0)
        edge = w - v
        cross = np.abs(v[:, 0] * w[:, 1] - v[:, 1] * w[:, 0])
        return float(np.min(cross / np.linalg.norm(edge, axis=1)))

    def stick_scale_m(self, full_scale: int = 512) -> float:
        """Metres per thumb-stick unit: ``max{A_i, ||A_i e_i + A_j e_j||} / 512`` (section 5.2)."""
        return self.radius_m / full_scale

    def sector_span_rad(self, sector: int) -> float:
        """Unsigned angle between e_i and e_j of sector ``sector``, rad (< pi)."""
        i, j = SECTOR_PAIRS[sector]
        return abs(_wrap(self.directions_rad[j] - self.directions_rad[i]))

    # ------------------------------------------------------------------ fast path

    def coefficients(self, target_m) -> np.ndarray:
        """Eq. (18) for all three sectors: (..., 3, 2) array of (a_i, a_j) per sector."""
        v = np.asarray(target_m, dtype=float)
        return np.einsum("kab,...b->...ka", self._matrix, v)

    def decompose(self, target_m) -> Decomposition:
        """Sector test, eq. (18) and the clamp of Fig. 25 for one target (2,) or a batch (N, 2).

        A target lies in sector k when both eq. (18) coefficients of that
        sector are >= 0; that is the paper's condition ``theta_vi + theta_vj =
        alpha_j - alpha_i`` without the arccosines (:func:`sector_of_reference`).
        On a boundary ray the lower-numbered sector wins; the origin is in
        sector 0 with zero deflections.
        """
        v = check_finite("target", target_m, "m")
        if v.shape[-1:] != (2,) or v.ndim > 2:
            raise InputError(f"a target is (x, y) in mm; got an array of shape {v.shape}")
        c = np.einsum("kab,...b->...ka", self._matrix, v)  # (..., 3, 2)
        sector = np.argmax(np.min(c, axis=-1), axis=-1)
        cs = np.take_along_axis(c, sector[..., None, None], axis=-2)[..., 0, :]  # (..., 2)
        cs = np.maximum(cs, 0.0)  # -1e-18 on a boundary ray is 0
        scale = np.max(cs / self._reach_pairs[sector], axis=-1)
        # A target on the boundary may compute to 1 + 1 ulp; that is not outside.
        clamped = scale > 1.0 + 1e-12
        shrink = np.where(clamped, 1.0 / np.where(clamped, scale, 1.0), 1.0)
        reached = v * shrink[..., None]
        a = cs * shrink[..., None]
        defl = np.zeros(v.shape[:-1] + (3,))
        first = np.array([p[0] for p in SECTOR_PAIRS])
        second = np.array([p[1] for p in SECTOR_PAIRS])
        np.put_along_axis(defl, first[sector][..., None], a[..., :1], axis=-1)
        np.put_along_axis(defl, second[sector][..., None], a[..., 1:], axis=-1)
        return Decomposition(target_m=v, reached_m=reached, sector=sector, deflections_m=defl,
                             clamped=clamped, scale=scale)

    def contains(self, target_m, tol: float = 1e-12) -> np.ndarray:
        """True where the target lies in the hexagon (boundary included)."""
        return self.decompose(target_m).scale <= 1.0 + tol

    def clamp(self, target_m) -> np.ndarray:
        """The target moved onto the hexagon along the line to the origin when outside (Fig. 25)."""
        return self.decompose(target_m).reached_m

    def boundary_point(self, angle_rad) -> np.ndarray:
        """The point of the hexagon's boundary in direction ``angle_rad`` from +x, m."""
        ang = np.asarray(angle_rad, dtype=float)
        far = 2.0 * self.radius_m * np.stack([np.cos(ang), np.sin(ang)], axis=-1)
        return self.clamp(far)


# ---------------------------------------------------------------------- reference

def decompose_reference(target_m, alpha_i: float, alpha_j: float) -> tuple[float, float]:
    """Eq. (18) exactly as printed: the coefficients (a_i, a_j) of v along e_i and e_j."""
    vx, vy = float(target_m[0]), float(target_m[1])
    s = math.sin(alpha_j - alpha_i)
    a_i = (vx * math.sin(alpha_j) - vy * math.cos(alpha_j)) / s
    a_j = (-vx * math.sin(alpha_i) + vy * math.cos(alpha_i)) / s
    return a_i, a_j


def sector_of_reference(target_m, directions_rad, tol: float = 1e-9) -> int:
    """The sector of one target by the paper's test ``theta_vi + theta_vj = alpha_j - alpha_i``.

    ``theta_vi`` is the angle between v and e_i (section 5.2, Fig. 22). The
    right-hand side is read as the (unsigned) angle between e_i and e_j: v lies
    between e_i and e_j exactly when its angles to both add up to it. The
    first sector that passes wins; the origin belongs to sector 0.
    """
    vx, vy = float(target_m[0]), float(target_m[1])
    r = math.hypot(vx, vy)
    if r == 0.0:
        return 0
    ux, uy = vx / r, vy / r
    mismatch = []
    for k, (i, j) in enumerate(SECTOR_PAIRS):
        ai, aj = float(directions_rad[i]), float(directions_rad[j])
        t_i = math.acos(max(-1.0, min(1.0, ux * math.cos(ai) + uy * math.sin(ai))))
        t_j = math.acos(max(-1.0, min(1.0, ux * math.cos(aj) + uy * math.sin(aj))))
        span = abs(_wrap(aj - ai))
        mismatch.append(abs(t_i + t_j - span))
        if mismatch[-1] <= tol:
            return k
    # Rounding can leave every sector a hair off near a boundary ray: the best match wins.
    return int(np.argmin(mismatch))


def clamp_reference(target_m, reach_m, directions_rad) -> tuple[np.ndarray, bool]:
    """Fig. 25 by construction: intersect the ray from the origin with the hexagon's edges.

    Returns the target itself when it is inside, else the intersection of
    the segment origin-target with the boundary, and whether it was moved.
    """
    v = np.asarray(target_m, dtype=float)
    units = [np.array([math.cos(a), math.sin(a)]) for a in directions_rad]
    verts = []
    for i, j in SECTOR_PAIRS:
        verts.append(reach_m[i] * units[i])
        verts.append(reach_m[i] * units[i] + reach_m[j] * units[j])
    best = math.inf
    for k in range(6):
        p, q = verts[k], verts[(k + 1) % 6]
        d = q - p
        # Solve t v = p + s d for (t, s).
        den = v[0] * (-d[1]) - v[1] * (-d[0])
        if abs(den) < 1e-300:
            continue
        t = (p[0] * (-d[1]) - p[1] * (-d[0])) / den
        s = (v[0] * p[1] - v[1] * p[0]) / den
        if t > 0 and -1e-12 <= s <= 1 + 1e-12:
            best = min(best, t)
    if best >= 1.0:
        return v.copy(), False
    return v * best, True
