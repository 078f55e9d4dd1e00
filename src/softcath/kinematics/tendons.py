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

__all__ = ["TendonLaw", "tendon_law"]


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
        #: The law's force is <= 0 exactly where the muscle is slack (model doc), so
        #: the free lengths (a solve per pressure) are not needed to find slack.
        self.slack_by_force = bool(getattr(self.model, "force_marks_slack", False))
        self.shortest = self._shortest_length() if self.slack_by_force else 0.0
        self._recent: dict[bytes, np.ndarray] = {}

    def _longest_length(self) -> float:
        """The longest length the law's ``force`` accepts (bisection on its range check)."""
        top = self.muscle.strand_length * (1.0 - 1e-9)
        return top if self._accepts(top) else self._accepted_edge(self.rest_length, top)

    def _shortest_length(self) -> float:
        """The shortest length the law's ``force`` accepts (shorter is slack: locked braid)."""
        return self._accepted_edge(self.rest_length, 0.0)

    def _accepted_edge(self, inside: float, outside: float) -> float:
        """Bisection between a length the law accepts and one it refuses: the last accepted."""
        for _ in range(60):
            mid = 0.5 * (inside + outside)
            if self._accepts(mid):
                inside = mid
            else:
                outside = mid
        return inside

    def slack_lengths(self, pressures_pa) -> np.ndarray | None:
        """What :meth:`tension` needs to tell slack from taut at these pressures: the
        free lengths, or None when the law's own force tells it (``slack_by_force``)."""
        return None if self.slack_by_force else self.free_length(pressures_pa)

    def _accepts(self, length: float) -> bool:
        try:
            f = float(np.asarray(self.model.force(self.muscle, 1e5, length)))
        except InputError:
            return False
        return math.isfinite(f)

    def free_length(self, pressures_pa) -> np.ndarray:
        """Length (m) of the unloaded muscle at each pressure: ``l_m - contraction(P, 0)``."""
        p = np.asarray(pressures_pa, dtype=float)
        if p.size <= 3:
            # One solve's triple, asked again by every solve at those pressures (the
            # blocked tip force's secant steps): the law's own solve, remembered.
            key = p.tobytes() + bytes([p.ndim])
            hit = self._recent.get(key)
            if hit is None:
                hit = self._free(p)
                if len(self._recent) >= 64:
                    self._recent.pop(next(iter(self._recent)))
                self._recent[key] = hit
            return hit.copy()
        return self._free(p)

    def _free(self, p: np.ndarray) -> np.ndarray:
        # A grid repeats few pressures many times (a table's nodes): solve each once.
        values, where = np.unique(p, return_inverse=True)
        free = self.rest_length - np.asarray(self.model.contraction(self.muscle, values, 0.0),
                                             dtype=float)
        return free[where].reshape(p.shape)

    def tension(self, pressures_pa, lengths_m, free_m=None) -> np.ndarray:
        """Tension (N) at each pressure (Pa) and length (m); 0 where slack.

        ``free_m``: the free lengths at these pressures when already known
        (they depend on the pressure only, so a solver computes them once:
        :meth:`slack_lengths`). A law whose force marks slack itself needs none:
        its tension is ``max(F, 0)`` from its shortest length on.
        """
        return self._tension(pressures_pa, lengths_m, free_m, slope=False)[0]

    def tension_and_slope(self, pressures_pa, lengths_m, free_m=None
                          ) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`tension` and its slope dF/dL (N/m): the law's ``force_and_slope``
        where the muscle is taut, 0 where it is slack or held at its longest."""
        return self._tension(pressures_pa, lengths_m, free_m, slope=True)

    def _tension(self, pressures_pa, lengths_m, free_m, slope: bool):
        p, length = np.broadcast_arrays(np.asarray(pressures_pa, dtype=float),
                                        np.asarray(lengths_m, dtype=float))
        if free_m is not None:
            taut = length > np.broadcast_to(free_m, p.shape)
        elif self.slack_by_force:
            taut = length > self.shortest
        else:
            taut = length > self.free_length(p)
        out = np.zeros(p.shape)
        rate = np.zeros(p.shape) if slope else None
        if np.any(taut):
            held = np.minimum(length[taut], self.longest)
            if slope:
                f, df = self.model.force_and_slope(self.muscle, p[taut], held)
                pulls = np.asarray(f, dtype=float) > 0.0
                rate[taut] = np.where(pulls & (length[taut] < self.longest),
                                      np.asarray(df, dtype=float), 0.0)
            else:
                f = self.model.force(self.muscle, p[taut], held)
            out[taut] = np.maximum(np.asarray(f, dtype=float), 0.0)
        return out, rate


@lru_cache(maxsize=32)
def tendon_law(muscle: MuscleGeometry, model: str) -> TendonLaw:
    """The (cached) :class:`TendonLaw` of a muscle geometry and a law name."""
    return TendonLaw(muscle, model)
