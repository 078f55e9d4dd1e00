"""The segment solver: backbone and muscle profile for a given muscle length (section 4).

The end-effector is split into ``n`` segments (the paper uses 15, one per
pitch of the outer spring). Each segment is a quadrilateral: backbone node
``X_b^i``, muscle node ``X_a^i`` (a distance ``a`` apart), and the two nodes of
the next cross-section. With the backbone segment length ``dl0 = l0/n`` and the
muscle segment length ``dla = la/n``, the deformed segment solves eq. (10):

    min  | X_a^{i+1} - x_a^{i+1} |      with X_a^{i+1} = X_a^i + dla v_i   (eq. 8, 9)
    s.t. | x_b^{i+1} - X_b^i | = dl0,  | x_a^{i+1} - X_a^i | = dla,  | x_b^{i+1} - x_a^{i+1} | = a

where ``v_i`` is the direction of the previous backbone segment (``k`` for the
first). One muscle bends the backbone in the plane through the axis and that
muscle, so every profile here is planar: coordinates ``(r, z)`` with ``r``
pointing from the backbone toward the muscle and ``z`` along the un-actuated
axis; :mod:`softcath.kinematics.pose` turns them into 3-D.

Methods, all with the same signature and output:

``"fast"`` — eq. (10) in closed form. The target point ``X_a^i + dla v_i`` lies
on the sphere ``|x_a - X_a| = dla``, so whenever the triangle ``X_b^i``,
``x_b^{i+1}``, ``x_a^{i+1}`` can close (``|dl0 - a| <= d <= dl0 + a`` with
``d = |x_a^{i+1} - X_b^i|``) the minimum is zero: the muscle node goes straight
ahead and the backbone node follows from the law of cosines, on the branch
nearest its natural position ``X_b^i + dl0 v_i``. Otherwise the triangle is
degenerate (``d`` clamped to the nearest bound) and the muscle node is the
point of the circle ``|x_a - X_a| = dla`` closest to the target. Scalars run in
plain :mod:`math` (:func:`profile_math`), batches in numpy
(:func:`profile_numpy`); the two are tested against each other.

``"optimization"`` — eq. (10) as the paper solved it, segment by segment with
scipy's SLSQP (:func:`_profile_slsqp`): the reference the closed form must
match to 1e-6 mm.

``"four-bar"`` — eq. (11)-(13) as printed: every segment is the same four-bar
linkage with a vertical muscle crank, so the backbone turns by the same angle
``alpha`` in each segment. See docs/kinematics.md for why this gives a much
smaller deflection than eq. (10) (about 3.6 mm instead of 22.7 mm for Table 1's
first pass).

:func:`constant_curvature_profile` is a third reference a user may prefer: a
circular arc whose muscle-side fibre at offset ``a`` is shortened by the same
amount (curvature ``Delta / (a l0)``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import InputError, check_choice
from ..units import MM

__all__ = [
    "SEGMENT_METHODS",
    "PlanarProfile",
    "planar_profile",
    "constant_curvature_profile",
    "fourbar_angles",
]

#: Segment-solver methods accepted by :func:`planar_profile` (and ``solve_pose``).
SEGMENT_METHODS = ("fast", "optimization", "four-bar")


@dataclass(frozen=True)
class PlanarProfile:
    """Backbone and active-muscle nodes in the bending plane (m).

    ``backbone`` and ``muscle`` have shape ``(..., n+1, 2)`` with columns
    ``(r, z)``: ``r`` toward the muscle, ``z`` along the un-actuated axis. The
    muscle starts at ``(a, 0)``, the backbone at the origin. ``clamped`` counts,
    per profile, the segments whose triangle could not close (eq. (10)'s
    minimum was not zero there); ``residual`` is the largest violation of the
    three distance constraints (m), a check on the solver.
    """

    backbone: np.ndarray
    muscle: np.ndarray
    clamped: np.ndarray
    residual: np.ndarray

    @property
    def tip(self) -> np.ndarray:
        """Last backbone node, ``(..., 2)`` (m)."""
        return self.backbone[..., -1, :]


def _check_lengths(n: int, l0: float, a: float) -> None:
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise InputError(f"segments must be a whole number >= 1, got {n!r}")
    if not (math.isfinite(l0) and l0 > 0):
        raise InputError(f"backbone length = {l0 / MM:.6g} mm must be > 0")
    if not (math.isfinite(a) and a > 0):
        raise InputError(f"muscle offset = {a / MM:.6g} mm must be > 0")


def _check_muscle_length(la) -> np.ndarray:
    arr = np.asarray(la, dtype=float)
    if not np.all(np.isfinite(arr)):
        raise InputError("muscle length must be a finite number of mm")
    if np.any(arr <= 0):
        bad = float(np.min(arr))
        raise InputError(f"muscle length = {bad / MM:.6g} mm must be > 0 "
                         "(contraction larger than the backbone)")
    return arr


# --------------------------------------------------------------------------- fast, scalar

def _clamped_segment_math(bx, bz, mx, mz, vx, vz, dl0, dla, a, rstar):
    """Degenerate segment: the muscle node on its circle at distance ``rstar`` from X_b.

    Of the two points of the circle ``|x_a - X_a| = dla`` at distance ``rstar``
    from ``X_b``, the one nearest the target ``X_a + dla v`` minimises eq. (10);
    the backbone node is then collinear with ``X_b`` and ``x_a``.
    """
    tx, tz = mx + dla * vx, mz + dla * vz
    ex, ez = mx - bx, mz - bz
    dd = math.hypot(ex, ez)
    ex, ez = ex / dd, ez / dd
    p = (rstar * rstar - dla * dla + dd * dd) / (2.0 * dd)
    h = math.sqrt(max(rstar * rstar - p * p, 0.0))
    best = None
    for s in (1.0, -1.0):
        ax = bx + p * ex - s * h * ez
        az = bz + p * ez + s * h * ex
        dist = (ax - tx) ** 2 + (az - tz) ** 2
        if best is None or dist < best[0]:
            best = (dist, ax, az)
    _, ax, az = best
    ux, uz = (ax - bx) / rstar, (az - bz) / rstar
    # The backbone node lies on the line X_b -> x_a, beyond x_a when dl0 > a.
    sign = 1.0 if (rstar == dl0 + a or dl0 >= a) else -1.0
    return bx + sign * dl0 * ux, bz + sign * dl0 * uz, ax, az


def profile_math(n: int, l0: float, a: float, la: float):
    """Closed-form eq. (10) for one profile, in plain floats (the scalar hot path).

    Returns two flat lists ``[r_0, z_0, r_1, z_1, ...]`` (backbone, muscle;
    flat because numpy converts a flat list of floats fastest) and the number
    of clamped segments.
    """
    dl0 = l0 / n
    dla = la / n
    lo = abs(dl0 - a)
    hi = dl0 + a
    bx = bz = 0.0
    mx, mz = a, 0.0
    vx, vz = 0.0, 1.0
    back = [0.0, 0.0]
    musc = [a, 0.0]
    clamped = 0
    sqrt = math.sqrt
    dl02 = dl0 * dl0
    dl0a = dl02 - a * a
    for _ in range(n):
        tx = mx + dla * vx
        tz = mz + dla * vz
        dx = tx - bx
        dz = tz - bz
        d2 = dx * dx + dz * dz
        d = sqrt(d2)
        if lo <= d <= hi:
            # Law of cosines in the triangle X_b, x_b, x_a: distance p along X_b->x_a,
            # h across it, on the side that keeps x_b nearest X_b + dl0 v.
            ex = dx / d
            ez = dz / d
            p = (dl0a + d2) / (2.0 * d)
            h2 = dl02 - p * p
            h = sqrt(h2) if h2 > 0.0 else 0.0
            if ex * vz - ez * vx < 0.0:
                h = -h
            nbx = bx + p * ex - h * ez
            nbz = bz + p * ez + h * ex
            ax, az = tx, tz
        else:
            clamped += 1
            nbx, nbz, ax, az = _clamped_segment_math(
                bx, bz, mx, mz, vx, vz, dl0, dla, a, hi if d > hi else lo)
        vx = (nbx - bx) / dl0
        vz = (nbz - bz) / dl0
        bx, bz, mx, mz = nbx, nbz, ax, az
        back += (bx, bz)
        musc += (mx, mz)
    return back, musc, clamped


# --------------------------------------------------------------------------- fast, batch

def profile_numpy(n: int, l0: float, a: float, la: np.ndarray, *, nodes: bool = True,
                   last: int | None = None):
    """Closed-form eq. (10) for a batch of muscle lengths ``la`` (shape ``(N,)``).

    The same arithmetic as :func:`profile_math`, one numpy operation per step
    over the whole batch. With ``nodes=False`` only the tips are kept (for the
    equilibrium tables); with ``last=k`` only the last ``k`` nodes (for large
    batches that need the tip and its tangent).
    """
    la = np.asarray(la, dtype=float).reshape(-1)
    m = la.shape[0]
    dl0 = l0 / n
    dla = la / n
    lo = abs(dl0 - a)
    hi = dl0 + a
    bx = np.zeros(m)
    bz = np.zeros(m)
    mx = np.full(m, a)
    mz = np.zeros(m)
    vx = np.zeros(m)
    vz = np.ones(m)
    keep = n + 1 if last is None else min(int(last), n + 1)
    first = n + 1 - keep  # index of the first node kept
    if nodes:
        # Node-major while solving (each step writes contiguous rows), profile-major
        # at the end (one transposing copy).
        nodes_arr = np.empty((keep, 4, m))  # columns: backbone r, z, muscle r, z
        if first == 0:
            nodes_arr[0, 0] = 0.0
            nodes_arr[0, 1] = 0.0
            nodes_arr[0, 2] = a
            nodes_arr[0, 3] = 0.0
    clamped = np.zeros(m, dtype=np.int64)
    err = np.seterr(divide="ignore", invalid="ignore")  # d = 0 only on clamped segments
    for i in range(n):
        tx = mx + dla * vx
        tz = mz + dla * vz
        dx = tx - bx
        dz = tz - bz
        d2 = dx * dx + dz * dz
        d = np.sqrt(d2)
        ex = dx / d
        ez = dz / d
        p = (dl0 * dl0 - a * a + d2) / (2.0 * d)
        h = np.sqrt(np.maximum(dl0 * dl0 - p * p, 0.0))
        h = np.where(ex * vz - ez * vx < 0.0, -h, h)
        nbx = bx + p * ex - h * ez
        nbz = bz + p * ez + h * ex
        ax, az = tx, tz
        bad = (d < lo) | (d > hi)
        if bad.any():
            clamped += bad
            for k in np.flatnonzero(bad):
                nbx[k], nbz[k], ax[k], az[k] = _clamped_segment_math(
                    bx[k], bz[k], mx[k], mz[k], vx[k], vz[k], dl0, dla[k], a,
                    hi if d[k] > hi else lo)
        vx = (nbx - bx) / dl0
        vz = (nbz - bz) / dl0
        bx, bz, mx, mz = nbx, nbz, ax, az
        if nodes and i + 1 >= first:
            row = nodes_arr[i + 1 - first]
            row[0] = bx
            row[1] = bz
            row[2] = mx
            row[3] = mz
    np.seterr(**err)
    if not nodes:
        return np.stack([bx, bz], axis=-1), clamped
    both = np.ascontiguousarray(nodes_arr.reshape(keep, 2, 2, m).transpose(1, 3, 0, 2))
    return both[0], both[1], clamped


# --------------------------------------------------------------------------- reference

def _profile_slsqp(n: int, l0: float, a: float, la: float):
    """Eq. (10) solved numerically, one SLSQP problem per segment (the paper's method).

    The unknowns are the four coordinates of ``x_b^{i+1}`` and ``x_a^{i+1}``
    in the bending plane, scaled to millimetres so that SLSQP's tolerances are
    well conditioned; the start is the natural position of eq. (8). Raises
    :class:`~softcath.errors.ConvergenceError` when a segment fails.
    """
    from scipy.optimize import minimize

    from ..errors import ConvergenceError

    s = 1e3  # work in mm
    dl0 = l0 / n * s
    dla = la / n * s
    aa = a * s
    Xb = np.array([0.0, 0.0])
    Xa = np.array([aa, 0.0])
    v = np.array([0.0, 1.0])
    back = [Xb.copy()]
    musc = [Xa.copy()]
    for i in range(n):
        target = Xa + dla * v

        def objective(x, target=target):
            diff = target - x[2:]
            return float(diff @ diff)

        def gradient(x, target=target):
            g = np.zeros(4)
            g[2:] = -2.0 * (target - x[2:])
            return g

        def constraints(x, Xb=Xb, Xa=Xa):
            xb, xa = x[:2], x[2:]
            return np.array([
                (xb - Xb) @ (xb - Xb) - dl0 * dl0,
                (xa - Xa) @ (xa - Xa) - dla * dla,
                (xb - xa) @ (xb - xa) - aa * aa,
            ])

        def jacobian(x, Xb=Xb, Xa=Xa):
            xb, xa = x[:2], x[2:]
            j = np.zeros((3, 4))
            j[0, :2] = 2.0 * (xb - Xb)
            j[1, 2:] = 2.0 * (xa - Xa)
            j[2, :2] = 2.0 * (xb - xa)
            j[2, 2:] = -2.0 * (xb - xa)
            return j

        x0 = np.concatenate([Xb + dl0 * v, target])
        res = minimize(objective, x0, jac=gradient, method="SLSQP",
                       constraints=[{"type": "eq", "fun": constraints, "jac": jacobian}],
                       options={"ftol": 1e-12, "maxiter": 500})
        if not res.success and np.max(np.abs(constraints(res.x))) > 1e-9:
            raise ConvergenceError(f"SLSQP failed on segment {i + 1} of {n}: {res.message}")
        xb, xa = res.x[:2], res.x[2:]
        v = (xb - Xb) / np.linalg.norm(xb - Xb)
        Xb, Xa = xb, xa
        back.append(Xb.copy())
        musc.append(Xa.copy())
    return np.array(back) / s, np.array(musc) / s


# --------------------------------------------------------------------------- four-bar

def fourbar_angles(n: int, l0: float, a: float, la) -> tuple[np.ndarray, np.ndarray]:
    """Crank angle ``alpha`` and coupler angle ``beta`` of eq. (11), in closed form.

    Eliminating ``beta`` from eq. (11) gives
    ``a sin(alpha) + dla cos(alpha) = (dl0^2 + dla^2) / (2 dl0)``; the smaller
    root is the one continuous with the straight, un-actuated segment.
    """
    dl0 = l0 / n
    dla = np.asarray(la, dtype=float) / n
    rhs = (dl0 * dl0 + dla * dla) / (2.0 * dl0)
    rad = np.hypot(a, dla)
    ratio = rhs / rad
    if np.any(ratio > 1.0 + 1e-12):
        raise InputError("four-bar form has no solution for this muscle length "
                         "(eq. (11) cannot close)")
    alpha = np.arcsin(np.minimum(ratio, 1.0)) - np.arctan2(dla, a)
    beta = np.arctan2(dl0 * np.cos(alpha) - dla, a - dl0 * np.sin(alpha))
    return alpha, beta


def profile_fourbar(n: int, l0: float, a: float, la: np.ndarray):
    """Eq. (12)-(13): node k at ``dl0 * sum_{j<=k} (sin j alpha, cos j alpha)``.

    Eq. (13) as printed sums to ``n - 1``; we sum to ``n`` so that the backbone
    keeps its full length ``l0`` (the un-actuated tip is then at ``l0``, as in
    the other methods). The muscle node of each cross-section is placed at
    ``a`` perpendicular to its segment, the cross-section the four-bar form
    assumes when it repeats the same linkage rotated by ``alpha``.
    """
    la = np.asarray(la, dtype=float).reshape(-1)
    alpha, _ = fourbar_angles(n, l0, a, la)
    dl0 = l0 / n
    k = np.arange(0, n + 1)
    ang = alpha[:, None] * k[None, :]  # direction of segment k (k = 1..n), 0 at the base
    back = np.zeros((la.shape[0], n + 1, 2))
    back[:, 1:, 0] = dl0 * np.cumsum(np.sin(ang[:, 1:]), axis=1)
    back[:, 1:, 1] = dl0 * np.cumsum(np.cos(ang[:, 1:]), axis=1)
    musc = np.empty_like(back)
    musc[..., 0] = back[..., 0] + a * np.cos(ang)
    musc[..., 1] = back[..., 1] - a * np.sin(ang)
    return back, musc


# --------------------------------------------------------------------------- constant curvature

def constant_curvature_profile(n: int, l0: float, a: float, la) -> PlanarProfile:
    """A circular arc of length ``l0`` whose fibre at offset ``a`` has length ``la``.

    Curvature ``kappa = (l0 - la) / (a l0)``: the classic constant-curvature
    closed form of tendon-driven continuum robots, for the same muscle
    shortening as eq. (10). Nodes at arc lengths ``k l0 / n``.
    """
    _check_lengths(n, l0, a)
    la = _check_muscle_length(la)
    shape = la.shape
    flat = la.reshape(-1)
    kappa = (l0 - flat) / (a * l0)
    s = np.arange(n + 1) * (l0 / n)
    th = kappa[:, None] * s[None, :]
    small = np.abs(kappa) < 1e-12
    safe = np.where(small, 1.0, kappa)[:, None]
    r = np.where(small[:, None], 0.5 * kappa[:, None] * s**2, (1.0 - np.cos(th)) / safe)
    z = np.where(small[:, None], s[None, :] + 0.0 * th, np.sin(th) / safe)
    back = np.stack([r, z], axis=-1)
    musc = np.stack([r + a * np.cos(th), z - a * np.sin(th)], axis=-1)
    zeros = np.zeros(flat.shape[0], dtype=np.int64)
    return PlanarProfile(back.reshape(shape + (n + 1, 2)), musc.reshape(shape + (n + 1, 2)),
                         zeros.reshape(shape), np.zeros(shape))


# --------------------------------------------------------------------------- public entry

def _residual(back: np.ndarray, musc: np.ndarray, l0: float, a: float, la: np.ndarray,
              n: int) -> np.ndarray:
    seg_b = np.linalg.norm(np.diff(back, axis=-2), axis=-1) - l0 / n
    seg_a = np.linalg.norm(np.diff(musc, axis=-2), axis=-1) - la[..., None] / n
    link = np.linalg.norm(back - musc, axis=-1) - a
    return np.maximum(np.max(np.abs(seg_b), axis=-1),
                      np.maximum(np.max(np.abs(seg_a), axis=-1), np.max(np.abs(link), axis=-1)))


def planar_profile(n: int, l0: float, a: float, la, method: str = "fast") -> PlanarProfile:
    """Backbone and muscle profile for muscle length(s) ``la`` (m), eq. (8)-(13).

    ``n`` segments, backbone length ``l0`` (m), muscle offset ``a`` (m). ``la``
    may be a scalar or an array of any shape; the outputs gain ``(n+1, 2)``.
    ``method`` is one of :data:`SEGMENT_METHODS`.
    """
    _check_lengths(n, l0, a)
    check_choice("segment method", method, SEGMENT_METHODS)
    la = _check_muscle_length(la)
    shape = la.shape
    flat = la.reshape(-1)
    if method == "fast":
        back, musc, clamped = profile_numpy(n, l0, a, flat)
    elif method == "optimization":
        outs = [_profile_slsqp(n, l0, a, float(v)) for v in flat]
        back = np.array([o[0] for o in outs]).reshape(-1, n + 1, 2)
        musc = np.array([o[1] for o in outs]).reshape(-1, n + 1, 2)
        _, _, clamped = profile_numpy(n, l0, a, flat)
    else:
        back, musc = profile_fourbar(n, l0, a, flat)
        clamped = np.zeros(flat.shape[0], dtype=np.int64)
    res = _residual(back, musc, l0, a, flat, n) if method != "four-bar" else np.full(
        flat.shape[0], np.nan)
    return PlanarProfile(back.reshape(shape + (n + 1, 2)), musc.reshape(shape + (n + 1, 2)),
                         np.asarray(clamped).reshape(shape), res.reshape(shape))
