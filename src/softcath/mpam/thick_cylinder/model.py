"""The improved MPAM model (:class:`ImprovedModel`): the solver over :mod:`.equations`.

The vectorized solve (numpy and :func:`softcath.mpam._base.bracket_solve`), the
friction-held load path and frustum growth, the load for a length, and the plain
scalar reference (``math`` and ``scipy.optimize.brentq``) the tests hold the
vectorized path to. Its fast table is :mod:`.table`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ...design import MuscleGeometry
from ...errors import ConvergenceError, InputError, check_choice
from ...units import KPA, MM
from .._base import (
    BaseMuscleModel,
    MuscleState,
    bracket_solve,
    broadcast_inputs,
    check_force,
    check_length,
    check_pressure,
    phase_labels,
)
from .equations import (
    _LAMBDA_SWEEPS,
    _THETA_HI,
    CONTACT_LAWS,
    _Const,
    _const,
    _contact,
    _critical,
    _precontact,
    stuck_stiffness,
)

__all__ = ["ImprovedModel"]


@dataclass(frozen=True)
class _Solution:
    contraction: np.ndarray
    length: np.ndarray
    theta: np.ndarray
    contact_pressure: np.ndarray
    radial_force: np.ndarray
    critical: np.ndarray
    converged: np.ndarray
    residual: np.ndarray
    iterations: int


class ImprovedModel(BaseMuscleModel):
    """Thick-walled Lame tube in an elastic braid with gap, contact area and friction.

    ``contact`` picks the reading of eq. (7)'s cylinder term, ``"full"``
    (default) or ``"crossover"`` (as printed); see the module docstring.
    """

    name = "improved"

    def __init__(self, contact: str = "full") -> None:
        self.contact = check_choice("contact law", contact, CONTACT_LAWS)

    # ------------------------------------------------------------------ public API

    def critical_pressure(self, muscle: MuscleGeometry, force_n=0.0) -> np.ndarray:
        """Pressure (Pa) below which the tube has not reached the braid (eq. (4)); >= 0."""
        return np.maximum(self.signed_critical_pressure(muscle, check_force(force_n)), 0.0)

    def signed_critical_pressure(self, muscle: MuscleGeometry, force_n) -> np.ndarray:
        """Eq. (4)'s root, negative where the load alone has closed the gap (Pa)."""
        return _critical(_const(muscle), np.asarray(force_n, dtype=float), np)

    def contraction(self, muscle: MuscleGeometry, pressure_pa, force_n=0.0) -> np.ndarray:
        """l_0 - l (m) at pressure (Pa) and axial load (N); raises ConvergenceError on failure."""
        p, f = broadcast_inputs(check_pressure(pressure_pa), check_force(force_n))
        if p.size == 1:
            # One point: the plain path is ~10x faster than numpy's per-call overhead.
            return np.asarray(self.reference_contraction(muscle, float(p.flat[0]),
                                                         float(f.flat[0]))).reshape(p.shape)
        sol = self._solve(muscle, p.ravel(), f.ravel())
        self._raise_unconverged(sol, p.ravel(), f.ravel())
        return sol.contraction.reshape(p.shape)

    def state(self, muscle: MuscleGeometry, pressure_pa, force_n=0.0) -> MuscleState:
        p, f = broadcast_inputs(check_pressure(pressure_pa), check_force(force_n))
        sol = self._solve(muscle, p.ravel(), f.ravel())
        shape = p.shape
        crit = sol.critical.reshape(shape)
        return MuscleState(
            model=self.name, pressure_pa=p, force_n=f, contraction_m=sol.contraction.reshape(shape),
            length_m=sol.length.reshape(shape), braid_angle_rad=sol.theta.reshape(shape),
            phase=phase_labels(p, crit), critical_pressure_pa=crit,
            contact_pressure_pa=sol.contact_pressure.reshape(shape),
            converged=bool(np.all(sol.converged)), iterations=sol.iterations,
            residual=float(np.max(np.abs(sol.residual))) if sol.residual.size else 0.0,
        )

    def force(self, muscle: MuscleGeometry, pressure_pa, length_m) -> np.ndarray:
        """The axial load (N) that holds the muscle at ``length_m`` (m) at pressure (Pa).

        The inverse of :meth:`contraction` in the load; only lengths at or
        beyond the free length are reachable with a tensile load, shorter ones
        raise :class:`InputError`.
        """
        p, length = broadcast_inputs(check_pressure(pressure_pa), check_length(muscle, length_m))
        shape = p.shape
        p, length = p.ravel(), length.ravel()
        target = muscle.length - length
        free = self._solve(muscle, p, np.zeros_like(p)).contraction
        short = target > free + 1e-12
        if np.any(short):
            i = int(np.argmax(short))
            raise InputError(
                f"length = {length[i] / MM:.6g} mm is shorter than the free length "
                f"{(muscle.length - free[i]) / MM:.6g} mm at {p[i] / KPA:.6g} kPa; a tensile "
                "load cannot hold it there")
        hi = np.full(p.shape, 1.0)
        for _ in range(40):
            c_hi = self._solve(muscle, p, hi).contraction
            more = c_hi > target
            if not np.any(more):
                break
            hi = np.where(more, hi * 2.0, hi)
        else:
            raise InputError("length is beyond what a load of 1e12 N reaches")

        def fun(x, idx):
            return self._solve(muscle, p[idx], x).contraction - target[idx]

        res = bracket_solve(fun, np.zeros_like(p), hi, flo=free - target, xtol=1e-13,
                            rtol=1e-14)
        if not np.all(res.converged):
            raise ConvergenceError("improved model: the load for a length did not converge")
        return res.x.reshape(shape)

    # ------------------------------------------------------------------ solver

    def _raise_unconverged(self, sol: _Solution, p, f) -> None:
        if not np.all(sol.converged):
            i = int(np.argmin(sol.converged))
            raise ConvergenceError(
                f"improved model: no contact equilibrium at {p[i] / KPA:.6g} kPa, "
                f"{f[i]:.6g} N (residual {sol.residual[i]:.3g} Pa)")

    def _equilibrium(self, c: _Const, p: np.ndarray, f: np.ndarray, phi: np.ndarray
                     ) -> _Solution:
        """Frictionless equilibrium at (p, f) with frustum length phi (arrays of one shape)."""
        n = p.size
        crit = _critical(c, f, np)
        contact = p > crit
        c3 = np.zeros(n)
        if not np.all(contact):
            pre = ~contact
            c3[pre] = _precontact(c, p[pre], f[pre])[0]
        length = c.l0 * (1.0 + c3)
        theta = np.arccos(np.clip(c.cos0 * (1.0 + c3), -1.0, 1.0))
        po = np.zeros(n)
        fr = np.zeros(n)
        conv = np.ones(n, dtype=bool)
        resid = np.zeros(n)
        iters = 0
        if np.any(contact):
            idx = np.nonzero(contact)[0]
            pc, fc, phic = p[idx], f[idx], phi[idx]

            def fun(x, sub):
                return _contact(c, x, pc[sub], fc[sub], phic[sub], self.contact, np,
                                _LAMBDA_SWEEPS)[0]

            lo = np.full(idx.size, c.theta_lo)
            hi = np.full(idx.size, _THETA_HI)
            r_lo = fun(lo, np.arange(idx.size))
            res = bracket_solve(fun, lo, hi, flo=r_lo, xtol=1e-13, rtol=1e-15)
            x, ok = res.x, res.converged
            # No root above the rod limit: the braid has squeezed the wall solid
            # and the incompressible core holds it there (large loads at low
            # pressure); that end of the bracket is the answer.
            rod = ~ok & (r_lo <= 0.0)
            x = np.where(rod, lo, x)
            r, terms = _contact(c, x, pc, fc, phic, self.contact, np, _LAMBDA_SWEEPS)
            r = np.where(rod, 0.0, r)
            ok = ok | rod
            theta[idx] = x
            length[idx] = terms["length"]
            po[idx] = terms["contact_pressure"]
            fr[idx] = terms["fr"]
            conv[idx] = ok
            resid[idx] = r
            iters = res.iterations
        return _Solution(contraction=c.l0 - length, length=length, theta=theta,
                         contact_pressure=po, radial_force=fr, critical=np.maximum(crit, 0.0),
                         converged=conv, residual=resid, iterations=iters)

    def _solve(self, muscle: MuscleGeometry, p: np.ndarray, f: np.ndarray) -> _Solution:
        """The full model: equilibrium, frustum growth and the friction-held load path."""
        c = _const(muscle)
        grow = math.isfinite(c.kappa)
        phi = c.phi + (f / c.kappa if grow else 0.0) * np.ones_like(p)
        if c.mu == 0.0 or not np.any(f > 0.0):
            return self._equilibrium(c, p, f, phi)
        free = self._equilibrium(c, p, np.zeros_like(p), np.full(p.shape, c.phi))
        capacity = c.mu * free.radial_force
        held = np.minimum(f, capacity)
        slip = f - held
        redo = (slip > 0.0) | (grow & (f > 0.0))
        sol = free
        if np.any(redo):
            idx = np.nonzero(redo)[0]
            part = self._equilibrium(c, p[idx], slip[idx], phi[idx])
            fields = {}
            for name in ("contraction", "length", "theta", "contact_pressure", "radial_force",
                         "converged", "residual"):
                arr = np.array(getattr(free, name), copy=True)
                arr[idx] = getattr(part, name)
                fields[name] = arr
            sol = _Solution(critical=free.critical, iterations=max(free.iterations,
                                                                   part.iterations), **fields)
        ks = stuck_stiffness(muscle, free.theta, free.length)
        extra = held / ks
        crit = np.maximum(_critical(c, f, np), 0.0)
        return _Solution(contraction=sol.contraction - extra, length=sol.length + extra,
                         theta=sol.theta, contact_pressure=sol.contact_pressure,
                         radial_force=sol.radial_force, critical=crit,
                         converged=sol.converged, residual=sol.residual,
                         iterations=sol.iterations)

    # ------------------------------------------------------------------ fast table

    def fast_table(self, muscle: MuscleGeometry, pressure_max: float, force_max: float,
                   tolerance: float):
        """The evaluator behind :func:`softcath.mpam.fast_contraction` (:mod:`.table`)."""
        from .table import improved_table

        return improved_table(self, muscle, pressure_max, force_max, tolerance)

    def _checked(self, muscle, p, f):
        sol = self._solve(muscle, p, f)
        self._raise_unconverged(sol, p, f)
        return sol

    # ------------------------------------------------------------------ reference

    def reference_contraction(self, muscle: MuscleGeometry, pressure_pa: float,
                              force_n: float = 0.0) -> float:
        """The same model for one point in plain ``math`` with ``scipy.optimize.brentq``.

        A second, independent path through the equations (strand stretch
        iterated to convergence, Brent's method on theta): the reference the
        vectorized solver is tested against.
        """
        from scipy.optimize import brentq

        c = _const(muscle)
        p = float(check_pressure(pressure_pa))
        f = float(check_force(force_n))
        grow = math.isfinite(c.kappa)

        def equilibrium(load: float, phi: float) -> tuple[float, float, float, float]:
            if p <= _critical(c, load, math):
                c3, _ = _precontact(c, p, load)
                return -c3 * c.l0, math.acos(c.cos0 * (1.0 + c3)), 0.0, c.l0 * (1.0 + c3)

            def g(th):
                return _contact(c, th, p, load, phi, self.contact, math, None)[0]

            th = c.theta_lo if g(c.theta_lo) <= 0.0 else \
                brentq(g, c.theta_lo, _THETA_HI, xtol=1e-15, rtol=1e-15, maxiter=200)
            terms = _contact(c, th, p, load, phi, self.contact, math, None)[1]
            return c.l0 - terms["length"], th, terms["fr"], terms["length"]

        phi = c.phi + (f / c.kappa if grow else 0.0)
        if c.mu == 0.0 or f <= 0.0:
            return equilibrium(f, phi)[0]
        c_free, th_free, fr_free, l_free = equilibrium(0.0, c.phi)
        held = min(f, c.mu * fr_free)
        slip = f - held
        c_eq = equilibrium(slip, phi)[0] if (slip > 0.0 or grow) else c_free
        ks = float(stuck_stiffness(muscle, th_free, l_free))
        return c_eq - held / ks
