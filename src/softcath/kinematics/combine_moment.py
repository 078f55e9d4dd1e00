"""Two or three muscles by their resultant moment (eq. (14)-(15) and section 4 step 4).

The muscles' moments add as vectors; the resultant's direction is the plane
of bending and ``|sum F_k u_k|`` the force of an equivalent actuator at
``a``. Its length comes from reading step 4's cantilever relation
``F* = c delta_e`` backwards (:func:`invert_force`), within the monotone
branch of eq. (10)'s ``delta_e`` (:func:`deflection_limit`).
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from ..design import EndEffectorDesign
from ..errors import InputError
from . import equilibrium as eq
from . import segments as seg
from .placement import unit_dirs

__all__ = ["invert_force", "invert_force_scalar", "deflection_limit", "moment_lengths"]


def invert_force(design: EndEffectorDesign, method: str, target_force: np.ndarray,
                 u_far: np.ndarray, table: bool = True) -> np.ndarray:
    """Muscle length ratio ``u = l_a / l0`` whose pose needs ``target_force`` (F* = c delta_e).

    Section 4 step 4 read backwards: ``delta_e(u) = F / c``. The root lies
    between 1 (no deflection) and ``u_far``, over which ``delta_e`` must be
    monotone and reach the target: a muscle's own equilibrium (for a force at
    most its own) or the end of the monotone branch (:func:`deflection_limit`,
    for an equivalent force that may exceed any one muscle's). Regula falsi
    with the Illinois modification, vectorised over the targets: it keeps a
    bracket (robust where ``delta_e`` is flat, near ``u = 1``) and converges
    superlinearly (about 8 evaluations to 1e-14 m instead of bisection's 30).
    ``table``: delta_e from the geometry's cached table (:func:`~.equilibrium.deflection_fn`).
    """
    c = eq.beam_gain(design)
    target = np.asarray(target_force, dtype=float).reshape(-1) / c
    u_far = np.broadcast_to(np.asarray(u_far, dtype=float), target.shape)
    fn = eq.deflection_fn(design, method, table)
    a = np.ones(target.shape)                    # delta_e(1) = 0: f(a) = -target <= 0
    fa = -target
    b = u_far.astype(float).copy()
    fb = fn(b) - target                          # >= 0 when the target is reachable
    x = np.where(fb <= 0.0, b, a)                # at or beyond u_far: u_far itself
    active = np.flatnonzero((fb > 0.0) & (fa < 0.0))
    tol = 1e-14                                  # m of delta_e
    for _ in range(100):
        if active.size == 0:
            break
        aa, bb, ffa, ffb = a[active], b[active], fa[active], fb[active]
        xx = bb - ffb * (bb - aa) / (ffb - ffa)
        # Outside the open bracket only through rounding: take the midpoint then.
        bad = ~((xx > np.minimum(aa, bb)) & (xx < np.maximum(aa, bb)))
        xx = np.where(bad, 0.5 * (aa + bb), xx)
        fx = fn(xx) - target[active]
        x[active] = xx
        # Illinois (Dowell and Jarratt): when the new point has the sign of b, the
        # end a is kept and its value halved, so that the secant cannot stall.
        flip = fx * ffb < 0.0
        a[active] = np.where(flip, bb, aa)
        fa[active] = np.where(flip, ffb, 0.5 * ffa)
        b[active], fb[active] = xx, fx
        done = (np.abs(fx) <= tol) | (np.abs(xx - a[active]) <= 4e-16)
        active = active[~done]
    return x


def invert_force_scalar(design: EndEffectorDesign, method: str, target_force: float,
                        u_far: float, table: bool = True) -> float:
    """:func:`invert_force` for one float, in plain Python (the scalar hot path).

    The same Illinois steps and stopping rule on the same deflection values,
    so the two agree to rounding (tested).
    """
    target = target_force / eq.beam_gain(design)
    fn = eq.scalar_deflection_fn(design, method, table)
    a, fa = 1.0, -target
    b = u_far
    fb = fn(b) - target
    if not (fb > 0.0 and fa < 0.0):
        return b if fb <= 0.0 else a
    x = a
    for _ in range(100):
        x = b - fb * (b - a) / (fb - fa)
        if not (min(a, b) < x < max(a, b)):
            x = 0.5 * (a + b)
        fx = fn(x) - target
        if fx * fb < 0.0:
            a, fa = b, fb
        else:
            fa = 0.5 * fa
        b, fb = x, fx
        if abs(fx) <= 1e-14 or abs(x - a) <= 4e-16:
            break
    return x


@lru_cache(maxsize=64)
def _limit_cached(n: int, l0: float, a: float, kind: str) -> tuple[float, float, float, float]:
    from scipy.optimize import minimize_scalar

    def delta(u: np.ndarray) -> np.ndarray:
        u = np.asarray(u, dtype=float).reshape(-1)
        if kind == "four-bar":
            out = np.full(u.shape, np.nan)
            for i, v in enumerate(u):   # eq. (11) cannot close for some lengths
                try:
                    back, _ = seg.profile_fourbar(n, l0, a, np.array([v * l0]))
                except InputError:
                    continue
                out[i] = math.hypot(back[0, -1, 0], back[0, -1, 1] - l0)
            return out
        tips, _ = seg.profile_numpy(n, l0, a, u * l0, nodes=False)
        return np.hypot(tips[:, 0], tips[:, 1] - l0)

    ends = []
    for stop in (0.02, 2.0):             # contraction side, elongation side
        grid = np.linspace(1.0, stop, 1001)
        d = delta(grid)
        d[0] = 0.0
        # First grid point after which delta_e stops growing (or is undefined).
        grows = np.diff(d) > 0.0
        i = int(np.argmin(grows)) if not grows.all() else grid.size - 1
        if i == grid.size - 1:
            ends += [float(grid[-1]), float(d[-1])]
            continue
        lo, hi = sorted((float(grid[max(i - 1, 0)]), float(grid[i + 1])))

        def neg(v: float) -> float:
            dv = float(delta(v)[0])
            return -dv if math.isfinite(dv) else 0.0

        res = minimize_scalar(neg, bounds=(lo, hi), method="bounded", options={"xatol": 1e-12})
        u_end = float(res.x) if -res.fun >= d[i] else float(grid[i])
        ends += [u_end, float(delta(u_end)[0])]
    return ends[0], ends[1], ends[2], ends[3]


def deflection_limit(design: EndEffectorDesign, method: str = "fast"
                     ) -> tuple[float, float, float, float]:
    """Ends of the monotone branches of eq. (10)'s ``delta_e(l_a / l0)``.

    Returns ``(u_contract, delta_contract, u_elong, delta_elong)``: shortening
    the muscle below ``u_contract = l_a / l0`` no longer moves the tip farther
    from its un-actuated position (the backbone curls back toward the base), so
    ``delta_contract`` (m) is the largest deflection the cantilever relation
    ``F* = c delta_e`` can be matched with, i.e. the largest equivalent force
    ``c delta_contract`` the moment combination can place (the same on the
    elongation side, ``u > 1``). The reference method (SLSQP) shares the closed
    form's limit (the two agree to 1e-6 mm); the four-bar form has its own.
    For the paper's prototype: ``u`` = 0.58, 51.4 mm, 3.8 N.
    """
    kind = "four-bar" if method == "four-bar" else "fast"
    return _limit_cached(design.segments, design.backbone_length, design.muscle_offset, kind)


def moment_lengths(design: EndEffectorDesign, method: str, forces: np.ndarray,
                    u: np.ndarray, moment: np.ndarray, feq: np.ndarray, table: bool = True):
    """Length ratio, plane direction and limit flag of the equivalent actuator (R rows).

    ``moment = sum F_k u_k`` (R, 2) and ``feq = |moment|``: eq. (14) divided by
    ``a`` (the muscles all act at ``a``), so the hypothetical actuator of
    eq. (14)-(15) pulls with ``feq`` along ``moment / feq``. Its length comes
    from ``c delta_e(u) = feq`` (:func:`invert_force`), on the contraction side
    of ``u = 1`` unless the muscles are elongated on balance
    (``sum F_k (1 - u_k) < 0``, below the critical pressure, where eq. (10)
    also bends toward the muscle): the side of a lone muscle, so the pose tends
    to that muscle's own as the others' pressures go to zero.
    """
    dirs = unit_dirs(design)
    pos = feq > 0.0
    safe = np.where(pos, feq, 1.0)
    er = np.where(pos[:, None], moment / safe[:, None], dirs[0])
    elong = np.sum(forces * (1.0 - u), axis=1) < 0.0
    u_c, d_c, u_e, d_e = deflection_limit(design, method)
    c = eq.beam_gain(design)
    u_far = np.where(elong, u_e, u_c)
    at_limit = feq > c * np.where(elong, d_e, d_c)
    ueq = np.ones(feq.shape)
    if pos.any():
        ueq[pos] = invert_force(design, method, feq[pos], u_far[pos], table)
    return ueq, er, at_limit
