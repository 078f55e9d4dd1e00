"""An MPAM load law inside the braid's virtual-work bound: gas, braid and bladder by energy.

Paper: Ashwin K. P. and A. Ghosal, "A soft-robotic end-effector for
independently actuating endoscopic catheters", ASME Journal of Mechanisms and
Robotics (JMR-19-1015), section 3.1 (the muscle of Figs. 4-8). This is the
energy frame of :mod:`.hocking` (Kothera et al.; Hocking & Wereley, ref. [37])
with the two features of section 3.1 that the classic model lacks: the initial
gap delta between tube and braid (eq. (3)-(4)), and the tube inflating on its
own before it touches the braid (the elongation phase of Fig. 3).

The state of the active part (length ``la``; the two end frustums of length
phi keep their length) is the axial length and one number ``c`` that fixes the
incompressible wall, r(R)^2 = (R^2 + c) / lambda_z, lambda_z = la / la0, with
R the reference radius between r_i and r_o. The gas fills the bore,
V = pi la0 (r_i^2 + c). The braid, inextensible strands of length ba = la0 /
cos(theta_0) around a sleeve of rest radius r_o + delta, only holds the tube
in: its radius r_b(la)^2 = (r_o + delta)^2 (1 - (la / ba)^2) / sin^2(theta_0)
bounds the tube's outer radius, c <= c_b(la) = lambda_z r_b^2 - r_o^2. The
bladder (neo-Hookean thick wall, strain energy U(la, c) in closed form,
:func:`.hocking.wall_energy`) stores energy; nothing dissipates. With the
potential Pi = U - P V, the state at length ``la`` minimises Pi over
c <= c_b(la), and the force is dPi/dla along that minimum:

* **free tube** (the tube has not reached the braid): dU/dc = P pi la0
  fixes c, and F = dU/dla at that c (the braid is slack; the tube
  carries the load and, at low pressure, lengthens: the elongation of
  Fig. 3);
* **in contact** (c = c_b(la)): F = P (3 la^2 - ba^2) / (4 pi Na^2) +
  dU/dla along the braid, the ideal braid's force (Chou & Hannaford) plus
  the bladder's; the contact pressure is P - dU/dc / (pi la0) >= 0.

The critical pressure of eq. (4) is where the two meet: the pressure that
inflates the free tube at ``la`` to the braid's radius.

**The virtual-work bound.** On the contraction side (l <= l_0, the tube in
contact) the bladder's energy only grows as the muscle shortens (dU/dla <= 0)
and the frustums do not contract, so F(P, l) <= P (3 l^2 - b^2) / (4 pi N^2)
with the whole muscle's b = l_0 / cos(theta_0) and N (Fig. 4): what the gas
can deliver, minus the bladder's share (``tests/test_mpam_braid_energy.py``
checks it over the whole domain). A muscle stretched beyond l_0 pulls back
with the bladder's own elastic energy, which the gas term alone does not
contain.

**No friction.** The paper reports hysteresis within its error bars
(section 3); this law has none (loop width 0): a load held at a pressure is
held by the gas, the braid and the bladder only, never by a friction switch
(the paper-scheme's ``braid_friction`` is ignored here).

**Strands.** The strands are taken inextensible. With nylon at 2-4 GPa and
the captions' r_n = 0.04 mm, m = 30 strands carrying the 2-3 N of a
pressurised muscle stretch by under 1 % (:func:`strand_strain` reports the
figure for a state), which would lengthen the muscle by under 0.4 mm.

Units SI; contraction positive when the muscle shortens. Every function takes
numpy arrays (broadcasting) as well as scalars.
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
)
from .hocking import wall_energy

__all__ = ["BraidEnergyModel", "virtual_work_bound", "strand_strain"]

#: Complex-step size relative to the quantity (derivatives exact to rounding).
_H = 1e-30


@dataclass(frozen=True)
class _Geo:
    la0: float      # active length l_0 - 2 phi (m)
    ba: float       # strand length over it (m)
    rb2: float      # (r_o + delta)^2 / sin^2(theta_0) (m^2)
    k: float        # 4 pi Na^2 = ba^2 sin^2(theta_0) / (pi (r_o + delta)^2)
    ri: float
    ro: float
    phi: float
    la_lock: float  # ba / sqrt(3): the ideal braid's locking length
    la_max: float   # the braid closes the bore (energy diverges)
    c10: float      # neo-Hookean constant E / 6 (Pa)


def virtual_work_bound(muscle: MuscleGeometry, pressure_pa, length_m):
    """The ideal braid's force, P (3 l^2 - b^2) / (4 pi N^2) (N), Chou & Hannaford's eq. (5).

    ``b`` and ``N`` of the whole muscle (:attr:`MuscleGeometry.strand_length`,
    :attr:`MuscleGeometry.turns`, braid radius r_o + delta): what the gas can
    do through an inextensible braid, the upper bound of every conservative
    muscle of this geometry at lengths up to l_0.
    """
    b = muscle.strand_length
    k = 4.0 * math.pi * muscle.turns ** 2
    p = np.asarray(pressure_pa, dtype=float)
    length = np.asarray(length_m, dtype=float)
    return p * (3.0 * length * length - b * b) / k


@lru_cache(maxsize=256)
def _geo(muscle: MuscleGeometry) -> _Geo:
    from scipy.optimize import brentq

    th0 = muscle.braid_angle
    la0 = muscle.length - 2.0 * muscle.frustum_length
    ba = la0 / math.cos(th0)
    rb0 = muscle.outer_radius + muscle.initial_gap
    s2 = math.sin(th0) ** 2
    rb2 = rb0 * rb0 / s2
    k = ba * ba * s2 / (math.pi * rb0 * rb0)
    ri, ro = muscle.inner_radius, muscle.outer_radius

    def bore(la):  # c_b(la) + r_i^2: zero where the braid closes the bore
        return la / la0 * rb2 * (1.0 - (la / ba) ** 2) - ro * ro + ri * ri

    if bore(la0) <= 0.0:  # pragma: no cover - validated geometry keeps the bore open
        raise ConvergenceError("braid-energy model: the braid closes the bore at rest")
    la_max = brentq(bore, la0, ba * (1 - 1e-12), xtol=1e-16)
    return _Geo(la0=la0, ba=ba, rb2=rb2, k=k, ri=ri, ro=ro, phi=muscle.frustum_length,
                la_lock=ba / math.sqrt(3.0), la_max=la_max, c10=muscle.bladder_modulus / 6.0)


def _c_braid(g: _Geo, la):
    """c of a tube whose outer radius is the braid's at active length ``la``."""
    return la / g.la0 * g.rb2 * (1.0 - (la / g.ba) ** 2) - g.ro * g.ro


def _energy(g: _Geo, la, c):
    return wall_energy(g.la0, g.ri, g.ro, la / g.la0, c, g.c10, 0.0)


def _du_dc(g: _Geo, la, c):
    h = _H * g.ro * g.ro
    return np.imag(_energy(g, la, c + 1j * h)) / h


def _du_dla(g: _Geo, la, c):
    h = _H * g.la0
    return np.imag(_energy(g, la + 1j * h, c)) / h


def _inflation_pressure(g: _Geo, la, c):
    """Pressure (Pa) that holds a free tube at (la, c): dU/dc / (pi la0)."""
    return _du_dc(g, la, c) / (math.pi * g.la0)


def _free_c(g: _Geo, p: np.ndarray, la: np.ndarray, c_hi: np.ndarray) -> np.ndarray:
    """c of the free tube at pressure p and length la, below the braid's c_hi.

    Without pressure the stretched tube deforms homogeneously, r = R / sqrt(lambda_z):
    c = 0 is the exact root of dU/dc = 0 (the two logarithms of
    :func:`.hocking.wall_energy` cancel), so those points skip the root-find. The
    rod's unpressurised muscles are free tubes at every length it asks for, and
    this inner solve inside the outer one was most of a rod solve's cost.
    """
    c = np.zeros(p.shape)
    live = p != 0.0
    if np.any(live):
        pl, ll = p[live], la[live]
        lo = np.full(pl.shape, -g.ri * g.ri * (1.0 - 1e-9))

        def fun(x, idx):
            return _inflation_pressure(g, ll[idx], x) - pl[idx]

        c[live] = bracket_solve(fun, lo, c_hi[live], xtol=1e-24, rtol=1e-14).x
    return c


def _forces(g: _Geo, p: np.ndarray, la: np.ndarray):
    """(force N, contact bool, c) at pressure p and active length la (flat arrays)."""
    cb = _c_braid(g, la)
    contact = _inflation_pressure(g, la, cb) <= p
    force = np.empty(p.shape)
    c = cb.copy()
    if np.any(contact):
        i = contact
        hl = _H * g.la0
        lac = la[i] + 1j * hl
        du = np.imag(_energy(g, lac, _c_braid(g, lac))) / hl
        force[i] = p[i] * (3.0 * la[i] ** 2 - g.ba ** 2) / g.k + du
    if not np.all(contact):
        j = ~contact
        c[j] = _free_c(g, p[j], la[j], cb[j])
        force[j] = _du_dla(g, la[j], c[j])
    return force, contact, c


def _boundary(g: _Geo, la: np.ndarray):
    """(load N, pressure Pa) on the contact boundary at active length ``la``."""
    cb = _c_braid(g, la)
    return _du_dla(g, la, cb), _inflation_pressure(g, la, cb)


def _la_gap_closed(g: _Geo) -> float:
    """Active length at which the braid meets the stretched tube without pressure (c_b = 0)."""
    from scipy.optimize import brentq

    return brentq(lambda la: float(_c_braid(g, la)), g.la0, g.la_max, xtol=1e-16)


def strand_strain(muscle: MuscleGeometry, force_n, pressure_pa, braid_modulus_pa=None):
    """Strain of the braid's strands carrying a state's axial braid force (dimensionless).

    The braid carries the load plus the gas on the end plug, about
    F + P pi r_b^2 in contact; spread over m strands at angle theta_0 of
    cross-section pi r_n^2 and modulus E_nyl (the design's unless given).
    An upper estimate used to justify inextensible strands (module doc).
    """
    e = muscle.braid_modulus if braid_modulus_pa is None else braid_modulus_pa
    rb = muscle.braid_radius
    p = np.asarray(pressure_pa, dtype=float)
    axial = np.asarray(force_n, dtype=float) + p * math.pi * rb**2
    area = muscle.strand_count * math.pi * muscle.strand_radius ** 2
    return axial / (math.cos(muscle.braid_angle) * area * e)


class BraidEnergyModel(BaseMuscleModel):
    """Braid, gas and neo-Hookean bladder by energy, with the gap (module doc); no friction."""

    name = "braid-energy"

    def force(self, muscle: MuscleGeometry, pressure_pa, length_m) -> np.ndarray:
        """Axial tension (N) at pressure (Pa) and total length (m).

        Lengths from the locking length of the braid (plus the frustums) to the
        length at which the braid closes the bore. Negative where the muscle
        would have to be pushed to stay that short: a real muscle is slack there.
        """
        g = _geo(muscle)
        p = check_pressure(pressure_pa)
        lo, hi = 2.0 * g.phi + g.la_lock, 2.0 * g.phi + g.la_max
        length = check_range("length", length_m, "mm", lo, hi, high_open=True,
                             scale=1 / MM)
        p, length = broadcast_inputs(p, length)
        shape = p.shape
        f, _, _ = _forces(g, p.ravel(), (length - 2.0 * g.phi).ravel())
        return f.reshape(shape)

    def _solve(self, muscle: MuscleGeometry, p: np.ndarray, f: np.ndarray):
        g = _geo(muscle)
        shape = p.shape
        p, f = p.ravel(), f.ravel()
        lo = np.full(p.shape, g.la_lock)
        # Near the bore closing the force diverges, which slows the bracket down:
        # start from a 3 % stretch, which holds every load but the largest.
        mid = np.full(p.shape, min(1.03 * g.la0, g.la_max * (1.0 - 1e-9)))
        f_mid = _forces(g, p, mid)[0] - f
        hi = np.where(f_mid >= 0.0, mid, g.la_max * (1.0 - 1e-9))
        lo = np.where(f_mid >= 0.0, lo, mid)

        def fun(x, idx):
            return _forces(g, p[idx], x)[0] - f[idx]

        res = bracket_solve(fun, lo, hi, xtol=1e-12, rtol=1e-14)
        if not np.all(res.converged):
            i = int(np.argmin(res.converged))
            raise ConvergenceError(f"braid-energy model: no equilibrium at {p[i] / KPA:.6g} "
                                   f"kPa, {f[i]:.6g} N")
        return g, res, shape

    def contraction(self, muscle: MuscleGeometry, pressure_pa, force_n=0.0) -> np.ndarray:
        """l_0 - l (m): the length at which :meth:`force` equals the load."""
        p, f = broadcast_inputs(check_pressure(pressure_pa), check_force(force_n))
        g, res, shape = self._solve(muscle, p, f)
        return (g.la0 - res.x).reshape(shape)

    def critical_pressure(self, muscle: MuscleGeometry, force_n=0.0) -> np.ndarray:
        """Pressure (Pa) at which the tube reaches the braid, under load ``force_n`` (N).

        Eq. (3)-(4) in this frame. On the contact boundary c = c_b(la) both
        branches hold, so it is the curve la -> (F, P) = (dU/dla at fixed c,
        dU/dc / (pi la0)) in closed form; the load is solved for la. Zero for
        loads that close the gap without pressure (:func:`gap_closing_load`).
        """
        f = check_force(force_n)
        shape = f.shape
        fl = f.ravel()
        g = _geo(muscle)
        la_close = _la_gap_closed(g)
        out = np.zeros(fl.shape)
        below = fl < _boundary(g, np.array([la_close]))[0][0]
        if np.any(below):
            fb = fl[below]
            lo = np.full(fb.shape, g.la_lock)
            hi = np.full(fb.shape, la_close)

            def fun(x, idx):
                return _boundary(g, x)[0] - fb[idx]

            res = bracket_solve(fun, lo, hi, xtol=1e-15, rtol=1e-15)
            out[below] = np.maximum(_boundary(g, res.x)[1], 0.0)
        return out.reshape(shape)

    def fast_table(self, muscle: MuscleGeometry, pressure_max: float, force_max: float,
                   tolerance: float):
        """Bicubic table cut at the critical pressure (:func:`_fast_table`)."""
        return _fast_table(self, muscle, pressure_max, force_max, tolerance)

    def _critical_pressure_reference(self, muscle: MuscleGeometry, force_n: float) -> float:
        """The same by bisection in pressure on the contact test of full solves (the reference)."""
        lo, hi = 0.0, 2e6
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            if bool(_contact_at(self, muscle, mid, force_n)):
                hi = mid
            else:
                lo = mid
        return 0.5 * (lo + hi)

    def state(self, muscle: MuscleGeometry, pressure_pa, force_n=0.0) -> MuscleState:
        p, f = broadcast_inputs(check_pressure(pressure_pa), check_force(force_n))
        g, res, shape = self._solve(muscle, p, f)
        la = res.x
        _, contact, c = _forces(g, p.ravel(), la)
        contact_p = np.where(contact, p.ravel() - _inflation_pressure(g, la, c), 0.0)
        r_b = np.sqrt(np.maximum(g.rb2 * (1.0 - (la / g.ba) ** 2), 0.0))
        sin_th = np.clip(r_b / math.sqrt(g.rb2), 0.0, 1.0)
        crit = self.critical_pressure(muscle, f)
        # As for the improved model: the phases of section 3.1 are before and after
        # the tube touches the braid (eq. (3)-(4) and (5)-(7)).
        phase = np.where(contact.reshape(shape), "contraction", "elongation")
        return MuscleState(
            model=self.name, pressure_pa=p, force_n=f, contraction_m=(g.la0 - la).reshape(shape),
            length_m=(la + 2.0 * g.phi).reshape(shape),
            braid_angle_rad=np.arcsin(sin_th).reshape(shape), phase=phase,
            critical_pressure_pa=crit, contact_pressure_pa=contact_p.reshape(shape),
            converged=bool(np.all(res.converged)), iterations=res.iterations,
            residual=float(np.max(np.abs(res.fx))),
        )


def _contact_at(model: BraidEnergyModel, muscle: MuscleGeometry, p, f) -> np.ndarray:
    g, res, shape = model._solve(muscle, *broadcast_inputs(p, f))
    _, contact, _ = _forces(g, np.broadcast_to(np.asarray(p, dtype=float), shape).ravel(), res.x)
    return contact.reshape(shape)


def gap_closing_load(model: BraidEnergyModel, muscle: MuscleGeometry) -> float:
    """The load (N) that closes the gap without pressure: the stretched tube meets the braid."""
    g = _geo(muscle)
    return float(_boundary(g, np.array([_la_gap_closed(g)]))[0][0])


def _fast_table(self, muscle: MuscleGeometry, pressure_max: float, force_max: float,
                tolerance: float):
    """A bicubic table cut at the critical pressure (the tube meeting the braid).

    :func:`softcath.mpam.fast_contraction` builds it (a few seconds, cached per muscle).
    """
    from .fast import build_table

    f_close = gap_closing_load(self, muscle)

    def corner(f):
        return self.critical_pressure(muscle, f)

    # Above the gap-closing load the curve is smooth but steep at low pressure for
    # small loads (the stretched tube giving way to contraction): more load cells there.
    cuts = [c for c in (f_close, 5 * f_close, 25 * f_close) if 0.0 < c < force_max]
    edges = [0.0] + cuts + [force_max]
    pieces = [(lo, hi, corner if k == 0 and cuts else None)
              for k, (lo, hi) in enumerate(zip(edges[:-1], edges[1:], strict=True))]
    if not cuts:
        pieces = [(0.0, force_max, corner)]
    return build_table(lambda p, f: self.contraction(muscle, p, f), pieces, pressure_max,
                       force_max, tolerance=tolerance)

