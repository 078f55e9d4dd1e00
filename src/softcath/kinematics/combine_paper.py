"""Two muscles by the paper's steps 1-7 of section 4 (eq. (14)-(17)).

The bending plane from eq. (15), the second muscle's node displacements
rotated by the first muscle's tangent rotation (eq. (16)-(17), Rodrigues),
and each node put where the line from the first muscle's node along the
rotated displacement meets that plane. The paper applies the muscles in an
order ("d_1 followed by d_2") and the result depends on it; softcath averages
the two orders with weights ``F_i / (F_i + F_j)``. This construction does not
keep the backbone's length (docs/kinematics.md).
"""

from __future__ import annotations

import numpy as np

from ..design import EndEffectorDesign
from .combine_moment import invert_force
from .placement import embed, planar_profiles, rotate_min, tangents, unit_dirs

__all__ = ["compose_pair", "paper_pairs"]


def _compose_ordered(xa: np.ndarray, xb: np.ndarray, normal: np.ndarray,
                     z: np.ndarray) -> np.ndarray:
    """Steps 2-7 of section 4 with muscle A applied first, then B; (R, n+1, 3)."""
    d = xb - z                                    # displacement of B's nodes (step 1)
    d_rot = rotate_min(tangents(xa), d)         # steps 2-4
    num = -np.sum(normal[:, None, :] * xa, axis=-1)
    den = np.sum(normal[:, None, :] * d_rot, axis=-1)
    scale = np.linalg.norm(d_rot, axis=-1)
    ok = np.abs(den) > 1e-9 * np.maximum(scale, 1e-300)
    # Step 6: the line from A's node along the rotated displacement meets the
    # plane of bending. Where it runs parallel to the plane (no bending, or A's
    # node already in it with B along it) the vector sum is used instead.
    s = np.where(ok, num / np.where(ok, den, 1.0), 1.0)
    return xa + s[..., None] * d_rot


def compose_pair(xi: np.ndarray, xj: np.ndarray, gi: np.ndarray, gj: np.ndarray,
                  ui: np.ndarray, uj: np.ndarray, z: np.ndarray):
    """Two-muscle pose from the single-muscle poses ``xi``, ``xj`` (R, n+1, 3)."""
    none = (gi + gj) <= 0
    tot = np.where(none, 1.0, gi + gj)
    gi = np.where(none, 0.5, gi)  # no moment at all: straight (both poses are then z)
    gj = np.where(none, 0.5, gj)
    lm = (gi[:, None] * ui + gj[:, None] * uj) / tot[:, None]      # eq. (15)
    normal = np.stack([lm[:, 1], -lm[:, 0], np.zeros_like(tot)], axis=-1)  # step 5
    w = (gi / tot)[:, None, None]
    x_ij = _compose_ordered(xi, xj, normal, z)
    x_ji = _compose_ordered(xj, xi, normal, z)
    return w * x_ij + (1.0 - w) * x_ji


def paper_pairs(design: EndEffectorDesign, method: str, forces: np.ndarray, u: np.ndarray,
                back2: list, multi: np.ndarray, z: np.ndarray, last: int | None,
                table: bool = True) -> np.ndarray:
    """Backbones of the rows ``multi`` (two or three muscles) by steps 1-7 of section 4.

    ``forces``/``u`` are every row's (R, 3); ``back2[k]`` muscle k's planar
    profile (R, k, 2) or None; ``z`` the un-actuated nodes kept. Two muscles
    are composed directly; for three, the resultant moment is reproduced by
    the two muscles bounding its sector with equivalent forces ``G_i, G_j >= 0``
    (each given the profile of the length that needs that force).
    """
    dirs = unit_dirs(design)
    active = forces > 0
    count = active.sum(axis=1)
    nk = z.shape[0]
    f = forces[multi]
    m = f @ dirs                                # resultant moment direction (eq. 14)
    pairs = ((0, 1), (1, 2), (2, 0))
    best_i = np.zeros(multi.size, dtype=np.int64)
    best_j = np.zeros(multi.size, dtype=np.int64)
    gi = np.zeros(multi.size)
    gj = np.zeros(multi.size)
    found = np.zeros(multi.size, dtype=bool)
    for i, j in pairs:
        det = dirs[i, 0] * dirs[j, 1] - dirs[i, 1] * dirs[j, 0]
        ci = (m[:, 0] * dirs[j, 1] - m[:, 1] * dirs[j, 0]) / det
        cj = (dirs[i, 0] * m[:, 1] - dirs[i, 1] * m[:, 0]) / det
        two = (count[multi] == 2) & active[multi, i] & active[multi, j]
        tol = 1e-12 * np.abs(f).sum(axis=1)
        inside = ~found & (two | ((count[multi] == 3) & (ci >= -tol) & (cj >= -tol)))
        best_i[inside], best_j[inside] = i, j
        gi[inside] = np.where(two[inside], f[inside, i], np.maximum(ci[inside], 0.0))
        gj[inside] = np.where(two[inside], f[inside, j], np.maximum(cj[inside], 0.0))
        found |= inside
    # Profiles for the equivalent forces: the muscle's own where G equals its force.
    xi = np.empty((multi.size, nk, 3))
    xj = np.empty((multi.size, nk, 3))
    for kk, g, dest in ((best_i, gi, xi), (best_j, gj, xj)):
        for k in range(3):
            sel = np.flatnonzero(kk == k)
            if sel.size == 0:
                continue
            rows_k = multi[sel]
            own = g[sel] == forces[rows_k, k]
            prof = np.empty((sel.size, nk, 2))
            if own.any():
                prof[own] = back2[k][rows_k[own]]
            if (~own).any():
                zero = g[sel][~own] <= 0
                uu = np.ones(int((~own).sum()))
                need = ~zero
                if need.any():
                    uu[need] = invert_force(design, method, g[sel][~own][need],
                                            u[rows_k[~own][need], k], table)
                prof[~own] = planar_profiles(design, method, uu, last)[0]
            dest[sel] = embed(prof, dirs[k])
    return compose_pair(xi, xj, gi, gj, dirs[best_i], dirs[best_j], z)
