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
    newton_solve,
)
from .hocking import wall_energy

__all__ = ["BraidEnergyModel", "virtual_work_bound", "strand_strain"]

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
    a0: float       # r_o^2 - r_i^2 (m^2)
    log_r: float    # ln(r_o / r_i)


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
                la_lock=ba / math.sqrt(3.0), la_max=la_max, c10=muscle.bladder_modulus / 6.0,
                a0=ro * ro - ri * ri, log_r=math.log(ro / ri))


def _c_braid(g: _Geo, la):
    """c of a tube whose outer radius is the braid's at active length ``la``."""
    return la / g.la0 * g.rb2 * (1.0 - (la / g.ba) ** 2) - g.ro * g.ro


def _energy(g: _Geo, la, c):
    """The bladder's strain energy U (J) at active length ``la`` and wall state ``c``.

    :func:`.hocking.wall_energy` itself; the solves below use its derivatives in
    closed form (:func:`_wall`), and the tests check those against complex-step
    derivatives of this function.
    """
    return wall_energy(g.la0, g.ri, g.ro, la / g.la0, c, g.c10, 0.0)


def _wall(g: _Geo, c, log=np.log):
    """``S(c)`` and its first two derivatives, with ``U = pi c10 la0 (S la0 / la + a0 (lz^2 - 3))``.

    ``S = 2 a0 + 2 c ln(r_o / r_i) - c ln((r_o^2 + c) / (r_i^2 + c))`` is the
    wall's integral of the hoop and radial stretches (:func:`.hocking.wall_energy`,
    neo-Hookean). ``S'' = a0 (A r_i^2 + B r_o^2) / (A B)^2 > 0`` with
    ``A = r_o^2 + c``, ``B = r_i^2 + c``: the inflation pressure rises
    monotonically with ``c``, so the free tube's ``c`` is a unique root.
    Arrays, or a float with ``log=math.log`` (a few points cost less in plain
    floats than in numpy's per-call overhead).
    """
    big = g.ro * g.ro + c
    small = g.ri * g.ri + c
    ab = big * small
    log_ratio = log(big / small)
    s = 2.0 * g.a0 + 2.0 * c * g.log_r - c * log_ratio
    s_c = 2.0 * g.log_r - log_ratio + c * g.a0 / ab
    s_cc = g.a0 * (big * g.ri * g.ri + small * g.ro * g.ro) / (ab * ab)
    return s, s_c, s_cc


def _inflation_pressure(g: _Geo, la, c):
    """Pressure (Pa) that holds a free tube at (la, c): dU/dc / (pi la0) = c10 S'(c) la0 / la."""
    return g.c10 * _wall(g, c)[1] * g.la0 / la


def _du_dla(g: _Geo, la, c):
    """dU/dla (N) at fixed ``c`` (:func:`_wall`)."""
    return math.pi * g.c10 * (2.0 * g.a0 * la / g.la0 - _wall(g, c)[0] * (g.la0 / la) ** 2)


def _free_c(g: _Geo, p: np.ndarray, la: np.ndarray, c_hi: np.ndarray) -> np.ndarray:
    """c of the free tube at pressure p and length la, below the braid's c_hi.

    The root of ``S'(c) = p la / (c10 la0)`` (:func:`_wall`). For c >= 0,
    ``S''`` falls as c grows (``d ln S''/dc < 0`` there because r_i < r_o),
    so ``S'`` is rising and concave: Newton's method started at or below the
    root climbs to it monotonically and never passes it (nor the braid's c_hi
    above it), so it needs no bracket. The start, the tangent at c = 0,
    ``c = target / S''(0)`` with ``S''(0) = 2 a0 / (r_i r_o)^2``, lies below the
    root by that concavity. Without pressure the stretched tube deforms
    homogeneously, r = R / sqrt(lambda_z): c = 0 is the exact root (the two
    logarithms cancel), taken without iterating; the rod's unpressurised
    muscles are free tubes at every length it asks for.
    """
    c = np.zeros(p.shape)
    live = np.flatnonzero(p != 0.0)
    if live.size == 0:
        return c
    target = p[live] * la[live] / (g.c10 * g.la0)
    if live.size <= 4:   # a rod solve's few muscles: the same iteration in plain floats
        x = np.array([_newton_from_below(g, t, math.log, abs, bool) for t in target.tolist()])
    else:
        x = _newton_from_below(g, target, np.log, np.abs, np.all)
    c[live] = np.minimum(x, c_hi[live])
    return c


def _newton_from_below(g: _Geo, target, log, absolute, every):
    """The root of ``S'(c) = target`` from the tangent at c = 0 (:func:`_free_c`); the
    functions are numpy's for arrays, or ``math.log``, ``abs``, ``bool`` for one float."""
    x = target * (g.ri * g.ro) ** 2 / (2.0 * g.a0)
    # S' carries the rounding of 2 ln(r_o/r_i) - ln(A/B) (about 1e-16 of it), a
    # few 1e-23 m^2 in c: the absolute tolerance sits above that.
    atol = 1e-14 * g.ri * g.ri
    for _ in range(60):
        _, s_c, s_cc = _wall(g, x, log)
        step = (target - s_c) / s_cc
        x = x + step
        if every(absolute(step) <= atol + 1e-14 * absolute(x)):
            return x
    raise ConvergenceError(  # pragma: no cover - monotone Newton on a concave rising function
        "braid-energy model: the free tube's wall did not converge")


def _forces(g: _Geo, p: np.ndarray, la: np.ndarray, slope: bool = False):
    """(force N, contact bool, c) at pressure p and active length la (flat arrays).

    With ``slope`` also dF/dla (N/m) as a fourth item, in closed form: along
    the braid ``c = c_b(la)``; on the free tube ``dc/dla = p / (c10 la0 S'')``
    from differentiating its inflation balance.
    """
    cb = _c_braid(g, la)
    s, s_c, s_cc = _wall(g, cb)
    ratio = g.la0 / la
    contact = g.c10 * s_c * ratio <= p
    scale = math.pi * g.c10
    # Braid radius: c_b = lz r_b2 (1 - la^2 / ba^2) - r_o^2, and its first two derivatives.
    cb1 = g.rb2 / g.la0 * (1.0 - 3.0 * (la / g.ba) ** 2)
    c = cb
    if not contact.all():
        j = ~contact
        c = cb.copy()
        c[j] = _free_c(g, p[j], la[j], cb[j])
        s, s_c, s_cc = _wall(g, c)
    u_la = scale * (2.0 * g.a0 * la / g.la0 - s * ratio * ratio)   # dU/dla at fixed c
    u_c = scale * g.la0 * s_c * ratio                               # dU/dc
    gas = p * (3.0 * la * la - g.ba * g.ba) / g.k
    force = np.where(contact, gas + u_la + u_c * cb1, u_la)
    if not slope:
        return force, contact, c
    u_lala = scale * (2.0 * g.a0 / g.la0 + 2.0 * s * ratio * ratio / la)
    u_lac = -scale * s_c * ratio * ratio
    u_cc = scale * g.la0 * s_cc * ratio
    cb2 = -6.0 * g.rb2 * la / (g.la0 * g.ba * g.ba)
    on_braid = 6.0 * p * la / g.k + u_lala + 2.0 * u_lac * cb1 + u_cc * cb1 * cb1 + u_c * cb2
    free = u_lala + u_lac * p / (g.c10 * g.la0 * s_cc)
    return force, contact, c, np.where(contact, on_braid, free)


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
    force_marks_slack = True  # the force rises with the length, zero at the free length

    def force(self, muscle: MuscleGeometry, pressure_pa, length_m) -> np.ndarray:
        """Axial tension (N) at pressure (Pa) and total length (m).

        Lengths from the locking length of the braid (plus the frustums) to the
        length at which the braid closes the bore. Negative where the muscle
        would have to be pushed to stay that short: a real muscle is slack there.
        """
        g = _geo(muscle)
        p, length = self._checked(g, pressure_pa, length_m)
        shape = p.shape
        f, _, _ = _forces(g, p.ravel(), (length - 2.0 * g.phi).ravel())
        return f.reshape(shape)

    def force_and_slope(self, muscle: MuscleGeometry, pressure_pa, length_m):
        """:meth:`force` and its slope dF/dL (N/m) in closed form (:func:`_forces`)."""
        g = _geo(muscle)
        p, length = self._checked(g, pressure_pa, length_m)
        shape = p.shape
        f, _, _, slope = _forces(g, p.ravel(), (length - 2.0 * g.phi).ravel(), slope=True)
        return f.reshape(shape), slope.reshape(shape)

    @staticmethod
    def _checked(g: _Geo, pressure_pa, length_m):
        p = check_pressure(pressure_pa)
        lo, hi = 2.0 * g.phi + g.la_lock, 2.0 * g.phi + g.la_max
        length = check_range("length", length_m, "mm", lo, hi, high_open=True,
                             scale=1 / MM)
        return broadcast_inputs(p, length)

    def _solve(self, muscle: MuscleGeometry, p: np.ndarray, f: np.ndarray):
        """Active lengths at which the force equals the loads, by :func:`newton_solve`.

        The force rises with the length from the braid's locking length to the
        bore closing (where it diverges), with the closed-form slope of
        :func:`_forces`; the first guess is the rest length.
        """
        g = _geo(muscle)
        shape = p.shape
        p, f = p.ravel(), f.ravel()
        lo = np.full(p.shape, g.la_lock)
        hi = np.full(p.shape, g.la_max * (1.0 - 1e-9))

        def fun(x, idx):
            force, _, _, slope = _forces(g, p[idx], x, slope=True)
            return force - f[idx], slope

        res = newton_solve(fun, lo, hi, np.full(p.shape, g.la0), xtol=1e-15, rtol=1e-14)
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

