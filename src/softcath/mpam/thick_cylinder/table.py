"""The fast table of the improved MPAM model, behind :func:`softcath.mpam.fast_contraction`."""

from __future__ import annotations

import math

import numpy as np

from ...design import MuscleGeometry
from .._base import bracket_solve
from ..fast import _Cubic1D, build_table
from .equations import _const, _critical, _rod_load, stuck_stiffness

__all__ = ["improved_table"]


def improved_table(model, muscle: MuscleGeometry, pressure_max: float, force_max: float,
                   tolerance: float):
    """The evaluator behind :func:`softcath.mpam.fast_contraction` for this model.

    The friction-held load path has its own corner, where the load reaches
    the friction capacity F_mu(P); tabulating it in two dimensions would put
    that corner inside a bicubic cell. So the frictionless equilibrium
    c_eq(P, F') is tabulated (with its corners: the critical pressure for
    small loads, the rod limit for large ones), F_mu(P) and k_s(P) as 1-D
    splines, and the load split ``held = min(F, F_mu)`` is done exactly:
    c = c_eq(P, F - held) - held / k_s. With frustum growth (finite kappa)
    the geometry depends on the whole load: None is returned and the fast
    evaluator falls back to the direct solve.
    """
    c = _const(muscle)
    if math.isfinite(c.kappa):
        # Frustum growth makes the geometry depend on the whole load, so the
        # equilibrium would need a third table axis; no table (direct solves).
        return None
    phi = c.phi

    def equilibrium(p, f):
        sol = model._equilibrium(c, p, f, np.full(p.shape, phi))
        model._raise_unconverged(sol, p, f)
        return sol.contraction

    rod0 = float(_rod_load(c, 0.0, phi, model.contact, math))

    def rod_corner(f):
        # P at which rod_load(P) = f: rod_load grows with pressure.
        f = np.asarray(f, dtype=float)
        lo = np.zeros(f.shape)
        hi = np.full(f.shape, pressure_max)
        g_hi = _rod_load(c, hi, phi, model.contact, np) - f
        res = bracket_solve(lambda x, i: _rod_load(c, x, phi, model.contact, np) - f[i],
                            lo, hi, flo=rod0 - f, fhi=g_hi, xtol=1e-9, rtol=1e-15)
        # Loads the rod limit holds even at P_max: the corner sits at P_max.
        return np.where(g_hi < 0.0, 0.999 * pressure_max, res.x)

    breaks = [0.0]
    corners = []
    if c.f_break > 0.0:
        breaks.append(min(c.f_break, force_max))
        corners.append(lambda f: _critical(c, f, np))
        # Just past the gap-closing load the contact state at low pressure
        # changes fast (the contact step sits at slightly negative P): a
        # narrow piece of its own keeps its cells there.
        if 2.0 * c.f_break < min(rod0, force_max):
            breaks.append(2.0 * c.f_break)
            corners.append(None)
    if rod0 < force_max:
        if rod0 > breaks[-1]:
            breaks.append(rod0)
            corners.append(None)
        breaks.append(force_max)
        corners.append(rod_corner)
    elif breaks[-1] < force_max:
        breaks.append(force_max)
        corners.append(None)
    pieces = [(breaks[i], breaks[i + 1], corners[i]) for i in range(len(corners))
              if breaks[i + 1] > breaks[i]]
    eq_table = build_table(equilibrium, pieces, pressure_max, force_max,
                           tolerance=tolerance / 2)
    if c.mu == 0.0:
        return eq_table
    return _HeldLoadTable(model, muscle, eq_table, tolerance)


class _HeldLoadTable:
    """c(P, F) = c_eq(P, F - held) - held / k_s(P), held = min(F, F_mu(P)), from tables."""

    def __init__(self, model, muscle: MuscleGeometry, eq_table,
                 tolerance: float) -> None:
        c = _const(muscle)
        self.pressure_max = eq_table.pressure_max
        self.force_max = eq_table.force_max
        self._eq = eq_table
        pc0 = max(float(_critical(c, 0.0, math)), 0.0)
        self._pc0 = pc0
        n = 256
        while True:
            pn = np.linspace(pc0, self.pressure_max, n + 1)
            # Just past the critical pressure: F_r steps up at contact.
            pn[0] = pc0 * (1.0 + 1e-12) + 1e-9
            free = model._equilibrium(c, pn, np.zeros_like(pn), np.full(pn.shape, c.phi))
            model._raise_unconverged(free, pn, np.zeros_like(pn))
            fmu = c.mu * free.radial_force
            ks = np.asarray(stuck_stiffness(muscle, free.theta, free.length))
            self._fmu = _Cubic1D(pc0, self.pressure_max, fmu)
            self._compliance = _Cubic1D(pc0, self.pressure_max, 1.0 / ks)
            self.max_error, self.check_points = self._measure(model, muscle)
            if self.max_error <= tolerance or n >= 4096:
                break
            n *= 4

    def _measure(self, model, muscle) -> tuple[float, int]:
        p = np.linspace(0.0, self.pressure_max, 4 * 96 + 1)[:, None]
        f = np.linspace(0.0, self.force_max, 4 * 24 + 1)[None, :]
        # Mid-cell points of a grid unrelated to the tables' own nodes.
        p = (p[:-1] + p[1:]) / 2.0
        f = (f[:, :-1] + f[:, 1:]) / 2.0
        pp, ff = np.broadcast_arrays(p, f)
        exact = model._checked(muscle, pp.ravel(), ff.ravel()).contraction
        approx = self.eval_array(pp.ravel(), ff.ravel())
        return max(float(np.max(np.abs(approx - exact))), self._eq.max_error), int(pp.size)

    def eval_scalar(self, p: float, f: float) -> float:
        if p <= self._pc0 or f <= 0.0:
            return self._eq.eval_scalar(p, f)
        cap = self._fmu.eval_scalar(p)
        held = f if f < cap else (cap if cap > 0.0 else 0.0)
        return self._eq.eval_scalar(p, f - held) - held * self._compliance.eval_scalar(p)

    def eval_array(self, p: np.ndarray, f: np.ndarray) -> np.ndarray:
        contact = p > self._pc0
        cap = np.zeros(p.shape)
        comp = np.zeros(p.shape)
        if np.any(contact):
            cap[contact] = np.maximum(self._fmu.eval_array(p[contact]), 0.0)
            comp[contact] = self._compliance.eval_array(p[contact])
        held = np.minimum(f, cap)
        return self._eq.eval_array(p, f - held) - held * comp
