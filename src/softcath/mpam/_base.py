"""What every MPAM model shares: the result dataclass, the protocol, input checks, a solver.

All quantities are SI: pressures in Pa, forces in N, lengths in m, angles in
rad. Contraction is positive when the muscle shortens (docs/architecture.md, frames).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from ..design import MuscleGeometry
from ..errors import InputError, check_range
from ..units import KPA, MM

__all__ = [
    "MuscleState",
    "MuscleModel",
    "BaseMuscleModel",
    "ScalarContraction",
    "PHASES",
    "check_pressure",
    "check_force",
    "check_length",
    "broadcast_inputs",
    "phase_labels",
    "bracket_solve",
    "newton_solve",
    "BracketResult",
    "StiffnessCurve",
    "stiffness_curve",
]

#: The two phases of a muscle's pressure-deformation curve (paper, Fig. 3).
PHASES = ("elongation", "contraction")


@dataclass(frozen=True)
class MuscleState:
    """The detailed solution of one model at one or many (pressure, load) points.

    Arrays broadcast against each other (the shape of ``pressure_pa`` and
    ``force_n`` broadcast together); scalars come back as 0-d arrays.

    Attributes:
        model: name of the model that produced the state.
        pressure_pa: gauge pressure P_i inside the muscle (Pa).
        force_n: axial tensile load F on the muscle (N).
        contraction_m: l_0 - l, positive when the muscle shortens (m).
        length_m: final length l of the muscle (m).
        braid_angle_rad: braid angle theta after deformation, from the axis (rad).
        phase: ``"elongation"`` below the critical pressure, ``"contraction"`` above.
        critical_pressure_pa: pressure below which the muscle lengthens under this
            load (Pa); for the improved model the contact pressure of eq. (3)-(4).
        contact_pressure_pa: pressure between tube and braid, ``P_o`` of eq. (2)
            (Pa); zero before contact, NaN for models without a tube.
        converged: every point reached the solver tolerance.
        iterations: largest number of solver iterations over the points.
        residual: largest absolute residual of the equilibrium equation over the
            points, in the unit of that model's equation (Pa or N).
    """

    model: str
    pressure_pa: np.ndarray
    force_n: np.ndarray
    contraction_m: np.ndarray
    length_m: np.ndarray
    braid_angle_rad: np.ndarray
    phase: np.ndarray
    critical_pressure_pa: np.ndarray
    contact_pressure_pa: np.ndarray
    converged: bool
    iterations: int
    residual: float


#: A closed form ``(pressure_pa, force_n) -> contraction_m`` for one point, in plain ``math``.
ScalarContraction = Callable[[float, float], float]


@runtime_checkable
class MuscleModel(Protocol):
    """What every MPAM model provides (``ideal``, ``tondu``, ``hocking``, ``improved``).

    The first four methods are the model. ``force_and_slope`` serves the rod's
    Newton solves (:mod:`softcath.kinematics.rod`); the last two are the fast
    paths of :func:`softcath.mpam.fast_contraction`, which a model may decline
    (return None). :class:`BaseMuscleModel` gives all three their defaults, so a
    new model that subclasses it writes only the first four.
    """

    name: str

    def contraction(self, muscle: MuscleGeometry, pressure_pa, force_n=0.0) -> np.ndarray:
        """Contraction l_0 - l (m, positive = shortening) at pressure (Pa) and axial load (N)."""
        ...

    def force(self, muscle: MuscleGeometry, pressure_pa, length_m) -> np.ndarray:
        """Axial tension (N) the muscle exerts when held at ``length_m`` (m) at pressure (Pa)."""
        ...

    def state(self, muscle: MuscleGeometry, pressure_pa, force_n=0.0) -> MuscleState:
        """The full :class:`MuscleState` at pressure (Pa) and axial load (N)."""
        ...

    def critical_pressure(self, muscle: MuscleGeometry, force_n=0.0) -> np.ndarray:
        """Pressure (Pa) below which the muscle lengthens under axial load ``force_n`` (N)."""
        ...

    def force_and_slope(self, muscle: MuscleGeometry, pressure_pa, length_m
                        ) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`force` (N) and its slope dF/dL (N/m) at fixed pressure, for Newton solves."""
        ...

    def scalar_contraction(self, muscle: MuscleGeometry) -> ScalarContraction | None:
        """The model's closed form for one point in plain ``math``, or None if it has none."""
        ...

    def fast_table(self, muscle: MuscleGeometry, pressure_max: float, force_max: float,
                   tolerance: float):
        """An evaluator with ``eval_scalar(p, f)``, ``eval_array(p, f)``, ``max_error``
        (m) and ``pressure_max``/``force_max``, covering [0, pressure_max] Pa x
        [0, force_max] N to ``tolerance`` (m); or None: then every point is solved
        directly."""
        ...


class BaseMuscleModel:
    """Defaults of the optional :class:`MuscleModel` methods; subclass it for a new model.

    No closed form; a bicubic table of :func:`softcath.mpam.fast.build_table`
    over the model's own :meth:`contraction` (smooth in pressure and load; a
    model with a corner inside the range overrides :meth:`fast_table`, as the
    improved model does).
    """

    #: True when :meth:`force` accepts every length from the braid's locking length
    #: up and is <= 0 exactly at and below the free length (the force rises with the
    #: length): the rod then tells a slack muscle by its force, without solving for
    #: the free lengths (:class:`softcath.kinematics.tendons.TendonLaw`).
    force_marks_slack = False

    def force_and_slope(self, muscle: MuscleGeometry, pressure_pa, length_m
                        ) -> tuple[np.ndarray, np.ndarray]:
        """Force and a forward-difference slope over 1e-9 of the length (one call of
        :meth:`force`); a model with a closed-form slope overrides it."""
        p, length = broadcast_inputs(pressure_pa, length_m)
        dl = 1e-9 * np.maximum(length, 1e-3)
        both = np.asarray(self.force(muscle, np.concatenate([p.ravel(), p.ravel()]),
                                     np.concatenate([length.ravel(), (length + dl).ravel()])),
                          dtype=float)
        f, f_dl = both[:p.size].reshape(p.shape), both[p.size:].reshape(p.shape)
        return f, (f_dl - f) / dl

    def scalar_contraction(self, muscle: MuscleGeometry) -> ScalarContraction | None:
        return None

    def fast_table(self, muscle: MuscleGeometry, pressure_max: float, force_max: float,
                   tolerance: float):
        from .fast import build_table

        return build_table(lambda p, f: self.contraction(muscle, p, f), [(0.0, force_max, None)],
                           pressure_max, force_max, tolerance=tolerance)


# --------------------------------------------------------------------------- input checks

def check_pressure(pressure_pa) -> np.ndarray:
    """Pressures as a float array; NaN, infinite or negative values raise :class:`InputError`."""
    return check_range("pressure", pressure_pa, "kPa", 0.0, None, scale=1 / KPA)


def check_force(force_n) -> np.ndarray:
    """Axial loads as a float array; a muscle only takes tension, so ``force >= 0`` N."""
    return check_range("axial force", force_n, "N", 0.0, None)


def check_length(muscle: MuscleGeometry, length_m) -> np.ndarray:
    """Lengths a braid of this muscle can reach: (0, b] with b = l_0 / cos(theta_0)."""
    return check_range("length", length_m, "mm", 0.0, muscle.strand_length, low_open=True,
                       scale=1 / MM)


def broadcast_inputs(a, b) -> tuple[np.ndarray, np.ndarray]:
    """Broadcast two checked arrays, reporting a shape mismatch as :class:`InputError`."""
    try:
        return np.broadcast_arrays(np.asarray(a, dtype=float), np.asarray(b, dtype=float))
    except ValueError:
        raise InputError(f"pressure and force shapes {np.shape(a)} and {np.shape(b)} do not "
                         "broadcast together") from None


def phase_labels(pressure: np.ndarray, critical: np.ndarray) -> np.ndarray:
    """``"elongation"`` where ``pressure <= critical``, ``"contraction"`` elsewhere."""
    return np.where(np.asarray(pressure) <= np.asarray(critical), PHASES[0], PHASES[1])


# --------------------------------------------------------------------------- solver

@dataclass(frozen=True)
class BracketResult:
    """Roots of a vectorized bracketed solve (:func:`bracket_solve`)."""

    x: np.ndarray
    fx: np.ndarray
    converged: np.ndarray
    iterations: int


def bracket_solve(fun, lo, hi, *, flo=None, fhi=None, xtol: float = 1e-14,
                  rtol: float = 4e-16, max_iter: int = 60) -> BracketResult:
    """Roots of ``fun`` on brackets ``[lo, hi]`` elementwise (Chandrupatla's method).

    ``fun(x, mask)`` takes the current estimates and a boolean mask of the
    points still iterating and returns ``f`` for those points only (so the
    arrays shrink as points converge). The method (T. R. Chandrupatla, Adv.
    Eng. Software 28, 1997) keeps a bracket like bisection and takes inverse
    quadratic steps where they are safe, so it converges superlinearly on
    smooth functions and never leaves the bracket.

    Why not ``scipy.optimize.elementwise.find_root`` (same method)? Its
    per-call overhead is about 1.3 ms for a scalar here, above the whole
    budget of a scalar MPAM solve; this loop costs a few tens of microseconds
    of numpy overhead per iteration. :mod:`softcath.mpam` tests compare it
    with ``scipy.optimize.brentq``.
    """
    a = np.array(lo, dtype=float, copy=True).ravel()
    b = np.array(hi, dtype=float, copy=True).ravel()
    n = a.size
    all_idx = np.arange(n)
    fa = np.asarray(fun(a, all_idx), dtype=float).ravel() if flo is None else \
        np.array(flo, dtype=float, copy=True).ravel()
    fb = np.asarray(fun(b, all_idx), dtype=float).ravel() if fhi is None else \
        np.array(fhi, dtype=float, copy=True).ravel()
    x = np.where(np.abs(fa) < np.abs(fb), a, b)
    fx = np.where(np.abs(fa) < np.abs(fb), fa, fb)
    converged = (fa == 0.0) | (fb == 0.0)
    bad = np.sign(fa) * np.sign(fb) > 0
    # Chandrupatla's state: b is the newest point, a the previous, c the one before.
    c, fc = a.copy(), fa.copy()
    t = np.full(n, 0.5)
    active = ~(converged | bad)
    it = 0
    while np.any(active) and it < max_iter:
        it += 1
        idx = np.nonzero(active)[0]
        xt = a[idx] + t[idx] * (b[idx] - a[idx])
        ft = np.asarray(fun(xt, idx), dtype=float).ravel()
        same = np.sign(ft) == np.sign(fa[idx])
        # Where f(xt) has the sign of f(a): a <- xt (c <- a); else c <- b, b <- a, a <- xt.
        c_new = np.where(same, a[idx], b[idx])
        fc_new = np.where(same, fa[idx], fb[idx])
        b_new = np.where(same, b[idx], a[idx])
        fb_new = np.where(same, fb[idx], fa[idx])
        a_new, fa_new = xt, ft
        c[idx], fc[idx], b[idx], fb[idx], a[idx], fa[idx] = c_new, fc_new, b_new, fb_new, a_new, \
            fa_new
        small = np.abs(fa_new) < np.abs(fb_new)
        xm = np.where(small, a_new, b_new)
        fm = np.where(small, fa_new, fb_new)
        x[idx], fx[idx] = xm, fm
        tol = 2.0 * rtol * np.abs(xm) + 0.5 * xtol
        # Stop when the bracket [a, b] is narrower than 2 tol; tl also keeps
        # the next point at least tol inside the bracket.
        with np.errstate(divide="ignore"):
            tl = tol / np.abs(b_new - a_new)
        done = (tl > 0.5) | (fm == 0.0)
        # Next step: inverse quadratic interpolation when the last three points allow it.
        with np.errstate(divide="ignore", invalid="ignore"):
            xi = (a_new - b_new) / (c_new - b_new)
            phi = (fa_new - fb_new) / (fc_new - fb_new)
            iqi = (phi**2 < xi) & ((1.0 - phi) ** 2 < 1.0 - xi)
            t_iqi = (fa_new / (fb_new - fa_new) * fc_new / (fb_new - fc_new)
                     + (c_new - a_new) / (b_new - a_new) * fa_new / (fc_new - fa_new)
                     * fb_new / (fc_new - fb_new))
        t_new = np.where(iqi, t_iqi, 0.5)
        # NaN (a degenerate interpolation) -> bisection; +-inf are clipped like the
        # finite values. np.where, not np.nan_to_num: the same numbers, several times
        # less overhead on the few points of a scalar solve.
        t_new = np.clip(np.where(np.isnan(t_new), 0.5, t_new), tl, 1.0 - tl)
        t[idx] = t_new
        converged[idx[done]] = True
        active[idx[done]] = False
    return BracketResult(x=x, fx=fx, converged=converged & ~bad, iterations=it)


def newton_solve(fun, lo, hi, x0, *, xtol: float = 1e-14, rtol: float = 4e-16,
                 max_iter: int = 100) -> BracketResult:
    """Roots of ``fun`` on brackets ``[lo, hi]`` elementwise, by Newton's method kept inside.

    ``fun(x, idx) -> (f, df/dx)`` for the points ``idx`` still iterating (as
    :func:`bracket_solve`'s ``fun``, with the slope beside the value); ``f``
    must be negative at ``lo`` and positive at ``hi`` (the rising functions of
    the MPAM laws; never evaluated there). Every evaluation narrows the bracket
    by its sign; a Newton step that would leave the bracket (or a zero slope)
    bisects instead, so it converges wherever bisection would, and
    quadratically near a simple root: a closed-form slope costs less than the
    extra evaluations of a slope-free method. Stops when a step or the bracket
    is below ``2 rtol |x| + xtol / 2``; ``fx`` is ``f`` at the last point
    evaluated, one step before ``x`` (an upper bound of the residual at ``x``).
    """
    lo = np.array(lo, dtype=float, copy=True).ravel()
    hi = np.array(hi, dtype=float, copy=True).ravel()
    x = np.clip(np.array(x0, dtype=float, copy=True).ravel(), lo, hi)
    fx = np.full(x.shape, np.nan)
    converged = np.zeros(x.shape, dtype=bool)
    todo = np.arange(x.size)
    it = 0
    while todo.size and it < max_iter:
        it += 1
        xt = x[todo]
        f, df = fun(xt, todo)
        f = np.asarray(f, dtype=float).ravel()
        fx[todo] = f
        below = f < 0.0
        lo[todo] = np.where(below, xt, lo[todo])
        hi[todo] = np.where(below, hi[todo], xt)
        with np.errstate(divide="ignore", invalid="ignore"):
            step = xt - f / np.asarray(df, dtype=float).ravel()
        tol = 2.0 * rtol * np.abs(xt) + 0.5 * xtol
        # A step below the tolerance is taken as it is (it may touch the bound xt
        # itself has just become); a longer one must land strictly inside.
        small = np.abs(step - xt) <= tol
        inside = small | ((step > lo[todo]) & (step < hi[todo]))
        nxt = np.where(inside, step, 0.5 * (lo[todo] + hi[todo]))
        done = (f == 0.0) | small | (hi[todo] - lo[todo] <= tol)
        x[todo] = np.where(f == 0.0, xt, nxt)
        converged[todo[done]] = True
        todo = todo[~done]
    return BracketResult(x=x, fx=fx, converged=converged, iterations=it)


def scalar_or_array(x: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    """Reshape a flat result to ``shape`` (0-d for scalars)."""
    return np.asarray(x, dtype=float).reshape(shape)


def finite_or_raise(name: str, value: float) -> float:
    """Internal guard: a computed geometric quantity must be finite."""
    if not math.isfinite(value):
        raise InputError(f"{name} is not finite for this muscle")
    return value


# --------------------------------------------------------------------------- stiffness

@dataclass(frozen=True)
class StiffnessCurve:
    """Axial force against displacement at one pressure (the paper's Fig. 8).

    Attributes:
        model: the model's name.
        pressure_pa: the pressure (Pa).
        force_n: the loads (N), from 0.
        displacement_m: extension from the free contracted length, c(P, 0) - c(P, F) (m).
        tangent_n_per_m: dF/dx at zero load (N/m).
        secant_n_per_m: force / displacement at the largest load (N/m).
    """

    model: str
    pressure_pa: float
    force_n: np.ndarray
    displacement_m: np.ndarray
    tangent_n_per_m: float
    secant_n_per_m: float


def stiffness_curve(model: MuscleModel, muscle: MuscleGeometry, pressure_pa: float,
                    max_force_n: float = 2.0, points: int = 41) -> StiffnessCurve:
    """Force-displacement of ``model`` at ``pressure_pa`` for loads 0..``max_force_n`` (N)."""
    p = float(check_pressure(pressure_pa))
    fmax = float(check_range("maximum force", max_force_n, "N", 0.0, None, low_open=True))
    force = np.linspace(0.0, fmax, int(points))
    c = np.asarray(model.contraction(muscle, np.full(force.shape, p), force))
    disp = c[0] - c
    df = 1e-4 * fmax
    c_small = np.asarray(model.contraction(muscle, np.array([p, p]), np.array([0.0, df])))
    dx = float(c_small[0] - c_small[1])
    tangent = df / dx if dx > 0 else math.inf
    secant = fmax / float(disp[-1]) if disp[-1] > 0 else math.inf
    return StiffnessCurve(model=model.name, pressure_pa=p, force_n=force, displacement_m=disp,
                          tangent_n_per_m=tangent, secant_n_per_m=secant)
