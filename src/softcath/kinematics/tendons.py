"""An MPAM as a tendon: its tension at the length the backbone's pose gives it.

The rod model (:mod:`.rod`) does not prescribe the muscles' forces: each
muscle pulls with what its load law gives at its current length and pressure,
``F = law.force(muscle, P, L)`` (the ``force`` of every model in
:mod:`softcath.mpam`, :class:`~softcath.mpam.MuscleModel`). A tendon only
pulls: at or below the muscle's free length at that pressure it is slack and
carries nothing. The law is whichever the design's values belong to
(``design.muscle.law``) unless the caller names one.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from ..design import MuscleGeometry
from ..errors import InputError

__all__ = ["TendonLaw", "tendon_law", "FixedPressureLaw"]


class TendonLaw:
    """``tension(pressures_pa, lengths_m)`` of one muscle geometry under one MPAM law.

    Arrays broadcast; lengths are the MPAM's own (``l_m`` at rest). Lengths
    past the longest the law accepts (the fully stretched braid) are held
    there: the braid cannot get longer, the rod model never asks for it in
    the working range (a stretched passive muscle stays well below ``b``).
    """

    def __init__(self, muscle: MuscleGeometry, model: str) -> None:
        from .. import mpam

        self.muscle = muscle
        self.name = model
        self.model = mpam.get_model(model)
        self.rest_length = muscle.length
        self.longest = self._longest_length()

    def _longest_length(self) -> float:
        """The longest length the law's ``force`` accepts (bisection on its range check)."""
        lo, hi = self.rest_length, self.muscle.strand_length
        if self._accepts(hi * (1.0 - 1e-9)):
            return hi * (1.0 - 1e-9)
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            if self._accepts(mid):
                lo = mid
            else:
                hi = mid
        return lo

    def _accepts(self, length: float) -> bool:
        try:
            f = float(np.asarray(self.model.force(self.muscle, 1e5, length)))
        except InputError:
            return False
        return math.isfinite(f)

    def free_length(self, pressures_pa) -> np.ndarray:
        """Length (m) of the unloaded muscle at each pressure: ``l_m - contraction(P, 0)``."""
        p = np.asarray(pressures_pa, dtype=float)
        return self.rest_length - np.asarray(self.model.contraction(self.muscle, p, 0.0),
                                             dtype=float)

    def tension(self, pressures_pa, lengths_m, free_m=None) -> np.ndarray:
        """Tension (N) at each pressure (Pa) and length (m); 0 where slack.

        ``free_m``: the free lengths at these pressures when already known
        (they depend on the pressure only, so a solver computes them once).
        """
        p, length = np.broadcast_arrays(np.asarray(pressures_pa, dtype=float),
                                        np.asarray(lengths_m, dtype=float))
        free = self.free_length(p) if free_m is None else np.broadcast_to(free_m, p.shape)
        taut = length > free
        out = np.zeros(p.shape)
        if np.any(taut):
            held = np.minimum(length[taut], self.longest)
            out[taut] = np.maximum(
                np.asarray(self.model.force(self.muscle, p[taut], held), dtype=float), 0.0)
        return out


    def at_pressures(self, pressures_pa) -> FixedPressureLaw:
        """The three muscles' tension against length at fixed pressures (one solve's law)."""
        return FixedPressureLaw(self, np.asarray(pressures_pa, dtype=float).reshape(3))


class FixedPressureLaw:
    """Tension against length of three muscles at fixed pressures, as Chebyshev series.

    A solve holds the pressures fixed and asks for the tensions at every
    iteration; the law (a closed form, or a solve of its own for the energy
    models) is sampled once at Chebyshev points between each muscle's free
    length and the longest length, and the series, checked against the law
    between the points (:attr:`max_error`, N), stands in for it. The solver
    still ends with the law itself (:meth:`TendonLaw.tension`).
    """

    def __init__(self, law: TendonLaw, pressures: np.ndarray, degree: int = 32) -> None:
        self.law = law
        self.pressures = pressures
        self.free = law.free_length(pressures)
        lo = self.free
        hi = np.full(3, law.longest)
        self.lo, self.hi = lo, hi
        for deg in (degree, 2 * degree, 4 * degree):
            k = np.arange(deg + 1)
            x = np.cos(np.pi * (k + 0.5) / (deg + 1))                  # Chebyshev points
            lengths = 0.5 * (lo[:, None] + hi[:, None]) + 0.5 * (hi - lo)[:, None] * x
            vals = law.tension(np.repeat(pressures[:, None], deg + 1, axis=1), lengths,
                               np.repeat(self.free[:, None], deg + 1, axis=1))
            self.coef = [np.polynomial.chebyshev.chebfit(x, vals[i], deg) for i in range(3)]
            xm = np.cos(np.pi * (k[:-1] + 1.0) / (deg + 1))           # between the points
            mid = 0.5 * (lo[:, None] + hi[:, None]) + 0.5 * (hi - lo)[:, None] * xm
            exact = law.tension(np.repeat(pressures[:, None], deg, axis=1), mid,
                                np.repeat(self.free[:, None], deg, axis=1))
            self.max_error = float(np.max(np.abs(self._series(mid) - exact)))
            if self.max_error <= 1e-9:
                break

        self._py = [c.tolist() for c in self.coef]
        self._lo, self._hi, self._free = self.lo.tolist(), self.hi.tolist(), self.free.tolist()

    def _series(self, lengths: np.ndarray) -> np.ndarray:
        span = np.where(self.hi > self.lo, self.hi - self.lo, 1.0)
        x = (2.0 * lengths - (self.lo + self.hi)[:, None]) / span[:, None]
        return np.stack([np.polynomial.chebyshev.chebval(x[i], self.coef[i])
                         for i in range(3)])

    def tension(self, lengths_m) -> np.ndarray:
        """(3,) N at the three lengths (m); 0 where slack, held at the longest length.

        Clenshaw's recurrence in plain floats: three values, no numpy per step.
        """
        out = [0.0, 0.0, 0.0]
        for i, length in enumerate(np.asarray(lengths_m, dtype=float).tolist()):
            lo, hi = self._lo[i], self._hi[i]
            if length <= self._free[i] or hi <= lo:
                continue
            x = (2.0 * min(length, hi) - lo - hi) / (hi - lo)
            c = self._py[i]
            b1 = b2 = 0.0
            x2 = 2.0 * x
            for ck in reversed(c[1:]):
                b1, b2 = ck + x2 * b1 - b2, b1
            f = c[0] + x * b1 - b2
            out[i] = f if f > 0.0 else 0.0
        return np.array(out)


@lru_cache(maxsize=32)
def tendon_law(muscle: MuscleGeometry, model: str) -> TendonLaw:
    """The (cached) :class:`TendonLaw` of a muscle geometry and a law name."""
    return TendonLaw(muscle, model)
