"""Forward kinematics of each muscle pair as a smooth table, for Newton in microseconds.

The model-based inverse (:mod:`softcath.inverse.model`) evaluates forward
kinematics several times per target, with derivatives. ``solve_pose`` is the
model, but Newton on it costs 2-3 ms a target (three scalar calls of
0.12-0.18 ms per iteration, docs/performance.md),
more than a 500 Hz tick's 2 ms and 40-60 times Newton on these tables. The
pressures of a pair, though, live on a small square ``[p_lo, p_max]^2``
over which the tip moves smoothly. :class:`PairSurface` samples the tip there
once per design (``K x K`` poses per pair, one batched ``solve_pose`` call;
cached on disk with the look-up tables) and interpolates it with bicubic
Hermite patches whose node derivatives come from an interpolating cubic spline
(:class:`scipy.interpolate.RectBivariateSpline`): C1 across cells, fourth
order in the grid spacing, and with exact derivatives for Newton's Jacobian.
One muscle alone is a cubic spline of the same samples the look-up tables use.

This is the paper's own idea (section 5.1 reads pressures from a table made
by forward kinematics) carried from one muscle to two. How closely the table
follows ``solve_pose`` is measured, not assumed: :meth:`PairSurface.max_error_m`
compares it with fresh forward kinematics between the nodes (docs/inverse.md
gives the figure), and the model-based method can polish its answer on the
model itself (``IKSolver.solve(..., polish=True)``).
"""

from __future__ import annotations

from bisect import bisect_right
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicSpline, RectBivariateSpline

from ..design import EndEffectorDesign
from ..errors import InputError
from . import cache as _cache
from .forward import tips_and_convergence
from .hexagon import SECTOR_PAIRS

__all__ = ["PairSurface", "SURFACE_NODES", "SURFACE_VERSION", "load_or_build_surface"]

#: Bump when the layout or the sampling of the cached pair tables changes.
SURFACE_VERSION = 1

#: Nodes per axis of each pair's table (33: 21.6 kPa apart for the prototype).
SURFACE_NODES = 33

# Bicubic Hermite basis: p(t) = [1 t t^2 t^3] M [f0 f1 h f'0 h f'1]^T.
_M = np.array([[1.0, 0.0, 0.0, 0.0],
               [0.0, 0.0, 1.0, 0.0],
               [-3.0, 3.0, -2.0, -1.0],
               [2.0, -2.0, 1.0, 1.0]])


def _patches(gi: np.ndarray, gj: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Per-cell bicubic coefficients (K-1, K-1, 4, 4) of one output sampled on gi x gj."""
    spline = RectBivariateSpline(gi, gj, values, kx=3, ky=3, s=0)
    X, Y = np.meshgrid(gi, gj, indexing="ij")
    hx, hy = gi[1] - gi[0], gj[1] - gj[0]
    f = values
    fx = spline.ev(X, Y, dx=1) * hx
    fy = spline.ev(X, Y, dy=1) * hy
    fxy = spline.ev(X, Y, dx=1, dy=1) * hx * hy
    n0, n1 = values.shape[0] - 1, values.shape[1] - 1
    G = np.empty((n0, n1, 4, 4))
    G[:, :, 0, 0], G[:, :, 0, 1] = f[:-1, :-1], f[:-1, 1:]
    G[:, :, 1, 0], G[:, :, 1, 1] = f[1:, :-1], f[1:, 1:]
    G[:, :, 0, 2], G[:, :, 0, 3] = fy[:-1, :-1], fy[:-1, 1:]
    G[:, :, 1, 2], G[:, :, 1, 3] = fy[1:, :-1], fy[1:, 1:]
    G[:, :, 2, 0], G[:, :, 2, 1] = fx[:-1, :-1], fx[:-1, 1:]
    G[:, :, 3, 0], G[:, :, 3, 1] = fx[1:, :-1], fx[1:, 1:]
    G[:, :, 2, 2], G[:, :, 2, 3] = fxy[:-1, :-1], fxy[:-1, 1:]
    G[:, :, 3, 2], G[:, :, 3, 3] = fxy[1:, :-1], fxy[1:, 1:]
    return np.einsum("ab,xybc,dc->xyad", _M, G, _M)


@dataclass(frozen=True)
class PairSurface:
    """Bicubic tables of the tip (x, y, z) over each pair's pressures, and single-muscle splines.

    Attributes:
        low_pa: (3,) lower end of each muscle's table, Pa (its first working pressure).
        high_pa: upper end, Pa (the design's maximum).
        nodes: K, nodes per axis.
        samples_m: (3, K, K, 3) the sampled tips of pairs R-G, G-B, B-R, m.
        single_pa: (S,) pressures of the single-muscle samples, Pa.
        single_m: (3, S, 3) the single-muscle tips, m.
        rest_m: (3,) the tip with every muscle off, m.
    """

    low_pa: np.ndarray
    high_pa: float
    nodes: int
    samples_m: np.ndarray
    single_pa: np.ndarray
    single_m: np.ndarray
    rest_m: np.ndarray

    def __post_init__(self) -> None:
        k = self.nodes
        coef = np.empty((3, k - 1, k - 1, 3, 4, 4))
        step = np.empty((3, 2))
        for s, (i, j) in enumerate(SECTOR_PAIRS):
            gi = np.linspace(self.low_pa[i], self.high_pa, k)
            gj = np.linspace(self.low_pa[j], self.high_pa, k)
            step[s] = gi[1] - gi[0], gj[1] - gj[0]
            for o in range(3):
                coef[s, :, :, o] = _patches(gi, gj, self.samples_m[s, :, :, o])
        lows = np.array([[self.low_pa[i], self.low_pa[j]] for i, j in SECTOR_PAIRS])
        object.__setattr__(self, "_coef", coef)
        # The (x, y) patches as plain lists of 32 floats per cell: the one-point
        # Newton path evaluates them in Python, faster than numpy on 4 x 4 arrays.
        object.__setattr__(self, "_cells_xy",
                           coef[:, :, :, :2].reshape(3, k - 1, k - 1, 32).tolist())
        object.__setattr__(self, "_step", step)
        object.__setattr__(self, "_lows", lows)
        # Plain floats for the one-point paths (numpy scalars are slow arithmetic).
        object.__setattr__(self, "_lows_f", lows.tolist())
        object.__setattr__(self, "_step_f", step.tolist())
        splines = []
        pieces = []
        for m in range(3):  # (x, y, z) of one muscle alone against its pressure
            keep = self.single_pa >= self.low_pa[m] - 1e-9
            sp = CubicSpline(self.single_pa[keep], self.single_m[m, keep], axis=0)
            splines.append(sp)
            # Breakpoints and per-piece coefficients as lists, for the one-value path.
            pieces.append((sp.x.tolist(), np.transpose(sp.c, (1, 2, 0)).tolist()))
        object.__setattr__(self, "_single", tuple(splines))
        object.__setattr__(self, "_pieces", tuple(pieces))

    # ------------------------------------------------------------------ build

    @classmethod
    def sample(cls, tips_fn, low_pa, high_pa: float, single_pa, single_m, rest_m,
               nodes: int = SURFACE_NODES) -> PairSurface:
        """Sample ``tips_fn`` (pressures (N, 3) Pa -> tips (N, 3) m) on each pair's grid."""
        if not isinstance(nodes, (int, np.integer)) or nodes < 4:
            raise InputError(f"nodes = {nodes!r} per axis is too few; allowed >= 4")
        pressures = cls.grid_pressures(low_pa, high_pa, nodes)
        tips = np.asarray(tips_fn(pressures), dtype=float).reshape(3, nodes, nodes, 3)
        return cls(np.asarray(low_pa, float), float(high_pa), int(nodes), tips,
                   np.asarray(single_pa, float), np.asarray(single_m, float),
                   np.asarray(rest_m, float))

    @staticmethod
    def grid_pressures(low_pa, high_pa: float, nodes: int) -> np.ndarray:
        """The (3 K^2, 3) pressure triples of the three pair grids, pair by pair, row-major."""
        out = []
        for i, j in SECTOR_PAIRS:
            gi = np.linspace(low_pa[i], high_pa, nodes)
            gj = np.linspace(low_pa[j], high_pa, nodes)
            P = np.zeros((nodes, nodes, 3))
            P[:, :, i] = gi[:, None]
            P[:, :, j] = gj[None, :]
            out.append(P.reshape(-1, 3))
        return np.concatenate(out)

    # ------------------------------------------------------------------ evaluate

    def _locate(self, sector, q):
        s = np.asarray(sector)
        x = (q - self._lows[s]) / self._step[s]
        cell = np.clip(np.floor(x), 0, self.nodes - 2).astype(int)
        return s, cell, x - cell

    def pair_tips(self, sector, q) -> np.ndarray:
        """Tips (M, 3) for pressures q (M, 2) of each row's pair ``sector`` (M,)."""
        s, cell, t = self._locate(sector, np.asarray(q, float))
        c = self._coef[s, cell[:, 0], cell[:, 1]]  # (M, 3, 4, 4)
        T = np.stack([np.ones_like(t[:, 0]), t[:, 0], t[:, 0] ** 2, t[:, 0] ** 3], axis=1)
        U = np.stack([np.ones_like(t[:, 1]), t[:, 1], t[:, 1] ** 2, t[:, 1] ** 3], axis=1)
        return np.einsum("ma,moab,mb->mo", T, c, U)

    def pair_xy_jacobian(self, sector: int, qi: float, qj: float):
        """One point: (x, y) and the 2x2 Jacobian d(x, y)/d(q_i, q_j), for Newton.

        Plain Python on the cell's coefficients (Horner in u, then in t); about
        60 multiply-adds. :meth:`pair_tips` is the vectorized evaluation and a
        test holds the two together.
        """
        lo = self._lows_f[sector]
        h = self._step_f[sector]
        xi = (qi - lo[0]) / h[0]
        xj = (qj - lo[1]) / h[1]
        a = min(max(int(xi // 1), 0), self.nodes - 2)
        b = min(max(int(xj // 1), 0), self.nodes - 2)
        t, u = xi - a, xj - b
        c = self._cells_xy[sector][a][b]
        out = []
        for o in (0, 16):
            cu = []
            cdu = []
            for m in range(o, o + 16, 4):
                c0, c1, c2, c3 = c[m], c[m + 1], c[m + 2], c[m + 3]
                cu.append(((c3 * u + c2) * u + c1) * u + c0)
                cdu.append((3.0 * c3 * u + 2.0 * c2) * u + c1)
            val = ((cu[3] * t + cu[2]) * t + cu[1]) * t + cu[0]
            d_t = (3.0 * cu[3] * t + 2.0 * cu[2]) * t + cu[1]
            d_u = ((cdu[3] * t + cdu[2]) * t + cdu[1]) * t + cdu[0]
            out.append((val, d_t / h[0], d_u / h[1]))
        (x, xa, xb), (y, ya, yb) = out
        return (x, y), ((xa, xb), (ya, yb))

    def single_tips(self, muscle, p) -> np.ndarray:
        """Tips (..., 3) of ``muscle`` alone at pressures p (>= its low end), m."""
        return self._single[int(muscle)](p)

    def single_xy_slope(self, muscle: int, p: float):
        """One point: the front-view tip (x, y) of ``muscle`` alone and d(x, y)/dp, floats."""
        xs, cs = self._pieces[muscle]
        k = min(max(bisect_right(xs, p) - 1, 0), len(xs) - 2)
        h = p - xs[k]
        out = []
        for c3, c2, c1, c0 in cs[k][:2]:
            out.append((((c3 * h + c2) * h + c1) * h + c0, (3 * c3 * h + 2 * c2) * h + c1))
        return (out[0][0], out[1][0]), (out[0][1], out[1][1])

    def tip_one(self, p) -> np.ndarray:
        """:meth:`tips` for one pressure triple (3,), with as little numpy as possible."""
        p0, p1, p2 = float(p[0]), float(p[1]), float(p[2])
        on = (p0 > 0.0) + (p1 > 0.0) + (p2 > 0.0)
        if on == 0:
            return self.rest_m.copy()
        if on == 1:
            m = 0 if p0 > 0.0 else (1 if p1 > 0.0 else 2)
            pm = (p0, p1, p2)[m]
            xs, cs = self._pieces[m]
            k = min(max(bisect_right(xs, pm) - 1, 0), len(xs) - 2)
            h = pm - xs[k]
            return np.array([((c3 * h + c2) * h + c1) * h + c0 for c3, c2, c1, c0 in cs[k]])
        if on == 3:
            raise InputError("the pair tables cover at most two muscles on at a time")
        sector = 1 if p0 <= 0.0 else (2 if p1 <= 0.0 else 0)
        i, j = SECTOR_PAIRS[sector]
        q = (p0, p1, p2)
        lo = self._lows_f[sector]
        hh = self._step_f[sector]
        xi = (q[i] - lo[0]) / hh[0]
        xj = (q[j] - lo[1]) / hh[1]
        a = min(max(int(xi // 1), 0), self.nodes - 2)
        b = min(max(int(xj // 1), 0), self.nodes - 2)
        t, u = xi - a, xj - b
        c = self._coef[sector, a, b]
        return (c @ np.array([1.0, u, u * u, u * u * u])) @ np.array([1.0, t, t * t, t * t * t])

    def tips(self, pressures_pa) -> np.ndarray:
        """Tips (N, 3) for pressures (N, 3) with at most two muscles on, each off or >= its low.

        The layout of ``solve_pose``'s tips, so that the solver can run on this
        table or on the model alike. Three muscles on are refused.
        """
        p = np.asarray(pressures_pa, dtype=float).reshape(-1, 3)
        on = p > 0
        count = on.sum(axis=1)
        if np.any(count > 2):
            raise InputError("the pair tables cover at most two muscles on at a time")
        out = np.empty((len(p), 3))
        out[count == 0] = self.rest_m
        two = np.nonzero(count == 2)[0]
        if two.size:
            off = np.argmin(on[two], axis=1)  # the muscle that is off names the pair
            sector = np.array([1, 2, 0])[off]  # off R -> G-B, off G -> B-R, off B -> R-G
            first = np.array([i for i, _ in SECTOR_PAIRS])[sector]
            second = np.array([j for _, j in SECTOR_PAIRS])[sector]
            q = np.stack([p[two, first], p[two, second]], axis=1)
            out[two] = self.pair_tips(sector, q)
        one = np.nonzero(count == 1)[0]
        if one.size:
            m = np.argmax(on[one], axis=1)
            for muscle in range(3):
                sel = one[m == muscle]
                if sel.size:
                    out[sel] = self.single_tips(muscle, p[sel, muscle])
        return out

    def max_error_m(self, tips_fn, points: int = 200, seed: int = 0) -> float:
        """Largest front-view distance between the table and ``tips_fn`` at random pair points."""
        rng = np.random.default_rng(seed)
        s = rng.integers(0, 3, points)
        u = rng.uniform(0.0, 1.0, (points, 2))
        lows = self._lows[s]
        q = lows + u * (self.high_pa - lows)
        P = np.zeros((points, 3))
        for n in range(points):
            i, j = SECTOR_PAIRS[s[n]]
            P[n, i], P[n, j] = q[n]
        ref = np.asarray(tips_fn(P), dtype=float)
        return float(np.max(np.linalg.norm(self.pair_tips(s, q)[:, :2] - ref[:, :2], axis=1)))


def load_or_build_surface(design: EndEffectorDesign, forward, tables,
                          nodes: int = SURFACE_NODES, use_cache: bool = True,
                          check_points: int = 256) -> tuple[PairSurface, dict[str, float]]:
    """The design's :class:`PairSurface` from the disk cache, or sampled and stored.

    ``forward`` is the :class:`~softcath.inverse.forward.ForwardModel`;
    ``tables`` (a :class:`~softcath.inverse.table.TableSet`) gives each
    muscle's first working pressure and the single-muscle samples.

    Returns the surface and its check: ``nodes_not_converged`` (grid points
    where forward kinematics did not converge) and ``max_error_m``, the
    largest front-view distance between the table and forward kinematics at
    ``check_points`` random pair pressures, measured when the table is built.
    """
    low = np.array([t.first_pressure_pa for t in tables.tables])
    key = "ik-pairs-" + _cache.design_key(design, version=SURFACE_VERSION,
                                          model=forward.model_id, nodes=nodes,
                                          low=low.tolist(), tables=tables.key,
                                          check=check_points)
    arrays = _cache.load_arrays(key) if use_cache else None
    if arrays is None or arrays.get("surface_m", np.zeros(0)).shape != (3, nodes, nodes, 3) \
            or "max_error_m" not in arrays:
        pressures = PairSurface.grid_pressures(low, design.max_pressure, nodes)
        everything = np.vstack([pressures, np.zeros((1, 3))])
        tips, conv = tips_and_convergence(forward, everything)
        arrays = {"surface_m": tips[:-1].reshape(3, nodes, nodes, 3), "rest_m": tips[-1],
                  "nodes_not_converged": np.array(int((~conv[:-1]).sum()))}
        surface = PairSurface(low, float(design.max_pressure), int(nodes), arrays["surface_m"],
                              tables.grid_pa, tables.tips_m, arrays["rest_m"])
        arrays["max_error_m"] = np.array(surface.max_error_m(forward.tips, check_points))
        if use_cache:
            _cache.save_arrays(key, arrays)
    else:
        surface = PairSurface(low, float(design.max_pressure), int(nodes), arrays["surface_m"],
                              tables.grid_pa, tables.tips_m, arrays["rest_m"])
    check = {"nodes_not_converged": int(arrays["nodes_not_converged"]),
             "max_error_m": float(arrays["max_error_m"])}
    return surface, check
