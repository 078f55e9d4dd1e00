"""The equations of the paper's improved MPAM model (section 3.1, eq. (1)-(7)).

Per-muscle constants (:func:`_const`), the tube before contact (eq. (3)-(4)),
the critical pressure, the Lame solve in contact (eq. (2), (5)), the contact
area (eq. (7)), the contact residual, the rod limit and the stuck stiffness of
the load path. Each function takes ``xp`` = ``math`` (floats, the scalar
reference) or ``numpy`` (arrays, the vectorized solver) where both use it.
The derivation and every choice: :mod:`softcath.mpam.thick_cylinder` and
docs/mpam-model.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from ...design import MuscleGeometry

__all__ = ["CONTACT_LAWS", "stuck_stiffness", "rod_load"]

#: The two readings of eq. (7)'s cylinder term (see the module docstring).
CONTACT_LAWS = ("full", "crossover")

#: Angles bracketing the contact solution: the tube cannot be squeezed below
#: the lower one, and beyond the upper one the braid is far past locking.
_THETA_HI = math.radians(75.0)

#: Fixed-point sweeps for the strand stretch in the vectorized residual (the
#: map contracts by about dF_b/dlambda / (m E_nyl A_nyl cos) ~ 0.03 per sweep).
_LAMBDA_SWEEPS = 5


@dataclass(frozen=True)
class _Const:
    """Per-muscle constants of the equations, in SI."""

    l0: float
    ri: float
    ro: float
    r0: float          # braid radius at rest, r_o + delta
    a0: float          # r_o^2 - r_i^2
    k: float           # r_i^2 / a0
    q: float           # r_o^2 / a0
    cos0: float
    sin0: float
    e: float           # E of the silicone
    nu: float
    kb: float          # m A_nyl E_nyl (N)
    phi: float
    kappa: float       # N/m, inf for no growth
    mu: float
    sin2min: float     # sin(2 theta_min) of eq. (7), at most 1
    po_den: float      # (1 - 2 nu) q + k
    theta_lo: float
    f_break: float     # load that closes the gap at zero pressure (N)
    c3_break: float    # axial strain of the tube at that point
    crit_slope: float  # d P_c / d F at f_break (Pa/N, negative)


@lru_cache(maxsize=256)
def _const(muscle: MuscleGeometry) -> _Const:
    ri, ro, d = muscle.inner_radius, muscle.outer_radius, muscle.initial_gap
    a0 = ro * ro - ri * ri
    nu = muscle.poisson_ratio
    k, q = ri * ri / a0, ro * ro / a0
    c = dict(
        l0=muscle.length, ri=ri, ro=ro, r0=ro + d, a0=a0, k=k, q=q,
        cos0=math.cos(muscle.braid_angle), sin0=math.sin(muscle.braid_angle),
        e=muscle.bladder_modulus, nu=nu,
        kb=muscle.strand_count * math.pi * muscle.strand_radius**2 * muscle.braid_modulus,
        phi=muscle.frustum_length, kappa=muscle.frustum_growth, mu=muscle.braid_friction,
        sin2min=min(1.0, muscle.strand_radius * muscle.strand_count / (math.pi * ro)),
        po_den=(1.0 - 2.0 * nu) * q + k,
    )
    # Smallest angle with a physical tube: where the braid has squeezed the
    # (incompressible) wall into a solid rod, r^2 = (r_o^2 - r_i^2) / (1 + c_3).
    def inner2(th):
        r = c["r0"] * math.sin(th) / c["sin0"]
        return r * r - a0 / (math.cos(th) / c["cos0"])

    from scipy.optimize import brentq

    lo = brentq(inner2, 1e-3, muscle.braid_angle, xtol=1e-15)
    # The load that closes the gap without pressure (eq. (4) at P = 0): the
    # tube stretched by F (c_3 = F / (pi a_0 E), eps_theta = -nu c_3) meets the
    # braid, which lengthens with it and narrows. Beyond it P_c < 0.
    tmp = _Const(theta_lo=lo + 1e-7, f_break=0.0, c3_break=0.0, crit_slope=0.0, **c)
    c3_b = brentq(lambda x: c["ro"] * (1.0 - nu * x) - _braid_radius(tmp, x, math), 0.0,
                  _braid_straight(tmp), xtol=1e-16) if d > 0.0 else 0.0
    f_break = math.pi * a0 * c["e"] * c3_b
    tmp = _Const(theta_lo=lo + 1e-7, f_break=f_break, c3_break=c3_b, crit_slope=0.0, **c)
    slope = -1.0
    if f_break > 0.0:
        h = f_break * 1e-6
        slope = min(-1.0, (0.0 - _critical_root(tmp, f_break - h, math)) / h)
    return _Const(theta_lo=lo + 1e-7, f_break=f_break, c3_break=c3_b, crit_slope=slope, **c)


# --------------------------------------------------------------------------- equations

def _braid_straight(c: _Const) -> float:
    """c_3 at which an unstretched braid that follows the tube is straight (radius 0)."""
    return 1.0 / c.cos0 - 1.0


def _braid_radius(c: _Const, c3, xp):
    """Radius of the slack braid that follows the tube's length (eq. (4)'s right side)."""
    x = 1.0 - (c.cos0 * (1.0 + c3)) ** 2
    x = xp.maximum(x, 0.0) if xp is np else max(x, 0.0)
    return c.r0 * xp.sqrt(x) / c.sin0


def _precontact(c: _Const, p, f):
    """(c_3, eps_theta(r_o)) of the free tube before contact, linear in P and F.

    P_o = 0 and the wall carries the plug force and the load,
    sigma_z = P r_i^2 / a_0 + F / (pi a_0) (the paper's P_s, with the load over
    the wall's section); Lame: c_3 = (sigma_z - 2 nu A) / E,
    eps_theta = ((1 - nu) A - nu sigma_z + (1 + nu) B / r_o^2) / E, A = B / r_o^2 = k P.
    """
    sz = c.k * p + f / (math.pi * c.a0)
    c3 = (sz - 2.0 * c.nu * c.k * p) / c.e
    eo = (2.0 * c.k * p - c.nu * sz) / c.e
    return c3, eo


def _critical(c: _Const, f, xp):
    """Signed critical pressure of eq. (4) (Pa), negative where the load closed the gap.

    Below the gap-closing load ``c.f_break`` it is the positive root of eq. (4)
    squared, a quadratic in P (both strains are linear in P); above it the
    squared equation has spurious roots (the linear tube's radius would turn
    negative long before) and only the sign matters: the tangent line at
    ``f_break`` continues it (C1, negative).
    """
    if xp is np:
        f = np.asarray(f, dtype=float)
        root = _critical_root(c, np.minimum(f, c.f_break), np)
        return np.where(f < c.f_break, root, c.crit_slope * (f - c.f_break))
    if f < c.f_break:
        return _critical_root(c, f, math)
    return c.crit_slope * (f - c.f_break)


def _critical_root(c: _Const, f, xp):
    """The positive root of eq. (4) squared: r_o (1 + eo)^2 ... = braid radius^2."""
    alpha = (2.0 - c.nu) * c.k / c.e
    beta = -c.nu / (math.pi * c.a0 * c.e)
    gamma = (1.0 - 2.0 * c.nu) * c.k / c.e
    eta = 1.0 / (math.pi * c.a0 * c.e)
    a1 = (c.ro * c.sin0 / c.r0) ** 2
    a2 = c.cos0 * c.cos0
    u = 1.0 + beta * f
    w = 1.0 + eta * f
    qa = a1 * alpha * alpha + a2 * gamma * gamma
    qb = a1 * u * alpha + a2 * w * gamma
    qc = a1 * u * u + a2 * w * w - 1.0
    disc = qb * qb - qa * qc
    root = xp.sqrt(xp.maximum(disc, 0.0) if xp is np else max(disc, 0.0))
    return (-qb + root) / qa


def _tube(c: _Const, lam, cos_t, sin_t, p, f):
    """Tube in contact with a braid at angle theta and strand stretch lam: the Lame solve.

    Returns (length, c_3, r, P_o, sigma_z, F_b): kinematics of eq. (5), P_o and
    sigma_z from the two Lame strain equations (eq. (2), reference radii), and
    the braid's tension from the end plug's axial equilibrium on the current
    geometry (bore r_i'^2 = r^2 - a_0 / (1 + c_3), incompressible wall).
    """
    length = lam * c.l0 * cos_t / c.cos0
    c3 = length / c.l0 - 1.0
    r = lam * c.r0 * sin_t / c.sin0
    eo = r / c.ro - 1.0
    po = (2.0 * (1.0 - c.nu) * c.k * p - c.e * (eo + c.nu * c3) / (1.0 + c.nu)) / c.po_den
    sz = c.e * c3 + 2.0 * c.nu * (c.k * p - c.q * po)
    wall = c.a0 / (1.0 + c3)
    fb = p * math.pi * (r * r - wall) + f - sz * math.pi * wall
    return length, c3, r, po, sz, fb


def _area(c: _Const, c3, r, sin_t, cos_t, phi, chi_mode: str, xp):
    """Contact area S of eq. (7) (m^2); chi = 1 or the cross-over share (module doc)."""
    if chi_mode == "full":
        chi = 1.0
    else:
        chi = (c.sin2min / (2.0 * sin_t * cos_t)) ** 2
        chi = xp.minimum(chi, 1.0) if xp is np else min(chi, 1.0)
    return 2.0 * math.pi * (1.0 + c3) * (chi * r * (c.l0 - 2.0 * phi) + (c.r0 + r) * phi)


def _contact(c: _Const, theta, p, f, phi, chi_mode: str, xp, sweeps: int | None):
    """Residual P_o - F_r / S (Pa) of the contact phase at angle theta, and the terms.

    ``xp`` is ``math`` (floats) or ``numpy`` (arrays). ``sweeps=None`` iterates
    the strand stretch to convergence (the scalar reference), an integer does
    that many fixed-point sweeps (the vectorized path).
    """
    cos_t, sin_t = xp.cos(theta), xp.sin(theta)
    lam = 1.0
    n = 0
    while True:
        fb = _tube(c, lam, cos_t, sin_t, p, f)[5]
        lam_new = 1.0 + fb / (c.kb * cos_t)
        n += 1
        done = (abs(lam_new - lam) < 1e-15 or n > 200) if sweeps is None else n >= sweeps
        lam = lam_new
        if done:
            break
    length, c3, r, po, _, fb = _tube(c, lam, cos_t, sin_t, p, f)
    # A braid cannot push: where equilibrium would need compression in it, it
    # is slack and presses nothing (this also removes a spurious second root
    # at large angles, where the over-expanded tube would pull the braid out).
    fr = (xp.maximum(fb, 0.0) if xp is np else max(fb, 0.0)) * (length / r) * (sin_t / cos_t) ** 2
    area = _area(c, c3, r, sin_t, cos_t, phi, chi_mode, xp)
    return po - fr / area, dict(length=length, radius=r, contact_pressure=po, fb=fb, fr=fr,
                                area=area, stretch=lam)


def _rod_load(c: _Const, p, phi, chi_mode: str, xp):
    """Load F (N) at which the contact root reaches the rod limit theta_lo (see ``rod_load``).

    At theta_lo, residual = 0 is affine in F for a fixed strand stretch:
    F_b = P_o S / ((l / r) tan^2 theta); the stretch is iterated with it.
    """
    th = c.theta_lo
    cos_t, sin_t = math.cos(th), math.sin(th)
    lam = 1.0
    for _ in range(30):
        length, c3, r, po, _, fb0 = _tube(c, lam, cos_t, sin_t, p, 0.0)
        area = _area(c, c3, r, sin_t, cos_t, phi, chi_mode, xp)
        fb = po * area / ((length / r) * (sin_t / cos_t) ** 2)
        lam = 1.0 + fb / (c.kb * cos_t)
    # F_b = fb0 + F, so the load is what is missing from the zero-load tension.
    return fb - fb0


def rod_load(muscle: MuscleGeometry, pressure_pa, contact: str = "full"):
    """Load (N) above which the frictionless braid squeezes the wall solid at this pressure.

    Beyond it the contact equilibrium has no root above theta_lo, the angle at
    which the incompressible wall fills the bore, and the model holds the
    muscle there (large loads at low pressure).
    """
    c = _const(muscle)
    return _rod_load(c, np.asarray(pressure_pa, dtype=float), c.phi, contact, np)


def stuck_stiffness(muscle: MuscleGeometry, theta, length):
    """Axial stiffness (N/m) of strands and tube at a held braid angle: eq. (6)'s parallel path.

    k_s = (m A_nyl E_nyl cos(theta) + E pi (r_o^2 - r_i^2) / (1 + c_3)) / l, with
    1 + c_3 = l / l_0 (module docstring, load path).
    """
    c = _const(muscle)
    return (c.kb * np.cos(theta) + c.e * math.pi * c.a0 * c.l0 / length) / length
