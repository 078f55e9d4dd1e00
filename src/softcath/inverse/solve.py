"""Inverse kinematics: a point of the front view in, three muscle pressures out (section 5).

Two methods behind one call, :meth:`IKSolver.solve` (or :func:`solve_ik`):

``"paper"``
    Section 5.1 as published: find the sector of the target (section 5.2's
    test), move it onto the hexagon along the line to the origin if it is
    outside (Fig. 25), split it into deflections ``a_i``, ``a_j`` along the
    sector's two muscle directions (eq. 18), and read each muscle's pressure
    from its look-up table (:mod:`softcath.inverse.table`). It adds two
    single-muscle deflections, which forward kinematics does not: the paper
    measured about 9 degrees of error at the farthest reach (section 5.2).

``"model"``
    Beyond the paper (section 5.2 suggests it): find the pressures whose
    forward-kinematics tip projects onto the target. A projected Newton
    iteration on the two pressures of the target's sector, warm-started from
    the paper's answer, with a finite-difference Jacobian evaluated as one
    batched forward-kinematics call per iteration. A target the muscles cannot
    reach is moved, along the line to the origin, to the farthest point they
    can (Fig. 25 applied to the true workspace instead of the hexagon): the
    pressure that saturates stays at the maximum while Newton solves for the
    other pressure and the fraction of the way along the line. Near a sector
    boundary both neighbouring pairs are tried and the one with the least
    total pressure wins.

Pressures always satisfy the design's limits: each is 0 (muscle off) or
between the minimum working pressure and the maximum (0 or 137-827 kPa for the
prototype).
"""

from __future__ import annotations

import dataclasses
import math
import threading
from dataclasses import dataclass

import numpy as np

from ..design import EndEffectorDesign
from ..errors import InputError, check_choice, check_finite
from .cache import design_key
from .forward import ForwardModel, KinematicsForward
from .hexagon import (
    SECTOR_NAMES,
    SECTOR_PAIRS,
    Decomposition,
    ProjectedWorkspace,
    clamp_reference,
    decompose_reference,
    sector_of_reference,
)
from .model import (
    NEWTON_TOL_M,
    ModelProblem,
    cocontract_one,
    solve_cocontraction,
    solve_model,
    solve_one,
)
from .surrogate import SURFACE_NODES, PairSurface, load_or_build_surface
from .table import DEFAULT_SAMPLES, TableSet, load_or_build_tables

__all__ = ["METHODS", "PREDICTIONS", "IKResult", "IKSolver", "get_solver", "solve_ik",
           "NEWTON_TOL_M"]

#: The inverse-kinematics methods, in the order the command line lists them.
METHODS = ("model", "paper")
#: What IKSolver.solve(predict=...) puts in predicted_tip_m.
PREDICTIONS = ("model", "tables", "none")

#: Targets this far outside the hexagon (max a_i/A_i) start on the workspace boundary.
_FAR_SCALE = 1.05
#: Targets within this angle of a sector boundary also try the neighbouring pair.
_BOUNDARY_MARGIN_RAD = math.radians(2.0)


@dataclass(frozen=True)
class IKResult:
    """Pressures for a target, and what forward kinematics predicts they do.

    For one target the arrays are (2,)/(3,) and the flags plain values; for N
    targets they gain a leading axis N.

    Attributes:
        method: ``"paper"`` or ``"model"``.
        target_m: the target as asked, (x, y) m.
        reached_m: the point aimed at: the target, or where it was moved to
            on the workspace's boundary along the line to the origin (Fig. 25);
            the paper's method aims at the hexagon, the model-based one at the
            forward model's workspace.
        clamped: True where the target was outside and was moved.
        sector: index of the muscle pair used, 0: R-G, 1: G-B, 2: B-R.
        pressures_pa: (R, G, B) set-points, Pa, each 0 or within the design's
            working range.
        predicted_tip_m: the tip at those pressures, (x, y, z) m: forward
            kinematics itself, or its pair tables, or None (``predicted_with``).
        converged: the model-based solver met its tolerance (always True for
            the paper's closed-form method).
        iterations: forward evaluations the model-based solver used (0 for the
            paper's method).
        residual_m: distance in the front view between the predicted tip and
            ``reached_m``, m (for ``predict="none"``, the model-based solver's
            own residual on its tables; NaN for the paper's method).
        predicted_with: ``"model"`` (``solve_pose`` or the forward model given),
            ``"tables"`` (the pair tables, :mod:`softcath.inverse.surrogate`) or
            ``"none"``; a co-contracted row's tip is always the forward
            model's (the pair tables hold two muscles at most).
        cocontracted: True where the target lay in a band no pair reaches
            (beside a muscle's ray, or round the rest position) and all three
            muscles are on: the pair of ``sector`` and the third at its lowest
            working pressure (:func:`softcath.inverse.model.solve_cocontraction`;
            backbone models other than the paper's scheme, which inverts pairs).
    """

    method: str
    target_m: np.ndarray
    reached_m: np.ndarray
    clamped: np.ndarray | bool
    sector: np.ndarray | int
    pressures_pa: np.ndarray
    predicted_tip_m: np.ndarray | None
    converged: np.ndarray | bool
    iterations: np.ndarray | int
    residual_m: np.ndarray | float
    predicted_with: str = "model"
    cocontracted: np.ndarray | bool = False

    @property
    def sector_name(self):
        """``"R-G"``, ``"G-B"`` or ``"B-R"`` (a list of them for a batch)."""
        s = np.asarray(self.sector)
        if s.ndim == 0:
            return SECTOR_NAMES[int(s)]
        return [SECTOR_NAMES[int(k)] for k in s]


def _as_targets(target_m) -> tuple[np.ndarray, bool]:
    v = check_finite("target", target_m, "m")
    if v.ndim == 1 and v.shape == (2,):
        return v[None, :], True
    if v.ndim == 2 and v.shape[1] == 2:
        return v, False
    raise InputError(f"a target is (x, y) in mm; got an array of shape {v.shape}")


class IKSolver:
    """Inverse kinematics for one design: its workspace, tables and forward model.

    Building one samples forward kinematics once per muscle (the look-up
    tables) and on each pair's pressure square (the pair tables of
    :mod:`softcath.inverse.surrogate`), or reads both from the disk cache;
    afterwards :meth:`solve` is fast.

    Args:
        design: the end-effector.
        forward: the forward model to invert (default: :class:`KinematicsForward`).
        samples: pressure samples per muscle in the look-up tables.
        nodes: nodes per axis of each pair table.
        use_cache: read and write the tables in the user's cache directory.

    Attributes:
        surface_check: how well the pair tables follow the forward model, measured
            when they were built: ``max_error_m`` (front view, at random pair
            pressures) and ``nodes_not_converged``.
    """

    def __init__(self, design: EndEffectorDesign, forward: ForwardModel | None = None, *,
                 samples: int = DEFAULT_SAMPLES, nodes: int = SURFACE_NODES,
                 use_cache: bool = True) -> None:
        self.design = design
        self.forward = forward if forward is not None else KinematicsForward(design)
        self.tables: TableSet = load_or_build_tables(design, self.forward, samples=samples,
                                                     use_cache=use_cache)
        self.workspace = ProjectedWorkspace(self.tables.reach_m, self.tables.directions_rad)
        self.surface: PairSurface
        self.surface, self.surface_check = load_or_build_surface(
            design, self.forward, self.tables, nodes=nodes, use_cache=use_cache)
        self._lo = np.array([t.first_pressure_pa for t in self.tables.tables])
        self._hi = float(design.max_pressure)
        first = np.array([p[0] for p in SECTOR_PAIRS])
        second = np.array([p[1] for p in SECTOR_PAIRS])
        self._pair_idx = np.stack([first, second], axis=1)  # (3, 2)
        # Newton runs on the pair tables; polishing runs on the model itself.
        self._on_tables = ModelProblem(self.surface.tips, self._lo, self._hi,
                                       self.workspace.units, self._pair_idx)
        self._on_model = ModelProblem(self.forward.tips, self._lo, self._hi,
                                      self.workspace.units, self._pair_idx)
        # Three muscles on for a pair's bands: on the rod (and any backbone model but the
        # paper's). The paper's scheme inverts pairs (section 5), and its three-muscle
        # pose is a solve of milliseconds: one band target cost 21 ms median, up to
        # 0.6 s, against 1.3 ms on the rod's table.
        self._cocontraction = getattr(self.forward, "model", "paper") != "paper"
        one = getattr(self.forward, "tip_one", None)
        self._tip_one = one if one is not None else (
            lambda p: tuple(float(c) for c in self.forward.tips(np.asarray(p).reshape(1, 3))[0]))
        # Plain-float copies for the one-target paths.
        self._mat = [tuple(float(c) for c in m.ravel()) for m in self.workspace._matrix]
        self._reach = [tuple(float(c) for c in r) for r in self.workspace._reach_pairs]
        self._alpha = [float(a) for a in self.workspace.directions_rad]

    # ------------------------------------------------------------------ public

    def solve(self, target_m, method: str = "model", *, predict: str = "model",
              polish: bool = False) -> IKResult:
        """Pressures that put the tip at ``target_m`` ((2,) or (N, 2), m, front view).

        Args:
            method: ``"model"`` or ``"paper"`` (module docstring).
            predict: what ``predicted_tip_m`` holds: ``"model"`` forward
                kinematics itself at the answer; ``"tables"`` the pair tables'
                value (within their accuracy, docs/inverse.md; next to free);
                ``"none"`` nothing (None), the fastest.
            polish: model-based method only: after Newton on the pair tables,
                continue Newton on the forward model itself (tolerance
                ``NEWTON_TOL_M`` on the model instead of on its tables).
        """
        check_choice("method", method, METHODS)
        check_choice("predict", predict, PREDICTIONS)
        v, single = _as_targets(target_m)
        if single and not polish:
            one = self._paper_one if method == "paper" else self._model_one
            res = one(float(v[0, 0]), float(v[0, 1]), predict == "tables")
            if method == "model" and res.clamped and self._cocontraction:
                res = self._cocontract_one(res, predict != "none")
        else:
            if method == "paper":
                res = self._paper(v)
            else:
                res = self._model(v, self._on_tables)
                start = res.pressures_pa
                if polish:
                    res = self._polish(v, res)
                # From the tables' pair answer either way: polishing may end a band
                # target on a ray, where a muscle off gives Newton no slope to climb.
                res = self._cocontract(v, res, start)
            if single:
                res = _squeeze(res)
            if predict == "none":
                # The model-based method keeps Newton's residual on its tables.
                residual = res.residual_m if method == "model" else np.nan * res.residual_m
                res = dataclasses.replace(res, predicted_tip_m=None, predicted_with="none",
                                          residual_m=residual)
        if predict == "model" and res.predicted_with != "model":
            tip = self.forward.tips(np.reshape(res.pressures_pa, (-1, 3)))
            if single:
                tip = tip[0]
            res = dataclasses.replace(
                res, predicted_tip_m=tip, predicted_with="model",
                residual_m=np.linalg.norm(tip[..., :2] - res.reached_m, axis=-1))
        return res

    def stick_scale_m(self) -> float:
        """Metres per thumb-stick unit (section 5.2)."""
        return self.workspace.stick_scale_m()

    # ------------------------------------------------------------------ paper

    def _paper_pressures(self, v: np.ndarray):
        dec = self.workspace.decompose(v)
        a = dec.deflections_m
        p = np.empty_like(a)
        for i, table in enumerate(self.tables.tables):
            p[:, i] = table.pressure(a[:, i])
        return dec, p

    def _paper(self, v: np.ndarray) -> IKResult:
        dec, p = self._paper_pressures(v)
        tip = self.surface.tips(p)
        n = len(v)
        return IKResult("paper", v, dec.reached_m, dec.clamped, dec.sector, p, tip,
                        np.ones(n, bool), np.zeros(n, int),
                        np.linalg.norm(tip[:, :2] - dec.reached_m, axis=1), "tables")

    def _decompose_one(self, x: float, y: float):
        """Sector test, eq. (18) and Fig. 25 for one target in plain floats."""
        best = -math.inf
        k = 0
        c0 = c1 = 0.0
        for s, (m0, m1, m2, m3) in enumerate(self._mat):
            a0 = m0 * x + m1 * y
            a1 = m2 * x + m3 * y
            low = a0 if a0 < a1 else a1
            if low > best:
                best, k, c0, c1 = low, s, a0, a1
        c0 = c0 if c0 > 0.0 else 0.0
        c1 = c1 if c1 > 0.0 else 0.0
        r0, r1 = self._reach[k]
        scale = max(c0 / r0, c1 / r1)
        clamped = scale > 1.0 + 1e-12
        if clamped:
            return k, c0 / scale, c1 / scale, scale, True, x / scale, y / scale
        return k, c0, c1, scale, False, x, y

    def _paper_one(self, x: float, y: float, want_tip: bool = True) -> IKResult:
        k, a0, a1, _, clamped, rx, ry = self._decompose_one(x, y)
        i, j = SECTOR_PAIRS[k]
        p = np.zeros(3)
        p[i] = self.tables.tables[i].pressure_one(a0)
        p[j] = self.tables.tables[j].pressure_one(a1)
        reached = np.array([rx, ry])
        if not want_tip:
            return IKResult("paper", np.array([x, y]), reached, clamped, k, p, None, True, 0,
                            math.nan, "none")
        tip = self.surface.tip_one(p)
        return IKResult("paper", np.array([x, y]), reached, clamped, k, p, tip, True, 0,
                        math.hypot(tip[0] - rx, tip[1] - ry), "tables")

    def paper_reference(self, target_m) -> tuple[int, np.ndarray, np.ndarray, bool]:
        """The paper's method for one target, step by step as section 5 words it.

        Returns (sector, reached (2,) m, pressures (3,) Pa, clamped): the sector
        by the angle test, the clamp by intersecting the hexagon's edges, eq. (18)
        as printed, and a bisection search in each table.
        """
        v = np.asarray(check_finite("target", target_m, "m"), dtype=float).reshape(2)
        ws = self.workspace
        k = sector_of_reference(v, ws.directions_rad)
        reached, clamped = clamp_reference(v, ws.reach_m, ws.directions_rad)
        i, j = SECTOR_PAIRS[k]
        a_i, a_j = decompose_reference(reached, ws.directions_rad[i], ws.directions_rad[j])
        p = np.zeros(3)
        p[i] = self.tables.tables[i].pressure_reference(a_i)
        p[j] = self.tables.tables[j].pressure_reference(a_j)
        return k, reached, p, clamped

    # ------------------------------------------------------------------ model

    def _model_one(self, x: float, y: float, want_tip: bool = True) -> IKResult:
        """The model-based method for one target, in plain floats on the pair tables."""
        target = np.array([x, y])
        if x == 0.0 and y == 0.0:
            p = np.zeros(3)
            return IKResult("model", target, target.copy(), False, 0, p,
                            self.surface.rest_m.copy() if want_tip else None, True, 0, 0.0,
                            "tables" if want_tip else "none")
        k, a0, a1, scale, paper_clamped, _, _ = self._decompose_one(x, y)
        i, j = SECTOR_PAIRS[k]
        ti, tj = self.tables.tables[i], self.tables.tables[j]
        r0, r1 = self._reach[k]
        sat0 = 0 if a0 / r0 >= a1 / r1 else 1
        q0 = (ti.pressure_one(a0), tj.pressure_one(a1))
        best = solve_one(self.surface, self._on_tables, x, y, k, q0, scale > _FAR_SCALE, sat0,
                         1.0 / max(scale, 1.0))
        sector, evals = k, best[5]
        ang = math.atan2(y, x)
        d_i = abs(math.remainder(ang - self._alpha[i], 2 * math.pi))
        d_j = abs(math.remainder(ang - self._alpha[j], 2 * math.pi))
        p, xy, reached, clamped, conv, _ = best
        if min(d_i, d_j) < _BOUNDARY_MARGIN_RAD or not conv or (clamped and not paper_clamped):
            # The neighbour across the nearer boundary, started where this pair's
            # shared muscle is and the other at its lowest working pressure.
            other = (k + 2) % 3 if d_i < d_j else (k + 1) % 3
            oi, oj = SECTOR_PAIRS[other]
            q0o = (max(p[oi], float(self._lo[oi])), max(p[oj], float(self._lo[oj])))
            alt = solve_one(self.surface, self._on_tables, x, y, other, q0o, False, 0, 1.0)
            evals += alt[5]
            err_p = math.hypot(xy[0] - x, xy[1] - y)
            err_o = math.hypot(alt[1][0] - x, alt[1][1] - y)
            tie = abs(err_o - err_p) <= NEWTON_TOL_M
            if alt[4] and (err_o < err_p - NEWTON_TOL_M or (tie and sum(alt[0]) < sum(p))):
                p, xy, reached, clamped, conv, _ = alt
                sector = other
        p = np.array(p)
        reached = np.array(reached)
        if not want_tip:
            # Newton's own residual, on the pair tables.
            return IKResult("model", target, reached, bool(clamped), sector, p, None,
                            bool(conv), int(evals),
                            math.hypot(xy[0] - reached[0], xy[1] - reached[1]), "none")
        tip = self.surface.tip_one(p)
        return IKResult("model", target, reached, bool(clamped), sector, p, tip, bool(conv),
                        int(evals), math.hypot(tip[0] - reached[0], tip[1] - reached[1]),
                        "tables")

    def _polish(self, v: np.ndarray, first: IKResult) -> IKResult:
        """Continue the model-based answer on the forward model itself, same pairs."""
        sector = np.asarray(first.sector).copy()
        pair = self._pair_idx[sector]
        rows = np.arange(len(v))
        p = first.pressures_pa
        q0 = np.stack([p[rows, pair[:, 0]], p[rows, pair[:, 1]]], axis=1)
        norm = np.linalg.norm(v, axis=1)
        t0 = np.where(norm > 0, np.linalg.norm(first.reached_m, axis=1)
                      / np.where(norm > 0, norm, 1.0), 1.0)
        # Where the table answer was moved onto the outer boundary (along the line to
        # the origin, t < 1), start there on the ray. A target moved sideways instead
        # (between a muscle's ray and its minimum-pressure curve) is not beyond reach:
        # the ray solve would carry it out to the maximum pressure.
        far = np.asarray(first.clamped, bool) & _moved_inward(first.reached_m, v)
        sat0 = np.argmax(q0, axis=1)
        ans = solve_model(self._on_model, v, sector, q0, far, sat0, t0)
        # Polishing must not lose what the tables found: where the model's own tip at
        # the tables' answer is nearer the target, that answer stays (Newton on the
        # model can stop at a worse bound than the one it started beside).
        before = self.forward.tips(first.pressures_pa)
        keep = (np.linalg.norm(before[:, :2] - v, axis=1)
                < np.linalg.norm(ans.tips_m[:, :2] - v, axis=1) - NEWTON_TOL_M)
        if np.any(keep):
            first_reached = np.asarray(first.reached_m, float)
            ans.pressures_pa[keep] = first.pressures_pa[keep]
            ans.tips_m[keep] = before[keep]
            ans.reached_m[keep] = first_reached[keep]
            ans.clamped[keep] = np.asarray(first.clamped, bool)[keep]
            ans.converged[keep] = np.asarray(first.converged, bool)[keep]
            ans.residual_m[keep] = np.linalg.norm(before[keep, :2] - first_reached[keep], axis=1)
        return IKResult("model", v, ans.reached_m, ans.clamped, sector, ans.pressures_pa,
                        ans.tips_m, ans.converged, first.iterations + ans.iterations,
                        ans.residual_m, "model")

    def _model(self, v: np.ndarray, prob: ModelProblem) -> IKResult:
        dec, p0 = self._paper_pressures(v)
        lo = self._lo
        sector = dec.sector.copy()
        ans, iters = self._model_pair(prob, v, sector, dec, p0)
        # Near a sector boundary, or where the pair fell short, the neighbouring
        # pair may do better: the one that lands nearer the target wins, and of
        # two that both land on it, the one with the smaller total pressure.
        d_i, d_j = _ray_angles(v, self._pair_idx[sector], self.workspace.directions_rad)
        retry = ((np.minimum(d_i, d_j) < _BOUNDARY_MARGIN_RAD) | ~ans.converged
                 | (ans.clamped & ~dec.clamped)) & (np.linalg.norm(v, axis=1) > 0)
        if np.any(retry):
            idx = np.nonzero(retry)[0]
            other = _across_nearer_ray(sector[idx], d_i[idx], d_j[idx])
            pair_o = self._pair_idx[other]
            p0o = np.zeros((idx.size, 3))
            rows = np.arange(idx.size)
            p0o[rows, pair_o[:, 0]] = np.maximum(p0[idx, pair_o[:, 0]], lo[pair_o[:, 0]])
            p0o[rows, pair_o[:, 1]] = np.maximum(p0[idx, pair_o[:, 1]], lo[pair_o[:, 1]])
            sub_dec = _subset(dec, idx)
            ans_o, it_o = self._model_pair(prob, v[idx], other, sub_dec, p0o, far_ok=False)
            err_p = np.linalg.norm(ans.tips_m[idx, :2] - v[idx], axis=1)
            err_o = np.linalg.norm(ans_o.tips_m[:, :2] - v[idx], axis=1)
            tot_p = ans.pressures_pa[idx].sum(axis=1)
            tot_o = ans_o.pressures_pa.sum(axis=1)
            tie = np.abs(err_o - err_p) <= NEWTON_TOL_M
            take = ans_o.converged & ((err_o < err_p - NEWTON_TOL_M) | (tie & (tot_o < tot_p)))
            ans.take(idx, ans_o, take)
            sector[idx[take]] = other[take]
            iters[idx] += it_o
        return IKResult("model", v, ans.reached_m, ans.clamped, sector, ans.pressures_pa,
                        ans.tips_m, ans.converged, iters, ans.residual_m,
                        "model" if prob is self._on_model else "tables")

    def _cocontract(self, v: np.ndarray, res: IKResult, start_pa: np.ndarray) -> IKResult:
        """Rows moved sideways (a pair's band, not beyond reach) solved with three muscles.

        A target beyond the workspace was moved along the line to the origin
        (``reached = t v``, t < 1) and stays so; one moved any other way lies in
        a band no pair covers and is tried with all three muscles on, on the
        forward model (its own sector first, then the two others), each from the
        pair's pressures in ``start_pa`` (N, 3).
        """
        flags = np.zeros(len(v), bool)
        reached = np.asarray(res.reached_m, float)
        band = (np.asarray(res.clamped, bool) & ~_moved_inward(reached, v)
                & (np.linalg.norm(v, axis=1) > 0))
        if not self._cocontraction or not np.any(band):
            return dataclasses.replace(res, cocontracted=flags)
        idx = np.nonzero(band)[0]
        sector = np.asarray(res.sector).copy()
        order = self._cocontraction_order(v[idx], sector[idx])
        p, tips, ok, used, evals = solve_cocontraction(self._on_model, v[idx], order,
                                                       start_pa[idx])
        hit = idx[ok]
        flags[hit] = True
        pressures = res.pressures_pa.copy()
        pressures[hit] = p[ok]
        reached = reached.copy()
        reached[hit] = v[hit]
        clamped = np.asarray(res.clamped, bool).copy()
        clamped[hit] = False
        sector[hit] = used[ok]
        converged = np.asarray(res.converged, bool).copy()
        converged[hit] = True
        iterations = np.asarray(res.iterations).copy()
        iterations[idx] += evals
        predicted = res.predicted_tip_m
        residual = np.asarray(res.residual_m, float).copy()
        if predicted is not None:
            predicted = np.array(predicted, float)
            predicted[hit] = tips[ok]
        residual[hit] = np.linalg.norm(tips[ok, :2] - v[hit], axis=1)
        return IKResult(res.method, res.target_m, reached, clamped, sector, pressures, predicted,
                        converged, iterations, residual, res.predicted_with, flags)

    def _cocontraction_order(self, v: np.ndarray, sector: np.ndarray) -> np.ndarray:
        """The pairs to try with the third muscle on, (M, 3): the target's own pair (it
        reaches most band targets), then the one across the nearer ray, then the last."""
        d_i, d_j = _ray_angles(v, self._pair_idx[sector], self.workspace.directions_rad)
        across = _across_nearer_ray(sector, d_i, d_j)
        return np.stack([sector, across, 3 - across - sector], axis=1)

    def _cocontract_one(self, res: IKResult, want_tip: bool) -> IKResult:
        """One target's :meth:`_cocontract`, in plain floats on the forward model's tip."""
        x, y = (float(c) for c in res.target_m)
        v = np.array([[x, y]])
        if (x == 0.0 and y == 0.0) or _moved_inward(res.reached_m, v)[0]:
            return res   # beyond the workspace: moved along the line to the origin
        order = self._cocontraction_order(v, np.array([int(res.sector)]))[0]
        found = cocontract_one(self._tip_one, self._on_model, x, y, order, res.pressures_pa)
        if found is None:
            return res
        p, tip, sector, evals = found
        target = np.array([x, y])
        return IKResult("model", target, target.copy(), False, sector, np.array(p),
                        np.array(tip) if want_tip else None, True, int(res.iterations) + evals,
                        math.hypot(tip[0] - x, tip[1] - y), "model" if want_tip else "none",
                        True)

    def _model_pair(self, prob, v, sector, dec, p0, far_ok: bool = True):
        pair = self._pair_idx[sector]
        rows = np.arange(len(v))
        q0 = np.stack([p0[rows, pair[:, 0]], p0[rows, pair[:, 1]]], axis=1)
        a = np.stack([dec.deflections_m[rows, pair[:, 0]] / self.workspace.reach_m[pair[:, 0]],
                      dec.deflections_m[rows, pair[:, 1]] / self.workspace.reach_m[pair[:, 1]]],
                     axis=1)
        sat0 = np.argmax(a, axis=1)
        far = (dec.scale > _FAR_SCALE) if far_ok else np.zeros(len(v), bool)
        t0 = 1.0 / np.maximum(dec.scale, 1.0)
        ans = solve_model(prob, v, sector, q0, far, sat0, t0)
        return ans, ans.iterations.copy()


def _moved_inward(reached, v: np.ndarray) -> np.ndarray:
    """Rows (N,) whose target ``v`` (N, 2) was moved onto the workspace's outer edge: to
    ``reached = t v`` with t < 1, along the line to the origin (Fig. 25), not sideways."""
    r = np.asarray(reached, float).reshape(-1, 2)
    vv = np.sum(v * v, axis=1)
    cross = r[:, 0] * v[:, 1] - r[:, 1] * v[:, 0]
    along = np.abs(cross) <= 1e-9 * np.maximum(vv, 1e-24)
    return along & (np.sum(r * r, axis=1) < vv)


def _ray_angles(v: np.ndarray, pair: np.ndarray, alpha: np.ndarray):
    """Angles (rad) from each target ``v`` (N, 2) to the rays of its pair's two muscles."""
    ang = np.arctan2(v[:, 1], v[:, 0])
    return (np.abs(np.angle(np.exp(1j * (ang - alpha[pair[:, 0]])))),
            np.abs(np.angle(np.exp(1j * (ang - alpha[pair[:, 1]])))))


def _across_nearer_ray(sector: np.ndarray, d_i: np.ndarray, d_j: np.ndarray) -> np.ndarray:
    """The neighbouring sector across the nearer of the pair's rays: S_{k-1} shares e_i
    with S_k, S_{k+1} shares e_j."""
    return np.where(d_i < d_j, (sector + 2) % 3, (sector + 1) % 3)


def _subset(dec: Decomposition, idx: np.ndarray) -> Decomposition:
    return Decomposition(dec.target_m[idx], dec.reached_m[idx], dec.sector[idx],
                         dec.deflections_m[idx], dec.clamped[idx], dec.scale[idx])


def _squeeze(res: IKResult) -> IKResult:
    def first(x):
        if x is None:
            return None
        x = np.asarray(x)
        return x[0] if x.ndim > 1 else x[0].item()

    return IKResult(res.method, res.target_m[0], res.reached_m[0], bool(first(res.clamped)),
                    int(first(res.sector)), res.pressures_pa[0],
                    None if res.predicted_tip_m is None else res.predicted_tip_m[0],
                    bool(first(res.converged)), int(first(res.iterations)),
                    float(first(res.residual_m)), res.predicted_with,
                    bool(first(res.cocontracted)))


_SOLVERS: dict[str, IKSolver] = {}
_SOLVERS_LOCK = threading.Lock()


def get_solver(design: EndEffectorDesign, model: str = "paper") -> IKSolver:
    """The :class:`IKSolver` of ``design`` inverting the backbone ``model`` (``"paper"`` or
    ``"rod"``, :mod:`softcath.kinematics.models`), built once per process."""
    key = design_key(design) if model == "paper" else design_key(design, model=model)
    with _SOLVERS_LOCK:
        solver = _SOLVERS.get(key)
        if solver is None:
            forward = None if model == "paper" else KinematicsForward(design, model=model)
            solver = IKSolver(design, forward)
            _SOLVERS[key] = solver
        return solver


def solve_ik(design: EndEffectorDesign, target_m, method: str = "model", *,
             predict: str = "model", model: str = "paper") -> IKResult:
    """Pressures (Pa) that put the tip of ``design`` at ``target_m`` (m, front view).

    See :class:`IKSolver` and the module docstring for the two methods;
    ``model`` is the backbone model inverted (:func:`get_solver`).
    """
    return get_solver(design, model).solve(target_m, method, predict=predict)
