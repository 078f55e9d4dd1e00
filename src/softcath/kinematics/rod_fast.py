"""The rod model's fast path: its uniform-strain solution tabulated over the pressure cube.

Without an external wrench the rod's pose is fixed by three numbers, the
body-frame curvature ``(u1, u2)`` and the axial strain ``eps`` (the twist is
zero: three tendons parallel to the backbone make no torque about it,
:mod:`.rod`), and those are functions of the three pressures, smooth but for
the law's corners (the braid-energy law's tube meeting the braid, a muscle
going slack). A :class:`RodTable` solves :func:`~.rod.solve_uniform` once per
design and law on a ``G x G x G`` tensor grid of ``[0, p_max]^3`` whose nodes
(the same on every axis) start evenly spaced and are refined where lines
through the cube show the linear interpolant off (:func:`_refine_axis`: close
together around the corners, 3.2 kPa apart there for the prototype's
braid-energy law, 17-52 kPa elsewhere), then interpolates the curvature,
strain and tensions trilinearly; the tip, its tangent and the catheter tip
follow from them in closed form (the arc).
When it is built it measures its own largest tip error against the direct
solve at points between the grid nodes (:attr:`RodTable.max_error_m`), so
that the accuracy it claims is a measured one.

:func:`rod_table` keeps one table per design and law in memory and on disk
(:func:`softcath.fileio.cache_dir`): the file is named by a hash of the design,
the law, the grid, the table layout and the source of the code that computes
it, and written to a temporary file then renamed, so a changed design or model
never reads a stale table and a build cut short leaves nothing behind. A build
reports its progress to ``progress`` (or :data:`build_progress`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from functools import lru_cache

import numpy as np

from ..design import EndEffectorDesign
from .inputs import check_pressures
from .result import PoseResult
from .rod import RodState, arc_pose, solve_uniform, uniform_result

__all__ = ["RodTable", "rod_table", "FAST_GRID_POINTS", "build_progress"]

#: Evenly spaced grid points per pressure axis the nodes start from (17: 51 kPa apart).
FAST_GRID_POINTS = 17
#: The fast path's accuracy target (m): the nodes are refined until the table's
#: own check finds its tip within this of the exact solve (the bench holds 0.05 mm).
FAST_TARGET_ERROR_M = 0.025e-3
#: Layout of the arrays a table is stored as (part of the disk cache's key).
TABLE_LAYOUT = 2
#: The most nodes per axis a table refines to (97^3 = 912,673 solves, 44 MB).
MAX_AXIS_NODES = 97

#: Where table builds report progress when the caller names nowhere: a callable
#: taking one line of text, or None (silent). The command line sets it to stderr.
build_progress: Callable[[str], None] | None = None


class RodTable:
    """Trilinear interpolant of the rod's uniform solution over the pressure cube."""

    def __init__(self, design: EndEffectorDesign, mpam_model: str | None = None,
                 points: int = FAST_GRID_POINTS, check_points: int = 400,
                 seed: int = 0, target_error_m: float | None = FAST_TARGET_ERROR_M,
                 progress: Callable[[str], None] | None = None) -> None:
        self._progress = progress
        self.design, self.mpam_model = design, mpam_model
        nodes = np.linspace(0.0, design.max_pressure, int(points))
        if target_error_m is not None:
            nodes = _refine_axis(design, mpam_model, nodes, 0.5 * target_error_m)
        for _ in range(3):
            self._build(design, mpam_model, nodes, check_points, seed)
            if target_error_m is None or not self.max_error_m > target_error_m \
                    or 2 * nodes.size - 1 > MAX_AXIS_NODES:
                break
            # The lines of _refine_axis missed something: halve every cell.
            nodes = np.sort(np.concatenate([nodes, 0.5 * (nodes[1:] + nodes[:-1])]))

    def arrays(self) -> dict[str, np.ndarray]:
        """The table's data, for a cache on disk (:meth:`from_arrays` reads it back)."""
        return {"values": self.values, "nodes": self.nodes,
                "max_error_m": np.array(self.max_error_m),
                "converged": np.array(self.converged), "max_twist": np.array(self.max_twist)}

    @classmethod
    def from_arrays(cls, design: EndEffectorDesign, arrays: dict[str, np.ndarray],
                    mpam_model: str | None = None) -> RodTable:
        """A table from :meth:`arrays` of the same design and law (the caller checks that)."""
        self = cls.__new__(cls)
        self.design, self.mpam_model, self._progress = design, mpam_model, None
        self._set_values(design, np.asarray(arrays["values"], dtype=float),
                         np.asarray(arrays["nodes"], dtype=float))
        self.max_error_m = float(arrays["max_error_m"])
        self.converged = bool(arrays["converged"])
        self.max_twist = float(arrays["max_twist"])
        return self

    def _set_values(self, design, values: np.ndarray, nodes: np.ndarray) -> None:
        self.values = values
        self.nodes = nodes
        self.points = values.shape[0]
        self.pmax = design.max_pressure
        self._flat = self.values.reshape(-1, 6)
        self._flat3 = np.ascontiguousarray(self._flat[:, :3])
        self._py = self.values.tolist()
        self._nodes = nodes.tolist()
        # A locator over steps no wider than the narrowest cell: the cell of p is the
        # locator's at floor(p / step) or the next one (one look-up, one comparison).
        self._step = float(np.min(np.diff(nodes)))
        cells = np.arange(int(math.ceil(self.pmax / self._step)) + 2) * self._step
        self._loc = np.clip(np.searchsorted(nodes, cells, side="right") - 1, 0, self.points - 2)
        self._loc_py = self._loc.tolist()
        self.l0 = design.backbone_length
        self.link = design.tip_link_length

    def _build(self, design, mpam_model, nodes, check_points, seed) -> None:
        self.design = design
        self.mpam_model = mpam_model
        g = nodes.size
        self.pmax = design.max_pressure
        pr = np.stack(np.meshgrid(nodes, nodes, nodes, indexing="ij"), axis=-1).reshape(-1, 3)
        st = _solve_rows(design, mpam_model, pr, self._progress,
                         f"rod table ({design.muscle.law if mpam_model is None else mpam_model}"
                         f" law, {g}^3 nodes)")
        self.converged = bool(np.all(st.converged))
        self.max_twist = float(np.max(np.abs(st.curvature[:, 2])))
        # Values at the nodes: u1, u2, eps, tau_R, tau_G, tau_B.
        self._set_values(design, np.concatenate(
            [st.curvature[:, :2], st.strain[:, None], st.tensions], axis=1).reshape(g, g, g, 6),
            nodes)
        self.max_error_m = math.nan
        if check_points:
            rng = np.random.default_rng(seed)
            p = rng.uniform(0.0, self.pmax, (int(check_points), 3))
            # Half the points on the faces and edges of the cube, where muscles are off.
            p[: check_points // 4, rng.integers(0, 3)] = 0.0
            p[check_points // 4: check_points // 2, :2] = 0.0
            ref = solve_uniform(design, p, mpam_model=mpam_model)
            _, _, tip_ref, _, _ = arc_pose(design, ref.curvature, ref.strain, nodes=2)
            self.max_error_m = float(np.max(np.linalg.norm(self.tips(p) - tip_ref, axis=-1)))
            self.check_pressures = p

    # ----------------------------------------------------------------- interpolation
    def _cell(self, p: np.ndarray) -> np.ndarray:
        """Index of the cell of each pressure (clipped to the table)."""
        k = np.clip((p * (1.0 / self._step)).astype(np.int64), 0, self._loc.size - 1)
        i = self._loc[k]
        return np.minimum(i + (p >= self.nodes[i + 1]), self.points - 2)

    def _weights(self, p: np.ndarray):
        i = self._cell(p)
        lo = self.nodes[i]
        return i, np.clip((p - lo) / (self.nodes[i + 1] - lo), 0.0, 1.0)

    def interpolate(self, pressures_pa, columns: int = 6) -> np.ndarray:
        """(N, 6) curvature u1, u2 (1/m), strain and tensions (N) at rows of pressures.

        ``columns=3`` gives the first three only (all a tip needs).
        """
        p = np.atleast_2d(np.asarray(pressures_pa, dtype=float))
        i, t = self._weights(p)
        g = self.points
        flat = self._flat if columns == 6 else self._flat3
        base = (i[:, 0] * g + i[:, 1]) * g + i[:, 2]
        tx, ty, tz = t[:, 0], t[:, 1], t[:, 2]
        sx, sy, sz = 1.0 - tx, 1.0 - ty, 1.0 - tz
        out = None
        for off, w in ((0, sx * sy), (g, sx * ty), (g * g, tx * sy), (g * g + g, tx * ty)):
            # The two corners along z at once: rows base+off and base+off+1.
            lo = flat[base + off]
            hi = flat[base + off + 1]
            term = (w * sz)[:, None] * lo + (w * tz)[:, None] * hi
            out = term if out is None else out + term
        return out

    def tips(self, pressures_pa) -> np.ndarray:
        """(N, 3) tips (end of the guided part) for rows of pressures (Pa), vectorised."""
        v = self.interpolate(pressures_pa, columns=3)
        return _arc_tip(v[:, 0], v[:, 1], v[:, 2], self.l0)

    def tip(self, pressures_pa) -> tuple[float, float, float]:
        """One tip (m) for one pressure triple, in plain floats (the real-time path)."""
        u1, u2, eps = self._scalar(pressures_pa, 3)
        return _arc_tip_scalar(u1, u2, eps, self.l0)

    def _scalar(self, pressures_pa, columns: int = 6) -> list[float]:
        pr, pg, pb = pressures_pa
        nodes, n, loc, step, last = self._nodes, self.points - 2, self._loc_py, self._step, \
            len(self._loc_py) - 1
        i = loc[min(max(int(pr / step), 0), last)]
        i = min(i + (pr >= nodes[i + 1]), n)
        j = loc[min(max(int(pg / step), 0), last)]
        j = min(j + (pg >= nodes[j + 1]), n)
        k = loc[min(max(int(pb / step), 0), last)]
        k = min(k + (pb >= nodes[k + 1]), n)
        tx = (pr - nodes[i]) / (nodes[i + 1] - nodes[i])
        ty = (pg - nodes[j]) / (nodes[j + 1] - nodes[j])
        tz = (pb - nodes[k]) / (nodes[k + 1] - nodes[k])
        v = self._py
        out = []
        a0, a1 = v[i], v[i + 1]
        b00, b01, b10, b11 = a0[j], a0[j + 1], a1[j], a1[j + 1]
        c000, c001, c010, c011 = b00[k], b00[k + 1], b01[k], b01[k + 1]
        c100, c101, c110, c111 = b10[k], b10[k + 1], b11[k], b11[k + 1]
        sx, sy, sz = 1.0 - tx, 1.0 - ty, 1.0 - tz
        w000, w001, w010, w011 = sx * sy * sz, sx * sy * tz, sx * ty * sz, sx * ty * tz
        w100, w101, w110, w111 = tx * sy * sz, tx * sy * tz, tx * ty * sz, tx * ty * tz
        for q in range(columns):
            out.append(w000 * c000[q] + w001 * c001[q] + w010 * c010[q] + w011 * c011[q]
                       + w100 * c100[q] + w101 * c101[q] + w110 * c110[q]
                       + w111 * c111[q])
        return out

    def pose(self, pressures_pa, *, polylines: bool = True) -> PoseResult:
        """The interpolated pose as a :class:`PoseResult` (one triple or rows)."""
        p = check_pressures(self.design, pressures_pa)
        single = p.ndim == 1
        rows = np.atleast_2d(p)
        v = self.interpolate(rows)
        u = np.zeros((rows.shape[0], 3))
        u[:, :2] = v[:, :2]
        state = RodState(pressures=rows, curvature=u, strain=v[:, 2], tensions=v[:, 3:],
                         fibre_lengths=_fibre_lengths(self.design, u, v[:, 2]),
                         converged=np.ones(rows.shape[0], dtype=bool),
                         residual=np.full(rows.shape[0], np.nan), iterations=0)
        res = uniform_result(self.design, state, polylines=polylines, single=single)
        res.method = "fast"
        return res


def _fibre_lengths(design: EndEffectorDesign, u: np.ndarray, eps: np.ndarray) -> np.ndarray:
    """Lengths (m) of the three muscles over the guided part for uniform strains."""
    ang = np.asarray(design.muscle_angles)
    r = design.muscle_offset * np.stack([np.cos(ang), np.sin(ang)], axis=-1)   # (3, 2)
    # w = v + u x r with r in the cross-section: (u2 r_z - u3 r_y, ...) -> the axial part.
    w3 = (1.0 + eps)[:, None] + u[:, 0:1] * r[None, :, 1] - u[:, 1:2] * r[None, :, 0]
    wx = -u[:, 2:3] * r[None, :, 1]
    wy = u[:, 2:3] * r[None, :, 0]
    return design.backbone_length * np.sqrt(w3 * w3 + wx * wx + wy * wy)


def _arc_tip(u1, u2, eps, l0):
    """Tip of a twist-free arc of body curvature (u1, u2) and strain eps, vectorised.

    The arc turns about ``u / |u|`` and bends toward ``u x e3 = (u2, -u1, 0)``:
    lateral ``s (1 - cos th) / th`` and axial ``s sin(th) / th`` with
    ``th = |u| l0`` and ``s = l0 (1 + eps)``.
    """
    k2 = u1 * u1 + u2 * u2
    s = l0 * (1.0 + eps)
    th = np.sqrt(k2) * l0
    small = th < 1e-4
    th_s = np.where(small, 1.0, th)
    # (1 - cos th) / th^2 and sin(th) / th, with their series near 0.
    c = np.where(small, 0.5 - th * th / 24.0, (1.0 - np.cos(th_s)) / (th_s * th_s))
    sn = np.where(small, 1.0 - th * th / 6.0, np.sin(th_s) / th_s)
    lat = s * l0 * c                                  # times (u2, -u1)
    return np.stack([lat * u2, -lat * u1, s * sn], axis=-1)


def _arc_tip_scalar(u1: float, u2: float, eps: float, l0: float):
    k = math.hypot(u1, u2)
    s = l0 * (1.0 + eps)
    th = k * l0
    if th < 1e-6:
        return (0.5 * s * l0 * u2, -0.5 * s * l0 * u1, s)
    lat = s * (1.0 - math.cos(th)) / th
    return (lat * u2 / k, -lat * u1 / k, s * math.sin(th) / th)


def _refine_axis(design, mpam_model, nodes: np.ndarray, target_m: float) -> np.ndarray:
    """The nodes of one pressure axis (all three share them), refined where the tip bends.

    A law can have corners in pressure (the braid-energy law where the tube
    meets the braid and where the muscle goes slack: 44-94 kPa for the
    prototype), where a linear interpolant's error falls only as the spacing,
    not its square. Along lines of each pressure, with the other two at 0,
    p_max/2 and p_max, the tip is solved at three points inside every cell and
    compared with the straight line between its nodes; a cell whose error
    exceeds ``target_m`` is split into ``ceil(error / target_m)`` equal parts
    (at most 16), and its neighbours into half as many (a corner moves with the
    other pressures). Lines, not the cube: 27 x 4 x (cells) solves.
    """
    pmax = design.max_pressure
    levels = (0.0, 0.5 * pmax, pmax)
    cells = nodes.size - 1
    frac = np.array([0.0, 0.25, 0.5, 0.75])
    along = (nodes[:-1, None] + frac * np.diff(nodes)[:, None]).ravel()
    along = np.append(along, nodes[-1])                       # nodes and 3 points per cell
    rows = []
    for axis in range(3):
        others = [i for i in range(3) if i != axis]
        for a in levels:
            for b in levels:
                r = np.zeros((along.size, 3))
                r[:, axis] = along
                r[:, others[0]], r[:, others[1]] = a, b
                rows.append(r)
    rows = np.concatenate(rows)
    st = solve_uniform(design, rows, mpam_model=mpam_model)
    _, _, tips, _, _ = arc_pose(design, st.curvature, st.strain, nodes=2)
    tips = tips.reshape(-1, along.size, 3)                    # (lines, points, 3)
    at_nodes = tips[:, ::4]                                    # (lines, cells + 1, 3)
    err = np.zeros(cells)
    for q, f in enumerate(frac[1:], start=1):
        line = (1 - f) * at_nodes[:, :-1] + f * at_nodes[:, 1:]
        err = np.maximum(err, np.max(np.linalg.norm(tips[:, q::4][:, :cells] - line, axis=-1),
                                     axis=0))
    parts = np.clip(np.ceil(err / target_m), 1, 16).astype(int)
    spread = np.maximum(parts, np.maximum(np.r_[1, parts[:-1]], np.r_[parts[1:], 1]) // 2)
    out = [nodes[:1]]
    for c in range(cells):
        out.append(np.linspace(nodes[c], nodes[c + 1], spread[c] + 1)[1:])
    refined = np.concatenate(out)
    if refined.size > MAX_AXIS_NODES:   # keep the table bounded; the check reports the error
        keep = np.linspace(0, refined.size - 1, MAX_AXIS_NODES).round().astype(int)
        refined = refined[np.unique(keep)]
    return refined


def _solve_rows(design, mpam_model, pressures: np.ndarray, progress, what: str) -> RodState:
    """:func:`solve_uniform` on many rows in about ten parts, reporting each to ``progress``."""
    n = pressures.shape[0]
    if progress is None or n < 2000:
        return solve_uniform(design, pressures, mpam_model=mpam_model)
    t0 = time.perf_counter()
    step = -(-n // 10)
    parts = []
    for a in range(0, n, step):
        parts.append(solve_uniform(design, pressures[a:a + step], mpam_model=mpam_model))
        progress(f"{what}: {min(n, a + step)}/{n} points, {time.perf_counter() - t0:.1f} s")
    return RodState(**{k: np.concatenate([getattr(q, k) for q in parts])
                       for k in ("pressures", "curvature", "strain", "tensions", "fibre_lengths",
                                 "converged", "residual")},
                    iterations=max(q.iterations for q in parts))


@lru_cache(maxsize=1)
def _code_fingerprint() -> str:
    """The source of what a table's numbers come from (the rod, its laws, this module)."""
    from ..fileio import source_fingerprint

    return source_fingerprint("softcath.kinematics.rod", "softcath.kinematics.rod_fast",
                              "softcath.kinematics.tendons", "softcath.kinematics.inputs",
                              "softcath.mpam")


def cache_name(design: EndEffectorDesign, mpam_model: str | None = None,
               points: int = FAST_GRID_POINTS) -> str:
    """The disk cache's name of the table of a design, law and grid (a hash; see module doc)."""
    from .. import __version__
    from ..design import design_key

    law = design.muscle.law if mpam_model is None else mpam_model
    return "rodtable-" + design_key(design, law=law, points=int(points), layout=TABLE_LAYOUT,
                                    code=_code_fingerprint(), version=__version__)


def _valid(arrays: dict | None) -> bool:
    if arrays is None or not {"values", "nodes", "max_error_m", "converged",
                              "max_twist"} <= set(arrays):
        return False
    v, nodes = arrays["values"], arrays.get("nodes")
    return (nodes is not None and v.ndim == 4 and v.shape[0] >= 2
            and v.shape[:3] == (v.shape[0],) * 3 and v.shape[3] == 6
            and nodes.shape == (v.shape[0],) and bool(np.all(np.diff(nodes) > 0))
            and bool(np.all(np.isfinite(v))))


_TABLES: dict[tuple, RodTable] = {}


def rod_table(design: EndEffectorDesign, mpam_model: str | None = None,
              points: int = FAST_GRID_POINTS, *, progress: Callable[[str], None] | None = None,
              disk: bool = True) -> RodTable:
    """The :class:`RodTable` of a design and law: from memory, else the disk cache, else built.

    A build (seconds to minutes, by the law) reports to ``progress``, else to
    :data:`build_progress`, and is stored on disk unless ``disk`` is False.
    """
    key = (design, mpam_model, int(points))
    table = _TABLES.get(key)
    if table is not None:
        return table
    from ..fileio import load_arrays, save_arrays

    name = cache_name(design, mpam_model, points) if disk else None
    arrays = load_arrays(name) if disk else None
    if _valid(arrays):
        table = RodTable.from_arrays(design, arrays, mpam_model)
    else:
        say = progress if progress is not None else build_progress
        if say is not None:
            say("building the rod model's fast table for this design (once; it is kept "
                "on disk)")
        table = RodTable(design, mpam_model, points, progress=say)
        if disk:
            save_arrays(name, table.arrays())
    if len(_TABLES) >= 8:
        _TABLES.pop(next(iter(_TABLES)))
    _TABLES[key] = table
    return table
