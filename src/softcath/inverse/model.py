"""Model-based inverse kinematics: Newton on the forward model (beyond the paper, section 5.2).

The paper's open-loop method adds single-muscle deflections and misses by
about 9 degrees at the farthest reach; it suggests "a model-based control
strategy, using the forward kinematics model". This module is that strategy.
For a target ``v`` in the front view and the pair of muscles (i, j) of its
sector it solves ``xy(FK(p_i, p_j)) = v`` by Newton's method, warm-started from
the paper's answer. Everything is vectorized over a batch of targets; each
Newton iteration is one batched forward-kinematics call at ``q``, ``q + h e_1``
and ``q + h e_2`` (a finite-difference Jacobian: the forward model offers no
derivatives).

Pressures obey the design's limits: a used muscle runs between the minimum
working pressure and the maximum, an unused one is off (0 Pa). Three cases
follow from those bounds:

- **Reachable**: Newton lands on the target (``NEWTON_TOL_M``).
- **Beyond the workspace**: a pressure runs into the maximum. That muscle is
  held at the maximum and Newton solves for the other pressure and the
  fraction ``t`` of the way from the origin to the target: the target is
  moved along the line to the origin onto the forward model's workspace
  boundary, which is Fig. 25 applied to the true workspace instead of the
  hexagon.
- **Between a muscle's direction and its minimum-pressure curve**: a pressure
  runs into the minimum working pressure. Turning that muscle off leaves the
  other one alone on its ray; the answer is whichever of the two lands nearer
  the target. (The band is as wide as the deflection at the minimum working
  pressure, zero when the muscle still elongates there.) Such a target is
  not beyond reach: :func:`solve_cocontraction` reaches it with all three
  muscles on (the caller tries it, :class:`softcath.inverse.IKSolver`).

The caller (:class:`softcath.inverse.IKSolver`) picks the muscle pair, and
tries the neighbouring pair near a sector boundary.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["NEWTON_TOL_M", "FD_STEP_PA", "MAX_ITER", "ModelProblem", "ModelAnswer",
           "newton2", "solve_model", "solve_one", "solve_cocontraction", "cocontract_one"]

#: Newton stops when the projected tip is this close to what it aims at, m.
NEWTON_TOL_M = 1e-7
#: Finite-difference step of the Jacobian, Pa: far above the forward model's
#: rounding (about 1e-12 m per 1e-8 m/Pa), far below the working range.
FD_STEP_PA = 200.0
#: Newton iterations per phase at most.
MAX_ITER = 40


@dataclass(frozen=True)
class ModelProblem:
    """What the solver needs: forward model, bounds, muscle directions (all SI).

    Attributes:
        tips: pressures (M, 3) Pa -> tips (M, 3) m.
        low_pa: (3,) the smallest pressure each muscle runs at when used, Pa.
        high_pa: the largest pressure, Pa.
        units: (3, 2) the unit vectors e_i of the single-muscle deflections.
        pairs: (3, 2) the muscle indices of each sector.
    """

    tips: object
    low_pa: np.ndarray
    high_pa: float
    units: np.ndarray
    pairs: np.ndarray


@dataclass
class ModelAnswer:
    """The solver's answer per row (M rows)."""

    pressures_pa: np.ndarray  # (M, 3)
    tips_m: np.ndarray  # (M, 3)
    reached_m: np.ndarray  # (M, 2)
    clamped: np.ndarray  # (M,)
    converged: np.ndarray  # (M,)
    iterations: np.ndarray  # (M,)
    residual_m: np.ndarray  # (M,) |tip_xy - reached|

    def take(self, rows: np.ndarray, other: ModelAnswer, mask: np.ndarray) -> None:
        """Replace ``rows[mask]`` by the masked rows of ``other`` (aligned with ``rows``)."""
        sel = rows[mask]
        for name in ("pressures_pa", "tips_m", "reached_m", "clamped", "converged",
                     "residual_m"):
            getattr(self, name)[sel] = getattr(other, name)[mask]


def newton2(fun, q0: np.ndarray, lo: np.ndarray, hi: np.ndarray, tol: float = NEWTON_TOL_M,
            max_iter: int = MAX_ITER):
    """Projected Newton on two unknowns per row, vectorized over the rows.

    Args:
        fun: ``fun(q (K, 2), rows (K,)) -> (residual (K, 2) m, tips (K, 3) m)``.
        q0, lo, hi: (M, 2) start and bounds.

    One call of ``fun`` per iteration evaluates q and the two finite-difference
    points (backward at an upper bound). A step that makes the residual worse
    is halved and retried from the best point. A row stops when it converges,
    when its damping runs out, or when an unknown sits on a bound and Newton
    pushes it further out ("pinned": the answer lies on that bound).

    Returns:
        q (M, 2), residual norm (M,), converged (M,), iterations (M,),
        tips at q (M, 3), pinned (M, 2) in {-1: at lo, 0: free, +1: at hi}.
    """
    m = len(q0)
    q = np.clip(q0, lo, hi)
    best_q = q.copy()
    best_r = np.full(m, np.inf)
    best_tip = np.zeros((m, 3))
    step = np.zeros((m, 2))
    damp = np.ones(m)
    iters = np.zeros(m, int)
    converged = np.zeros(m, bool)
    pinned = np.zeros((m, 2), int)
    active = np.ones(m, bool)
    span = np.maximum(hi - lo, 1e-300)
    for _ in range(max_iter):
        idx = np.nonzero(active)[0]
        if idx.size == 0:
            break
        qa = q[idx]
        h = np.where(qa + FD_STEP_PA > hi[idx], -FD_STEP_PA, FD_STEP_PA)
        q1 = qa.copy()
        q1[:, 0] += h[:, 0]
        q2 = qa.copy()
        q2[:, 1] += h[:, 1]
        r_all, tip_all = fun(np.concatenate([qa, q1, q2]), np.tile(idx, 3))
        k = idx.size
        r0, r1, r2 = r_all[:k], r_all[k:2 * k], r_all[2 * k:]
        rn = np.linalg.norm(r0, axis=1)
        iters[idx] += 1
        better = rn < best_r[idx]

        worse = idx[~better]
        damp[worse] *= 0.5
        q[worse] = np.clip(best_q[worse] + damp[worse, None] * step[worse], lo[worse], hi[worse])
        give_up = worse[damp[worse] < 1e-3]
        active[give_up] = False

        imp = idx[better]
        r0b, qb = r0[better], qa[better]
        best_r[imp] = rn[better]
        best_q[imp] = qb
        best_tip[imp] = tip_all[:k][better]
        done = rn[better] < tol
        converged[imp[done]] = True
        active[imp[done]] = False

        hb = h[better]
        j11 = (r1[better, 0] - r0b[:, 0]) / hb[:, 0]
        j21 = (r1[better, 1] - r0b[:, 1]) / hb[:, 0]
        j12 = (r2[better, 0] - r0b[:, 0]) / hb[:, 1]
        j22 = (r2[better, 1] - r0b[:, 1]) / hb[:, 1]
        det = j11 * j22 - j12 * j21
        ok = np.abs(det) > 1e-300
        det = np.where(ok, det, 1.0)
        s = np.stack([np.where(ok, -(j22 * r0b[:, 0] - j12 * r0b[:, 1]) / det, 0.0),
                      np.where(ok, -(-j21 * r0b[:, 0] + j11 * r0b[:, 1]) / det, 0.0)], axis=1)
        # An unknown already on a bound that Newton pushes further out is held
        # there (pinned) and the other one takes a least-squares step alone.
        at_lo = qb <= lo[imp] + 1e-9 * span[imp]
        at_hi = qb >= hi[imp] - 1e-9 * span[imp]
        push = np.where(at_lo & (s < 0), -1, np.where(at_hi & (s > 0), 1, 0))
        held = push != 0
        # Where Newton's full step leaves the box the answer lies on that bound,
        # even if the row stops (damping, no progress) before reaching it.
        beyond = np.where(qb + s > hi[imp], 1, np.where(qb + s < lo[imp], -1, 0))
        pinned[imp] = np.where(held, push, beyond)
        one = held[:, 0] ^ held[:, 1]
        if np.any(one):
            col = np.where(held[one, 0], 1, 0)  # the free unknown
            jx = np.where(col == 0, j11[one], j12[one])
            jy = np.where(col == 0, j21[one], j22[one])
            nrm = jx * jx + jy * jy
            ls = np.where(nrm > 0, -(jx * r0b[one, 0] + jy * r0b[one, 1])
                          / np.where(nrm > 0, nrm, 1.0), 0.0)
            s1 = np.zeros((int(one.sum()), 2))
            s1[np.arange(s1.shape[0]), col] = ls
            s[one] = s1
        s[held[:, 0] & held[:, 1]] = 0.0
        q_next = np.clip(qb + s, lo[imp], hi[imp])
        # No motion left: a constrained optimum (or a dead end); stop there.
        still = np.all(np.abs(q_next - qb) <= 1e-7 * (1.0 + np.abs(qb)), axis=1) & ~done
        active[imp[still]] = False
        step[imp] = q_next - qb
        damp[imp] = 1.0
        q[imp] = q_next
    return best_q, best_r, converged, iters, best_tip, pinned


def _newton1(fun, x0, lo, hi, tol=NEWTON_TOL_M, max_iter=MAX_ITER):
    """Newton on one unknown per row (secant-free forward difference); fun -> (r (K,), tips)."""
    m = len(x0)
    x = np.clip(x0, lo, hi)
    tips = np.zeros((m, 3))
    rn = np.full(m, np.inf)
    iters = np.zeros(m, int)
    active = np.ones(m, bool)
    for _ in range(max_iter):
        idx = np.nonzero(active)[0]
        if idx.size == 0:
            break
        xa = x[idx]
        h = np.where(xa + FD_STEP_PA > hi[idx], -FD_STEP_PA, FD_STEP_PA)
        r_all, tip_all = fun(np.concatenate([xa, xa + h]), np.tile(idx, 2))
        k = idx.size
        r0, r1 = r_all[:k], r_all[k:]
        iters[idx] += 1
        tips[idx] = tip_all[:k]
        rn[idx] = np.abs(r0)
        slope = (r1 - r0) / h
        s = np.where(slope != 0, -r0 / np.where(slope != 0, slope, 1.0), 0.0)
        x_new = np.clip(xa + s, lo[idx], hi[idx])
        stop = (np.abs(r0) < tol) | (np.abs(x_new - xa) < 1e-6)
        active[idx[stop]] = False
        x[idx] = np.where(stop, xa, x_new)
    return x, rn, iters, tips


def _pressures(pair: np.ndarray, q: np.ndarray) -> np.ndarray:
    p = np.zeros((len(q), 3))
    rows = np.arange(len(q))
    p[rows, pair[:, 0]] = q[:, 0]
    p[rows, pair[:, 1]] = q[:, 1]
    return p


def _ray(prob: ModelProblem, v, pair, sat, q_free0, t0):
    """Hold muscle ``pair[sat]`` at the maximum; solve the other pressure and t (Fig. 25)."""
    m = len(v)
    rows = np.arange(m)
    free = 1 - sat
    tscale = prob.high_pa  # t in [0, 1] scaled so the finite-difference step suits it
    lo = np.stack([prob.low_pa[pair[rows, free]], np.zeros(m)], axis=1)
    hi = np.stack([np.full(m, prob.high_pa), np.full(m, tscale)], axis=1)
    q0 = np.stack([q_free0, t0 * tscale], axis=1)

    def fun(qr, sub):
        qq = np.empty((len(qr), 2))
        r = np.arange(len(qr))
        qq[r, sat[sub]] = prob.high_pa
        qq[r, free[sub]] = qr[:, 0]
        tips = prob.tips(_pressures(pair[sub], qq))
        return tips[:, :2] - v[sub] * (qr[:, 1] / tscale)[:, None], tips

    q, rn, conv, iters, tips, pinned = newton2(fun, q0, lo, hi)
    qq = np.empty((m, 2))
    qq[rows, sat] = prob.high_pa
    qq[rows, free] = q[:, 0]
    t = q[:, 1] / tscale
    return qq, t, rn, conv, iters, tips, pinned


def _single(prob: ModelProblem, v, muscle, p0):
    """One muscle alone, the point of its ray nearest the target (or off)."""
    m = len(v)
    e = prob.units[muscle]
    aim = np.einsum("ij,ij->i", v, e)

    def fun(x, sub):
        p = np.zeros((len(x), 3))
        p[np.arange(len(x)), muscle[sub]] = x
        tips = prob.tips(p)
        return np.einsum("ij,ij->i", tips[:, :2], e[sub]) - aim[sub], tips

    lo = prob.low_pa[muscle]
    x, _, iters, tips = _newton1(fun, np.clip(p0, lo, prob.high_pa), lo,
                                 np.full(m, prob.high_pa))
    p = np.zeros((m, 3))
    p[np.arange(m), muscle] = x
    return p, tips, iters


def solve_model(prob: ModelProblem, v: np.ndarray, sector: np.ndarray, q0: np.ndarray,
                far: np.ndarray, sat0: np.ndarray, t0: np.ndarray) -> ModelAnswer:
    """Solve every row's target with its sector's pair.

    Args:
        v: (M, 2) targets, m.
        sector: (M,) sector index per row.
        q0: (M, 2) starting pressures of the pair (the paper's answer), Pa.
        far: (M,) rows well outside the hexagon: start with the ray solve.
        sat0: (M,) which of the pair (0, 1) the paper's answer saturates.
        t0: (M,) the paper's clamp fraction (1 inside the hexagon).
    """
    m = len(v)
    pair = prob.pairs[sector]
    lo = prob.low_pa[pair]
    hi = np.full((m, 2), prob.high_pa)
    out = ModelAnswer(np.zeros((m, 3)), np.zeros((m, 3)), v.copy(), np.zeros(m, bool),
                      np.zeros(m, bool), np.zeros(m, int), np.full(m, np.inf))
    todo = np.ones(m, bool)

    def settle(rows, p, tips, reached, clamped, conv):
        # A target moved by less than the tolerance was reached, not moved.
        moved = np.linalg.norm(reached - v[rows], axis=1) > NEWTON_TOL_M
        clamped = np.asarray(clamped, bool) & moved
        reached = np.where(clamped[:, None], reached, v[rows])
        out.pressures_pa[rows] = p
        out.tips_m[rows] = tips
        out.reached_m[rows] = reached
        out.clamped[rows] = clamped
        out.converged[rows] = conv
        out.residual_m[rows] = np.linalg.norm(tips[:, :2] - reached, axis=1)
        todo[rows] = False

    origin = np.linalg.norm(v, axis=1) == 0.0
    if np.any(origin):
        rows = np.nonzero(origin)[0]
        settle(rows, np.zeros((rows.size, 3)), prob.tips(np.zeros((rows.size, 3))),
               v[rows], np.zeros(rows.size, bool), np.ones(rows.size, bool))

    def boundary(rows, sat, q_free0, t_start):
        """Move rows' targets onto the workspace boundary along the ray; settle those that make it.

        The muscle ``sat`` of the pair is held at the maximum. If the other one
        runs into the maximum too, the crossing is on the other muscle's curve:
        swap and solve again. If it runs into its minimum, the saturated muscle
        alone is the nearest the pair gets.
        """
        for attempt in range(2):
            if rows.size == 0:
                return
            qq, t, _, conv, it, tips_b, pin = _ray(prob, v[rows], pair[rows], sat, q_free0,
                                                    t_start)
            out.iterations[rows] += it
            ok = conv
            settle(rows[ok], _pressures(pair[rows[ok]], qq[ok]), tips_b[ok],
                   v[rows[ok]] * t[ok, None], t[ok] < 1.0, np.ones(int(ok.sum()), bool))
            lone = ~ok & (pin[:, 0] == -1)
            if np.any(lone):
                rl = rows[lone]
                muscle = pair[rl, sat[lone]]
                p = np.zeros((rl.size, 3))
                p[np.arange(rl.size), muscle] = prob.high_pa
                tips_l = prob.tips(p)
                settle(rl, p, tips_l, tips_l[:, :2], np.ones(rl.size, bool),
                       np.ones(rl.size, bool))
            swap = ~ok & (pin[:, 0] == 1)
            if attempt == 1 or not np.any(swap):
                return
            rows, sat = rows[swap], 1 - sat[swap]
            q_free0 = np.full(rows.size, prob.high_pa)
            t_start = t[swap]

    # Targets far outside the hexagon go straight to the boundary along the ray.
    rows = np.nonzero(far & todo)[0]
    if rows.size:
        boundary(rows, sat0[rows], q0[rows, 1 - sat0[rows]], t0[rows])

    # Both muscles on, straight at the target.
    rows = np.nonzero(todo)[0]
    if rows.size == 0:
        return out
    vr, pr = v[rows], pair[rows]

    def direct(q, sub):
        tips = prob.tips(_pressures(pr[sub], q))
        return tips[:, :2] - vr[sub], tips

    q, rn, conv, it, tips, pinned = newton2(direct, q0[rows], lo[rows], hi[rows])
    out.iterations[rows] += it
    settle(rows[conv], _pressures(pr[conv], q[conv]), tips[conv], vr[conv],
           np.zeros(int(conv.sum()), bool), np.ones(int(conv.sum()), bool))

    # A pressure at the maximum: beyond the workspace, along the ray.
    hit_hi = ~conv & np.any(pinned == 1, axis=1) & todo[rows]
    if np.any(hit_hi):
        sub = np.nonzero(hit_hi)[0]
        sat = np.where(pinned[sub, 0] == 1, 0, 1)
        both = (pinned[sub, 0] == 1) & (pinned[sub, 1] == 1)
        sat = np.where(both, sat0[rows[sub]], sat)
        boundary(rows[sub], sat, q[sub, 1 - sat], np.ones(sub.size))

    # A pressure at its minimum: compare with that muscle off.
    hit_lo = ~conv & np.any(pinned == -1, axis=1) & todo[rows]
    if np.any(hit_lo):
        sub = np.nonzero(hit_lo)[0]
        r = rows[sub]
        keep = np.where(pinned[sub, 0] == -1, 1, 0)  # the muscle that stays on
        muscle = pair[r, keep]
        p1, tips1, it1 = _single(prob, v[r], muscle, q[sub, keep])
        out.iterations[r] += it1
        p_two = _pressures(pair[r], q[sub])
        err_two = np.linalg.norm(tips[sub, :2] - v[r], axis=1)
        err_one = np.linalg.norm(tips1[:, :2] - v[r], axis=1)
        use_one = err_one < err_two
        p = np.where(use_one[:, None], p1, p_two)
        tp = np.where(use_one[:, None], tips1, tips[sub])
        # The nearest reachable point is where the tip goes; the target was moved there.
        reached = np.where((np.minimum(err_one, err_two) < NEWTON_TOL_M)[:, None], v[r],
                           tp[:, :2])
        settle(r, p, tp, reached, np.minimum(err_one, err_two) >= NEWTON_TOL_M,
               np.ones(r.size, bool))

    # Whatever is left did not converge: report the best point found, honestly.
    rest = np.nonzero(todo)[0]
    if rest.size:
        sub = np.searchsorted(rows, rest)
        settle(rest, _pressures(pair[rest], q[sub]), tips[sub], v[rest],
               np.zeros(rest.size, bool), np.zeros(rest.size, bool))
    return out


# ---------------------------------------------------------------------- one target
#
# The same three cases as solve_model, for a single target in plain Python on
# the pair tables (PairSurface) with their exact Jacobians: the control loop's
# path, where numpy's per-call cost on arrays of two would dominate. A test
# holds it and the batch path together.

def _gn2(fun, q0, q1, lo0, lo1, hi0, hi1, tol=NEWTON_TOL_M, max_iter=MAX_ITER):
    """Projected Gauss-Newton on two unknowns; fun(q0, q1) -> (r0, r1, a, b, c, d) with
    J = [[a, b], [c, d]]. Returns q0, q1, |r|, converged, evaluations, pinned (p0, p1)."""
    r0, r1, a, b, c, d = fun(q0, q1)
    rn = math.hypot(r0, r1)
    evals = 1
    pin0 = pin1 = 0
    span0, span1 = 1e-9 * (hi0 - lo0), 1e-9 * (hi1 - lo1)
    while rn >= tol and evals < max_iter:
        det = a * d - b * c
        if det != 0.0:
            s0 = -(d * r0 - b * r1) / det
            s1 = -(-c * r0 + a * r1) / det
        else:
            s0 = s1 = 0.0
        held0 = (q0 <= lo0 + span0 and s0 < 0) or (q0 >= hi0 - span0 and s0 > 0)
        held1 = (q1 <= lo1 + span1 and s1 < 0) or (q1 >= hi1 - span1 and s1 > 0)
        pin0 = (-1 if s0 < 0 else 1) if held0 else 0
        pin1 = (-1 if s1 < 0 else 1) if held1 else 0
        if held0 and held1:
            break
        if held0:  # least squares in q1 alone
            n = b * b + d * d
            s0, s1 = 0.0, (-(b * r0 + d * r1) / n if n > 0 else 0.0)
        elif held1:
            n = a * a + c * c
            s0, s1 = (-(a * r0 + c * r1) / n if n > 0 else 0.0), 0.0
        lam = 1.0
        while True:
            n0 = min(max(q0 + lam * s0, lo0), hi0)
            n1 = min(max(q1 + lam * s1, lo1), hi1)
            out = fun(n0, n1)
            evals += 1
            rn_new = math.hypot(out[0], out[1])
            if rn_new < rn or lam < 1e-3 or evals >= max_iter:
                break
            lam *= 0.5
        if rn_new >= rn:
            break  # no descent left: a constrained optimum or a dead end
        moved = abs(n0 - q0) + abs(n1 - q1)
        q0, q1, rn = n0, n1, rn_new
        r0, r1, a, b, c, d = out
        if moved <= 1e-7 * (1.0 + abs(q0) + abs(q1)):
            break
    return q0, q1, rn, rn < tol, evals, (pin0, pin1)


def solve_one(surface, prob: ModelProblem, vx: float, vy: float, sector: int,
              q0: tuple[float, float], far: bool, sat0: int, t0: float):
    """One target, one pair, on the pair tables. Same cases as :func:`solve_model`.

    Returns (pressures (3,) list, tip xy (2,) tuple, reached (2,) tuple, clamped,
    converged, evaluations).
    """
    i, j = (int(k) for k in prob.pairs[sector])
    lo_i, lo_j, hi = float(prob.low_pa[i]), float(prob.low_pa[j]), float(prob.high_pa)
    evals = 0

    def pressures(qi, qj):
        p = [0.0, 0.0, 0.0]
        p[i], p[j] = qi, qj
        return p

    def direct(qi, qj):
        (x, y), ((a, b), (c, d)) = surface.pair_xy_jacobian(sector, qi, qj)
        return (x - vx, y - vy, a, b, c, d)

    def finish(p, x, y, rx, ry, clamped, conv):
        # A target moved by less than the tolerance was reached, not moved.
        if clamped and math.hypot(rx - vx, ry - vy) <= NEWTON_TOL_M:
            clamped, rx, ry = False, vx, vy
        if not clamped:
            rx, ry = vx, vy
        return p, (x, y), (rx, ry), clamped, conv, evals

    def ray(sat, q_free0, t_start):
        nonlocal evals
        free_lo = lo_j if sat == 0 else lo_i

        def fun(qf, ts):
            t = ts / hi
            qi, qj = (hi, qf) if sat == 0 else (qf, hi)
            (x, y), J = surface.pair_xy_jacobian(sector, qi, qj)
            col = 1 if sat == 0 else 0
            return (x - t * vx, y - t * vy, J[0][col], -vx / hi, J[1][col], -vy / hi)

        qf, ts, rn, conv, ev, pins = _gn2(fun, min(max(q_free0, free_lo), hi),
                                          t_start * hi, free_lo, 0.0, hi, hi)
        evals += ev
        return qf, ts / hi, conv, pins

    def boundary(sat, q_free0, t_start):
        for attempt in range(2):
            qf, t, conv, pins = ray(sat, q_free0, t_start)
            if conv:
                qi, qj = (hi, qf) if sat == 0 else (qf, hi)
                (x, y), _ = surface.pair_xy_jacobian(sector, qi, qj)
                return finish(pressures(qi, qj), x, y, t * vx, t * vy, t < 1.0, True)
            if pins[0] == -1:  # the saturated muscle alone
                p = [0.0, 0.0, 0.0]
                m = i if sat == 0 else j
                p[m] = hi
                (x, y), _ = surface.single_xy_slope(m, hi)
                return finish(p, x, y, x, y, True, True)
            if pins[0] != 1 or attempt == 1:
                return None
            sat, q_free0, t_start = 1 - sat, hi, t
        return None

    if far:
        out = boundary(sat0, q0[1 - sat0], t0)
        if out is not None:
            return out
    qi, qj, rn, conv, ev, pins = _gn2(direct, min(max(q0[0], lo_i), hi),
                                      min(max(q0[1], lo_j), hi), lo_i, lo_j, hi, hi)
    evals += ev
    (x, y), _ = surface.pair_xy_jacobian(sector, qi, qj)
    if conv:
        return finish(pressures(qi, qj), x, y, vx, vy, False, True)
    if 1 in pins:
        sat = (0 if pins[0] == 1 else 1) if pins != (1, 1) else sat0
        out = boundary(sat, qj if sat == 0 else qi, 1.0)
        if out is not None:
            return out
    if -1 in pins:
        keep = 1 if pins[0] == -1 else 0
        m = j if keep == 1 else i
        e0, e1 = (float(c) for c in prob.units[m])
        aim = vx * e0 + vy * e1
        lo_m = lo_j if keep == 1 else lo_i
        p1 = min(max(qj if keep == 1 else qi, lo_m), hi)
        for _ in range(MAX_ITER):  # Newton on the tip's position along e_m
            xy, dxy = surface.single_xy_slope(m, p1)
            evals += 1
            f = xy[0] * e0 + xy[1] * e1 - aim
            g = dxy[0] * e0 + dxy[1] * e1
            nxt = min(max(p1 - f / g, lo_m), hi) if g != 0 else p1
            if abs(f) < NEWTON_TOL_M or abs(nxt - p1) < 1e-6:
                break
            p1 = nxt
        xy, _ = surface.single_xy_slope(m, p1)
        err_one = math.hypot(xy[0] - vx, xy[1] - vy)
        err_two = math.hypot(x - vx, y - vy)
        if err_one < err_two:
            p = [0.0, 0.0, 0.0]
            p[m] = p1
            return finish(p, xy[0], xy[1], xy[0], xy[1], err_one >= NEWTON_TOL_M, True)
        return finish(pressures(qi, qj), x, y, x, y, err_two >= NEWTON_TOL_M, True)
    return finish(pressures(qi, qj), x, y, vx, vy, False, False)


def solve_cocontraction(prob: ModelProblem, v: np.ndarray, sectors: np.ndarray,
                        start_pa: np.ndarray):
    """Targets inside the workspace that no pair reaches, with all three muscles on.

    A muscle that already bends the backbone at its minimum working pressure
    leaves a band beside every other muscle's ray (and a disc round the rest
    position) that no pair covers: the second muscle of a pair cannot pull
    less than its minimum, and turning it off puts the tip on the ray. The
    third muscle pulls the other way: held at its minimum working pressure,
    the pair's two pressures are solved again (:func:`newton2` from the
    pair's pressures in ``start_pa`` (M, 3), both within the working range,
    then from the middle of the range: a muscle can be slack a little above
    its lowest working pressure, where Newton's Jacobian has a zero column).
    ``sectors`` (M, S) lists the pairs to try per row in order; a row takes
    the first that reaches its target within ``NEWTON_TOL_M``.

    Returns pressures (M, 3) Pa, tips (M, 3) m, reached (M,) bool, the sector
    used (M,) and the forward evaluations (M,).
    """
    m = len(v)
    sectors = np.asarray(sectors)
    p_out = np.zeros((m, 3))
    tips_out = np.zeros((m, 3))
    reached = np.zeros(m, bool)
    sector_out = sectors[:, 0].copy()
    evals = np.zeros(m, int)
    attempts = [(col, mid) for col in range(sectors.shape[1]) for mid in (False, True)]
    for col, mid in attempts:
        rows = np.nonzero(~reached)[0]
        if rows.size == 0:
            break
        pair = prob.pairs[sectors[rows, col]]
        third = 3 - pair[:, 0] - pair[:, 1]
        held = prob.low_pa[third]

        def fun(q, sub, pair=pair, third=third, held=held, rows=rows):
            p = _pressures(pair[sub], q)
            p[np.arange(len(q)), third[sub]] = held[sub]
            tips = prob.tips(p)
            return tips[:, :2] - v[rows[sub]], tips

        lo = prob.low_pa[pair]
        hi = np.full((rows.size, 2), prob.high_pa)
        q0 = np.stack([start_pa[rows, pair[:, 0]], start_pa[rows, pair[:, 1]]], axis=1)
        if mid:
            q0 = 0.5 * (lo + hi)
        q, rn, _, iters, tips, _ = newton2(fun, np.clip(q0, lo, hi), lo, hi)
        evals[rows] += 3 * iters
        ok = rn < NEWTON_TOL_M
        hit = rows[ok]
        p = _pressures(pair[ok], q[ok])
        p[np.arange(hit.size), third[ok]] = held[ok]
        p_out[hit] = p
        tips_out[hit] = tips[ok]
        reached[hit] = True
        sector_out[hit] = sectors[hit, col]
    return p_out, tips_out, reached, sector_out, evals


def cocontract_one(tip_one, prob: ModelProblem, vx: float, vy: float, sectors, start_pa):
    """:func:`solve_cocontraction` for one target in plain floats.

    ``tip_one(p) -> (x, y, z)`` is the forward model's tip for one triple (the
    rod's table in plain floats); the Jacobian is a forward difference of it;
    the same starts. Returns (pressures (3,) list, tip (3,), sector,
    evaluations), or None when no pair reaches the target.
    """
    hi = float(prob.high_pa)
    evals = 0
    for sector in (int(k) for k in sectors):
        i, j = (int(k) for k in prob.pairs[sector])
        k = 3 - i - j
        held = float(prob.low_pa[k])
        lo_i, lo_j = float(prob.low_pa[i]), float(prob.low_pa[j])

        def tip(qi, qj, i=i, j=j, k=k, held=held):
            p = [0.0, 0.0, 0.0]
            p[i], p[j], p[k] = qi, qj, held
            return tip_one(p)

        def fun(qi, qj, tip=tip):
            nonlocal evals
            evals += 3
            x, y, _ = tip(qi, qj)
            hi_ = -FD_STEP_PA if qi + FD_STEP_PA > hi else FD_STEP_PA
            hj_ = -FD_STEP_PA if qj + FD_STEP_PA > hi else FD_STEP_PA
            xi, yi, _ = tip(qi + hi_, qj)
            xj, yj, _ = tip(qi, qj + hj_)
            return (x - vx, y - vy, (xi - x) / hi_, (xj - x) / hj_, (yi - y) / hi_,
                    (yj - y) / hj_)

        starts = ((min(max(float(start_pa[i]), lo_i), hi), min(max(float(start_pa[j]), lo_j), hi)),
                  (0.5 * (lo_i + hi), 0.5 * (lo_j + hi)))
        for q0i, q0j in starts:
            qi, qj, _, conv, _, _ = _gn2(fun, q0i, q0j, lo_i, lo_j, hi, hi)
            if conv:
                p = [0.0, 0.0, 0.0]
                p[i], p[j], p[k] = qi, qj, held
                return p, tuple(tip(qi, qj)), sector, evals
    return None

