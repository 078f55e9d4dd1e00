"""Tondu and Lopez's McKibben model with the end-effect factor k (paper, ref. [31]).

B. Tondu and P. Lopez, "Modeling and control of McKibben artificial muscle
robot actuators", IEEE Control Systems 20(2), 2000, eq. (3):

    F = pi r_0^2 P [a (1 - k eps)^2 - b],   a = 3 / tan^2(theta_0),  b = 1 / sin^2(theta_0)

with ``eps = (l_0 - l) / l_0`` the contraction ratio. With ``k = 1`` this is
the ideal braid model (:mod:`.ideal`) written in the contraction ratio; ``k > 1``
accounts for the ends of the muscle, which keep their initial radius and do
not contract, so the maximum contraction ``(1 - sqrt(b/a)) / k`` is reached
earlier.

Choice of k. Tondu and Lopez fit k to measured maximum contraction. The
paper's muscle has end frustums of stated length phi (Figs. 6-8), which do not
contract in the cone-end picture; if only the middle ``l_0 - 2 phi`` contracts,
``k = l_0 / (l_0 - 2 phi)`` (1.286 for the 45 mm muscle). That is the default;
pass ``k=`` to use another value. r_0 is the braid radius at rest,
``r_o + delta``.
"""

from __future__ import annotations

import math

import numpy as np

from ..design import MuscleGeometry
from ..errors import check_range
from ._base import (
    BaseMuscleModel,
    MuscleState,
    broadcast_inputs,
    check_force,
    check_length,
    check_pressure,
    phase_labels,
)

__all__ = ["TonduModel"]


class TonduModel(BaseMuscleModel):
    """Tondu-Lopez end-corrected braid model; ``k=None`` takes l_0 / (l_0 - 2 phi)."""

    name = "tondu"

    def __init__(self, k: float | None = None) -> None:
        if k is not None:
            k = float(check_range("Tondu end-effect factor k", k, "", 1.0, None))
        self.k = k

    def end_factor(self, muscle: MuscleGeometry) -> float:
        """k for this muscle (the given value, or l_0 / (l_0 - 2 phi))."""
        if self.k is not None:
            return self.k
        return muscle.length / (muscle.length - 2.0 * muscle.frustum_length)

    def _coefficients(self, muscle: MuscleGeometry) -> tuple[float, float, float, float]:
        th0 = muscle.braid_angle
        area = math.pi * muscle.braid_radius**2
        return area, 3.0 / math.tan(th0) ** 2, 1.0 / math.sin(th0) ** 2, self.end_factor(muscle)

    def force(self, muscle: MuscleGeometry, pressure_pa, length_m) -> np.ndarray:
        """Axial tension (N) at pressure (Pa) and length (m), eq. (3) of Tondu & Lopez."""
        p, length = broadcast_inputs(check_pressure(pressure_pa), check_length(muscle, length_m))
        area, a, b, k = self._coefficients(muscle)
        eps = 1.0 - length / muscle.length
        return area * p * (a * (1.0 - k * eps) ** 2 - b)

    def _eps(self, muscle: MuscleGeometry, p: np.ndarray, f: np.ndarray) -> np.ndarray:
        area, a, b, k = self._coefficients(muscle)
        # The braid cannot be longer than its strands: (1 - k eps) cos(theta_0) <= 1.
        top = 1.0 / math.cos(muscle.braid_angle)
        # A load over a vanishing pressure overflows to inf: the strands' limit below.
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            root = np.sqrt((f / (area * p) + b) / a)
        root = np.minimum(root, top)
        eps = (1.0 - root) / k
        return np.where(p > 0.0, eps, np.where(f > 0.0, (1.0 - top) / k, 0.0))

    def contraction(self, muscle: MuscleGeometry, pressure_pa, force_n=0.0) -> np.ndarray:
        """l_0 - l (m): the closed-form inverse of eq. (3)."""
        p, f = broadcast_inputs(check_pressure(pressure_pa), check_force(force_n))
        return muscle.length * self._eps(muscle, p, f)

    def critical_pressure(self, muscle: MuscleGeometry, force_n=0.0) -> np.ndarray:
        """Pressure (Pa) at which the loaded muscle is back at l_0: F / (pi r_0^2 (a - b))."""
        f = check_force(force_n)
        area, a, b, _ = self._coefficients(muscle)
        return f / (area * (a - b))

    def state(self, muscle: MuscleGeometry, pressure_pa, force_n=0.0) -> MuscleState:
        p, f = broadcast_inputs(check_pressure(pressure_pa), check_force(force_n))
        area, a, b, k = self._coefficients(muscle)
        eps = self._eps(muscle, p, f)
        pc = f / (area * (a - b))
        cos_th = np.clip((1.0 - k * eps) * math.cos(muscle.braid_angle), -1.0, 1.0)
        return MuscleState(
            model=self.name, pressure_pa=p, force_n=f, contraction_m=muscle.length * eps,
            length_m=muscle.length * (1.0 - eps), braid_angle_rad=np.arccos(cos_th),
            phase=phase_labels(p, pc), critical_pressure_pa=pc,
            contact_pressure_pa=np.full(p.shape, np.nan), converged=True, iterations=0,
            residual=0.0,
        )

    def scalar_contraction(self, muscle: MuscleGeometry):
        """A pure-``math`` ``(pressure_pa, force_n) -> contraction_m`` for one point."""
        area, a, b, k = self._coefficients(muscle)
        l0 = muscle.length
        top = 1.0 / math.cos(muscle.braid_angle)
        sqrt = math.sqrt

        def contraction(p: float, f: float) -> float:
            if p <= 0.0:
                return 0.0 if f <= 0.0 else l0 * (1.0 - top) / k
            root = sqrt((f / (area * p) + b) / a)
            return l0 * (1.0 - (root if root < top else top)) / k

        return contraction
