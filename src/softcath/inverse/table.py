"""Pressure <-> deflection look-up tables, one per muscle (paper, section 5.1, Fig. 20).

Section 5.1 turns each deflection ``a_i`` of eq. (18) into a pressure with "a
look-up table, containing the pressure-deflection profile obtained from the
forward kinematics model". :class:`PressureTable` is that table for one
muscle: the tip deflection along ``e_i`` when only muscle ``i`` is
pressurized, sampled on a pressure grid from the design's minimum working
pressure to its maximum, kept only where it rises strictly (so the inverse is a
function), and interpolated piecewise-linearly, which preserves monotonicity.

A used muscle gets at least the minimum working pressure (the abstract's
137-827 kPa): a deflection smaller than the table's first one is rounded to
whichever of "off" (0 Pa, no deflection) and "minimum pressure" is nearer.

:func:`build_tables` samples forward kinematics once per design;
:func:`load_or_build_tables` keeps the samples in the on-disk cache
(:mod:`softcath.inverse.cache`).
"""

from __future__ import annotations

import math
from bisect import bisect_right
from dataclasses import dataclass

import numpy as np

from ..design import MUSCLE_NAMES, EndEffectorDesign
from ..errors import ConvergenceError, InputError
from ..units import KPA
from . import cache as _cache
from .forward import tips_and_convergence

__all__ = ["PressureTable", "TableSet", "build_tables", "load_or_build_tables",
           "TABLE_VERSION", "DEFAULT_SAMPLES"]

#: Bump when the layout or the sampling of the cached tables changes.
TABLE_VERSION = 3

#: Pressure samples per muscle (the step is (827 - 137) / 128 = 5.4 kPa for the prototype).
DEFAULT_SAMPLES = 129


@dataclass(frozen=True)
class PressureTable:
    """One muscle's tip deflection against pressure, strictly increasing, and its inverse.

    Attributes:
        muscle: 0, 1, 2 for R, G, B.
        pressures_pa: (K,) increasing pressures of the monotone part, Pa.
        deflections_m: (K,) strictly increasing deflections along e_i, m.
        min_working_pa: the design's minimum working pressure, Pa.
    """

    muscle: int
    pressures_pa: np.ndarray
    deflections_m: np.ndarray
    min_working_pa: float

    def __post_init__(self) -> None:
        p = np.asarray(self.pressures_pa, dtype=float)
        d = np.asarray(self.deflections_m, dtype=float)
        if p.ndim != 1 or p.shape != d.shape or p.size < 2:
            raise InputError("a pressure table needs two 1-D arrays of the same length >= 2")
        if not (np.all(np.diff(p) > 0) and np.all(np.diff(d) > 0)):
            raise InputError("a pressure table must rise strictly in pressure and deflection")
        p.setflags(write=False)
        d.setflags(write=False)
        object.__setattr__(self, "pressures_pa", p)
        object.__setattr__(self, "deflections_m", d)
        # Plain lists for the one-value path (bisect runs at C speed on them).
        object.__setattr__(self, "_p_list", p.tolist())
        object.__setattr__(self, "_d_list", d.tolist())

    @classmethod
    def from_samples(cls, muscle: int, pressures_pa, deflections_m,
                     min_working_pa: float) -> PressureTable:
        """Keep the part of a sampled curve above ``min_working_pa`` where it rises strictly.

        MPAMs elongate at low pressure before they contract (section 3), so a
        curve may dip first; the table starts after its last dip. Raises
        :class:`ConvergenceError` if fewer than two rising samples remain.
        """
        p = np.asarray(pressures_pa, dtype=float)
        d = np.asarray(deflections_m, dtype=float)
        keep = p >= min_working_pa - 1e-9
        p, d = p[keep], d[keep]
        rising = np.diff(d) > 0
        start = 0
        if not np.all(rising):
            start = int(np.nonzero(~rising)[0][-1]) + 1
        if p.size - start < 2:
            raise ConvergenceError(
                f"muscle {MUSCLE_NAMES[muscle]}: tip deflection does not rise with pressure "
                "near the maximum pressure; no look-up table can be made")
        return cls(muscle, p[start:], d[start:], float(min_working_pa))

    @property
    def max_deflection_m(self) -> float:
        """A_i: the deflection at the table's largest pressure, m."""
        return float(self.deflections_m[-1])

    @property
    def first_pressure_pa(self) -> float:
        """The smallest pressure the table hands out (>= the minimum working pressure), Pa."""
        return float(self.pressures_pa[0])

    def pressure(self, deflection_m):
        """The pressure for a deflection along e_i; scalar or array in, same shape out (Pa).

        ``<= 0`` gives 0 Pa (muscle off); below the first tabulated deflection,
        the nearer of off and the first pressure; above A_i, the largest pressure.
        """
        a = np.asarray(deflection_m, dtype=float)
        d, p = self.deflections_m, self.pressures_pa
        out = np.interp(a, d, p)
        d0 = d[0]
        low = a < d0
        if np.any(low) or np.any(a <= 0):
            snapped = np.where(a >= 0.5 * d0, p[0], 0.0) if d0 > 0 else 0.0
            out = np.where(low, snapped, out)
            out = np.where(a <= 0, 0.0, out)
        return out if out.ndim else float(out)

    def pressure_one(self, deflection_m: float) -> float:
        """:meth:`pressure` for one float, without numpy (the control loop's path)."""
        a = deflection_m
        d, p = self._d_list, self._p_list
        if a <= 0.0:
            return 0.0
        d0 = d[0]
        if a < d0:
            return p[0] if a >= 0.5 * d0 else 0.0
        if a >= d[-1]:
            return p[-1]
        k = bisect_right(d, a)
        t = (a - d[k - 1]) / (d[k] - d[k - 1])
        return p[k - 1] + t * (p[k] - p[k - 1])

    def pressure_reference(self, deflection_m: float) -> float:
        """:meth:`pressure` for one value by a bisection search over the table, plainly."""
        a = float(deflection_m)
        d, p = self.deflections_m, self.pressures_pa
        if a <= 0:
            return 0.0
        if a < d[0]:
            return float(p[0]) if (d[0] > 0 and a >= 0.5 * d[0]) else 0.0
        if a >= d[-1]:
            return float(p[-1])
        lo, hi = 0, len(d) - 1
        while hi - lo > 1:
            mid = (lo + hi) // 2
            if d[mid] <= a:
                lo = mid
            else:
                hi = mid
        t = (a - d[lo]) / (d[hi] - d[lo])
        return float(p[lo] + t * (p[hi] - p[lo]))

    def deflection(self, pressure_pa):
        """The tabulated deflection at a pressure (0 when off, linear in between), m."""
        q = np.asarray(pressure_pa, dtype=float)
        out = np.interp(q, self.pressures_pa, self.deflections_m)
        out = np.where(q <= 0, 0.0, out)
        return out if out.ndim else float(out)


@dataclass(frozen=True)
class TableSet:
    """The three tables of a design, and the workspace they span.

    Attributes:
        tables: the R, G, B tables.
        grid_pa: (S,) the sampled pressures, Pa.
        tips_m: (3, S, 3) the tip of each muscle alone at those pressures, m.
        converged: (3, S) forward kinematics converged there (others are not used).
        reach_m: (3,) A_i, the deflection at the maximum pressure, m.
        directions_rad: (3,) alpha_i, the direction of that deflection from +x, rad.
        off_axis_m: (3,) the largest deflection across e_i seen while sampling, m
            (0 for bending in a plane through the axis; a check on the model).
        key: the cache key the tables were stored under.
        from_cache: True when read from disk rather than computed.
    """

    tables: tuple[PressureTable, PressureTable, PressureTable]
    grid_pa: np.ndarray
    tips_m: np.ndarray
    converged: np.ndarray
    reach_m: np.ndarray
    directions_rad: np.ndarray
    off_axis_m: np.ndarray
    key: str
    from_cache: bool


def _sample(design: EndEffectorDesign, forward, samples: int) -> dict[str, np.ndarray]:
    if samples < 8:
        raise InputError(f"samples = {samples} per muscle is too few; allowed >= 8")
    grid = np.linspace(design.min_working_pressure, design.max_pressure, samples)
    pressures = np.zeros((3 * samples, 3))
    for i in range(3):
        pressures[i * samples:(i + 1) * samples, i] = grid
    tips, conv = tips_and_convergence(forward, pressures)
    return {"grid_pa": grid, "tips_m": tips.reshape(3, samples, 3),
            "converged": conv.reshape(3, samples)}


def _assemble(design: EndEffectorDesign, arrays: dict[str, np.ndarray], key: str,
              from_cache: bool) -> TableSet:
    grid, xy, conv = arrays["grid_pa"], arrays["tips_m"][..., :2], arrays["converged"]
    tables, reach, alpha, off = [], np.zeros(3), np.zeros(3), np.zeros(3)
    for i in range(3):
        if not conv[i, -1]:
            raise ConvergenceError(
                f"forward kinematics did not converge for muscle {MUSCLE_NAMES[i]} alone at "
                f"the maximum pressure ({design.max_pressure / KPA:.6g} kPa)")
        end = xy[i, -1]
        alpha[i] = math.atan2(end[1], end[0])
        e = np.array([math.cos(alpha[i]), math.sin(alpha[i])])
        # Samples where the model did not converge are left out of the table.
        ok = conv[i]
        along = xy[i, ok] @ e
        off[i] = float(np.max(np.abs(xy[i, ok, 0] * e[1] - xy[i, ok, 1] * e[0])))
        table = PressureTable.from_samples(i, grid[ok], along, design.min_working_pressure)
        tables.append(table)
        reach[i] = table.max_deflection_m
    return TableSet(tuple(tables), grid, arrays["tips_m"], conv, reach, alpha, off, key,
                    from_cache)


def build_tables(design: EndEffectorDesign, forward, samples: int = DEFAULT_SAMPLES,
                 key: str = "") -> TableSet:
    """Sample ``forward`` (a :class:`~softcath.inverse.forward.ForwardModel`) one muscle at
    a time."""
    return _assemble(design, _sample(design, forward, samples), key, from_cache=False)


def load_or_build_tables(design: EndEffectorDesign, forward, samples: int = DEFAULT_SAMPLES,
                         use_cache: bool = True) -> TableSet:
    """The design's tables from the disk cache, or built with ``forward`` and stored.

    ``forward.model_id`` names the forward model and its code version (see
    :func:`softcath.inverse.cache.source_fingerprint`); it is part of the key.
    """
    model_id = forward.model_id
    key = "ik-tables-" + _cache.design_key(design, version=TABLE_VERSION, model=model_id,
                                           samples=samples)
    if use_cache:
        arrays = _cache.load_arrays(key)
        if arrays is not None and {"grid_pa", "tips_m", "converged"} <= arrays.keys() \
                and arrays["tips_m"].shape == (3, samples, 3):
            return _assemble(design, arrays, key, from_cache=True)
    arrays = _sample(design, forward, samples)
    if use_cache:
        _cache.save_arrays(key, arrays)
    return _assemble(design, arrays, key, from_cache=False)
