"""Energy balance with an elastic bladder, after Kothera et al. and Hocking & Wereley (ref. [37]).

C. S. Kothera, M. Jangid, J. Sirohi and N. M. Wereley, "Experimental
characterization and static modeling of McKibben actuators", J. Mech. Des.
131, 2009; E. G. Hocking and N. M. Wereley, "Analytical model for the static
characterization of miniature pneumatic artificial muscles", Smart Mater.
Struct. 22, 2013. The paper plots the latter as "Hocking" in Figs. 6-7.

Virtual work on the muscle: the gas does P dV, the load F dl, the bladder
stores dU, so at equilibrium

    F = -P dV/dl + dU/dl = P (3 l^2 - b^2) / (4 pi N^2) + dU/dl.

The braid is inextensible (cos theta = l / b, outer radius
r_o sin theta / sin theta_0) and the bladder, a thick incompressible tube of
radii r_i, r_o, is bonded to it: its outer radius follows the braid, its
length follows l, and incompressibility fixes every other radius,
r(R)^2 = (R^2 + c) / lambda_z with c = lambda_z r_out^2 - r_o^2. Because the
wall volume is constant, dV/dl is the ideal braid's (the wall thickness only
enters through U). The strain energy of a neo-Hookean (W = C10 (I1 - 3)) or
Mooney-Rivlin (W = C10 (I1 - 3) + C01 (I2 - 3)) wall integrates in closed form
over the thickness (log terms); small strain gives E = 6 (C10 + C01). dU/dl
is taken by complex-step differentiation, exact to rounding.

End frustums: only the middle ``l_0 - 2 phi`` of the muscle is modelled as
braid-and-bladder; the two end frustums of length phi keep their length (the
cone ends of the physics check in docs/design-gaps.md, "Physical bounds").
The bladder is taken to fill the braid at rest (no gap; Hocking's model has
none). ``mooney_fraction`` is C01 / (C10 + C01), 0 for neo-Hookean (the default).

With E -> 0 and phi = 0 this is the ideal model of :mod:`.ideal` (with the
braid radius r_o).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from ..design import MuscleGeometry
from ..errors import ConvergenceError, check_range
from ..units import KPA, MM
from ._base import (
    BaseMuscleModel,
    MuscleState,
    bracket_solve,
    broadcast_inputs,
    check_force,
    check_pressure,
    phase_labels,
)

__all__ = ["HockingModel", "wall_energy"]


@dataclass(frozen=True)
class _Geo:
    la0: float   # active length l_0 - 2 phi
    b: float     # strand length over it
    k: float     # 4 pi N^2
    ri: float
    ro: float
    a0: float    # r_o^2 - r_i^2
    log_r: float  # ln(r_o / r_i)
    sin0: float
    l_max: float  # length at which the bore closes (the energy diverges)
    phi: float


@lru_cache(maxsize=256)
def _geo(muscle: MuscleGeometry) -> _Geo:
    from scipy.optimize import brentq

    th0 = muscle.braid_angle
    la0 = muscle.length - 2.0 * muscle.frustum_length
    b = la0 / math.cos(th0)
    ro, ri = muscle.outer_radius, muscle.inner_radius
    k = (b * math.sin(th0)) ** 2 / (math.pi * ro * ro)
    a0 = ro * ro - ri * ri

    def bore(length):  # lambda_z r_out^2 - (r_o^2 - r_i^2): the bore's r_i'^2 lambda_z
        return length / la0 * ro * ro * (1.0 - (length / b) ** 2) / math.sin(th0) ** 2 - a0

    l_max = brentq(bore, la0, b, xtol=1e-16)
    return _Geo(la0=la0, b=b, k=k, ri=ri, ro=ro, a0=a0, log_r=math.log(ro / ri),
                sin0=math.sin(th0), l_max=l_max, phi=muscle.frustum_length)


def wall_energy(la0: float, ri: float, ro: float, lz, c, c10: float, c01: float = 0.0):
    """Strain energy U (J) of a thick incompressible tube of active length ``la0`` at rest.

    Reference radii ``ri`` < ``ro``; deformed at axial stretch ``lz`` with
    r(R)^2 = (R^2 + c) / lz. Neo-Hookean (``c10``) plus Mooney-Rivlin
    (``c01``) constants in Pa; the invariants integrate in closed form over
    the wall. Real or complex ``lz`` and ``c`` (for complex-step derivatives).
    """
    a0 = ro * ro - ri * ri
    log_r = math.log(ro / ri)
    t1 = math.pi / lz * (a0 + 2.0 * c * log_r)
    t2 = math.pi / lz * (a0 - c * np.log((ro * ro + c) / (ri * ri + c)))
    i1 = t1 + t2 + math.pi * a0 * (lz * lz - 3.0)
    out = c10 * i1
    if c01:
        i2 = lz * lz * (t1 + t2) + math.pi * a0 * (1.0 / (lz * lz) - 3.0)
        out = out + c01 * i2
    return la0 * out


def _energy(g: _Geo, length, c10: float, c01: float):
    """Strain energy U (J) of the bladder bonded to the braid at active length ``length``."""
    lz = length / g.la0
    r_out2 = g.ro * g.ro * (1.0 - (length / g.b) ** 2) / (g.sin0 * g.sin0)
    return wall_energy(g.la0, g.ri, g.ro, lz, lz * r_out2 - g.ro * g.ro, c10, c01)


class HockingModel(BaseMuscleModel):
    """Inextensible braid around a neo-Hookean / Mooney-Rivlin thick bladder, energy balance."""

    name = "hocking"

    def __init__(self, mooney_fraction: float = 0.0) -> None:
        self.mooney_fraction = float(check_range("Mooney-Rivlin fraction C01/(C10+C01)",
                                                 mooney_fraction, "", 0.0, 1.0))

    def _moduli(self, muscle: MuscleGeometry) -> tuple[float, float]:
        total = muscle.bladder_modulus / 6.0
        return total * (1.0 - self.mooney_fraction), total * self.mooney_fraction

    def _active_force(self, muscle: MuscleGeometry, p, la):
        """F (N) at pressure p and active length la (arrays), the equation of the module doc."""
        g = _geo(muscle)
        c10, c01 = self._moduli(muscle)
        h = 1e-30 * g.la0
        du = np.imag(_energy(g, la + 1j * h, c10, c01)) / h
        return p * (3.0 * la * la - g.b * g.b) / g.k + du

    def force(self, muscle: MuscleGeometry, pressure_pa, length_m) -> np.ndarray:
        """Axial tension (N) at pressure (Pa) and total length (m)."""
        g = _geo(muscle)
        p = check_pressure(pressure_pa)
        lo, hi = 2.0 * g.phi, 2.0 * g.phi + g.l_max
        length = check_range("length", length_m, "mm", lo, hi, low_open=True, high_open=True,
                             scale=1 / MM)
        p, length = broadcast_inputs(p, length)
        return self._active_force(muscle, p, length - 2.0 * g.phi)

    def _solve(self, muscle, p, f):
        g = _geo(muscle)
        shape = p.shape
        p, f = p.ravel(), f.ravel()
        lo = np.full(p.shape, g.b / math.sqrt(3.0))
        hi = np.full(p.shape, g.l_max * (1.0 - 1e-12))

        def fun(x, idx):
            return self._active_force(muscle, p[idx], x) - f[idx]

        res = bracket_solve(fun, lo, hi, xtol=1e-15, rtol=1e-15)
        if not np.all(res.converged):
            i = int(np.argmin(res.converged))
            raise ConvergenceError(f"hocking model: no equilibrium at {p[i] / KPA:.6g} kPa, "
                                   f"{f[i]:.6g} N")
        return res, shape

    def contraction(self, muscle: MuscleGeometry, pressure_pa, force_n=0.0) -> np.ndarray:
        """l_0 - l (m): the root of the energy balance in the active length."""
        p, f = broadcast_inputs(check_pressure(pressure_pa), check_force(force_n))
        res, shape = self._solve(muscle, p, f)
        return (_geo(muscle).la0 - res.x).reshape(shape)

    def critical_pressure(self, muscle: MuscleGeometry, force_n=0.0) -> np.ndarray:
        """Pressure (Pa) that holds the loaded muscle at l_0: F / ((3 l^2 - b^2) / 4 pi N^2)."""
        g = _geo(muscle)
        return check_force(force_n) * g.k / (3.0 * g.la0**2 - g.b**2)

    def state(self, muscle: MuscleGeometry, pressure_pa, force_n=0.0) -> MuscleState:
        p, f = broadcast_inputs(check_pressure(pressure_pa), check_force(force_n))
        g = _geo(muscle)
        res, shape = self._solve(muscle, p, f)
        la = res.x.reshape(shape)
        pc = self.critical_pressure(muscle, f)
        return MuscleState(
            model=self.name, pressure_pa=p, force_n=f, contraction_m=g.la0 - la,
            length_m=la + 2.0 * g.phi, braid_angle_rad=np.arccos(np.clip(la / g.b, -1.0, 1.0)),
            phase=phase_labels(p, pc), critical_pressure_pa=pc,
            contact_pressure_pa=np.full(shape, np.nan), converged=bool(np.all(res.converged)),
            iterations=res.iterations, residual=float(np.max(np.abs(res.fx))),
        )

