"""The ideal braid model of Schulte and of Chou and Hannaford (paper, section 3, ref. [12]).

An inextensible braid of strands of length ``b`` making ``N`` turns around a
thin, massless bladder: at length ``L`` the braid angle is ``cos(theta) = L/b``
and the radius ``r = b sin(theta) / (2 pi N)``, so the enclosed volume is
``V = L (b^2 - L^2) / (4 pi N^2)``. Virtual work, ``F dL = -P dV``, gives the
classic force

    F = P (3 L^2 - b^2) / (4 pi N^2)

(Chou & Hannaford 1996, eq. (5); the paper's Figs. 6-7 "Schulte" curve). The
force vanishes at ``cos(theta) = 1/sqrt(3)``, the locking angle
arctan(sqrt 2) = 54.7356 deg, which is where any free ideal muscle ends up
at any positive pressure. Under a load ``F`` the length follows in closed form,
``L = sqrt((b^2 + 4 pi N^2 F / P) / 3)``, capped at the fully stretched braid
``L = b``.

The braid radius at rest is the design's ``braid_radius`` (``r_o + delta``);
``b`` and ``N`` are :attr:`MuscleGeometry.strand_length` and
:attr:`MuscleGeometry.turns`. The whole length ``l_0`` is taken as active (the
classic model knows no end effects; see :mod:`.tondu` for those).

At zero pressure the model has no stiffness: without load the muscle stays at
``l_0``, with any load it stretches to ``L = b``.
"""

from __future__ import annotations

import math

import numpy as np

from ..design import MuscleGeometry
from ._base import (
    BaseMuscleModel,
    MuscleState,
    broadcast_inputs,
    check_force,
    check_length,
    check_pressure,
    phase_labels,
)

__all__ = ["IdealModel", "blocked_force_per_pa", "ideal_force", "ideal_length"]


def _coefficients(muscle: MuscleGeometry) -> tuple[float, float, float]:
    """(b, 4 pi N^2, l_0) of the braid; 4 pi N^2 = b^2 sin^2(theta_0) / (pi r_0^2)."""
    b = muscle.strand_length
    k = (b * math.sin(muscle.braid_angle)) ** 2 / (math.pi * muscle.braid_radius**2)
    return b, k, muscle.length


def blocked_force_per_pa(muscle: MuscleGeometry) -> float:
    """Force per pascal at the rest length l_0 (m^2): (3 l_0^2 - b^2) / (4 pi N^2)."""
    b, k, l0 = _coefficients(muscle)
    return (3.0 * l0 * l0 - b * b) / k


def ideal_force(b: float, k: float, pressure, length):
    """F = P (3 L^2 - b^2) / k with k = 4 pi N^2 (numpy or float arguments)."""
    return pressure * (3.0 * length * length - b * b) / k


def ideal_length(b: float, k: float, l0: float, pressure: np.ndarray,
                 force: np.ndarray) -> np.ndarray:
    """Length of an ideal braid under load: the inverse of :func:`ideal_force`, capped at b."""
    with np.errstate(divide="ignore", invalid="ignore"):
        length2 = (b * b + k * force / pressure) / 3.0
    length = np.sqrt(np.minimum(length2, b * b))
    # P = 0: no stiffness; the rest length without load, the stretched braid with one.
    return np.where(pressure > 0.0, length, np.where(force > 0.0, b, l0))


class IdealModel(BaseMuscleModel):
    """Schulte / Chou-Hannaford inextensible braid, thin bladder, no end effects."""

    name = "ideal"
    force_marks_slack = True  # the force rises with the length, zero at the free length

    def force(self, muscle: MuscleGeometry, pressure_pa, length_m) -> np.ndarray:
        """Axial tension (N) at pressure (Pa) and length (m); negative past the locking angle."""
        p, length = broadcast_inputs(check_pressure(pressure_pa), check_length(muscle, length_m))
        b, k, _ = _coefficients(muscle)
        return ideal_force(b, k, p, length)

    def force_and_slope(self, muscle: MuscleGeometry, pressure_pa, length_m):
        """:meth:`force` and its slope dF/dL = 6 P L / (4 pi N^2) (N/m)."""
        p, length = broadcast_inputs(check_pressure(pressure_pa), check_length(muscle, length_m))
        b, k, _ = _coefficients(muscle)
        return ideal_force(b, k, p, length), 6.0 * p * length / k

    def contraction(self, muscle: MuscleGeometry, pressure_pa, force_n=0.0) -> np.ndarray:
        """l_0 - L (m) with L from the closed-form inverse of the force law."""
        p, f = broadcast_inputs(check_pressure(pressure_pa), check_force(force_n))
        b, k, l0 = _coefficients(muscle)
        return l0 - ideal_length(b, k, l0, p, f)

    def critical_pressure(self, muscle: MuscleGeometry, force_n=0.0) -> np.ndarray:
        """Pressure (Pa) at which the muscle under ``force_n`` is back at l_0: F / F_blocked."""
        f = check_force(force_n)
        return f / blocked_force_per_pa(muscle)

    def state(self, muscle: MuscleGeometry, pressure_pa, force_n=0.0) -> MuscleState:
        p, f = broadcast_inputs(check_pressure(pressure_pa), check_force(force_n))
        b, k, l0 = _coefficients(muscle)
        length = ideal_length(b, k, l0, p, f)
        pc = f / blocked_force_per_pa(muscle)
        return MuscleState(
            model=self.name, pressure_pa=p, force_n=f, contraction_m=l0 - length, length_m=length,
            braid_angle_rad=np.arccos(np.clip(length / b, -1.0, 1.0)),
            phase=phase_labels(p, pc), critical_pressure_pa=pc,
            contact_pressure_pa=np.full(p.shape, np.nan), converged=True, iterations=0,
            residual=0.0,
        )

    def scalar_contraction(self, muscle: MuscleGeometry):
        """A pure-``math`` ``(pressure_pa, force_n) -> contraction_m`` for one point."""
        b, k, l0 = _coefficients(muscle)
        b2 = b * b
        sqrt = math.sqrt

        def contraction(p: float, f: float) -> float:
            if p <= 0.0:
                return 0.0 if f <= 0.0 else l0 - b
            length2 = (b2 + k * f / p) / 3.0
            return l0 - (sqrt(length2) if length2 < b2 else b)

        return contraction
