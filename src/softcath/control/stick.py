"""The thumb-stick mapping of section 5.2: stick units in, a front-view target in metres out.

The stick reports two axes from -512 to +512. The paper superimposes the
stick's square on the projected workspace with one unit equal to
``max{A_i, ||A_i e_i + A_j e_j||} / 512`` mm, so that full deflection along
either axis reaches the farthest vertex of the hexagon; corners of the square
lie outside the workspace and are moved onto it by the inverse kinematics
(Fig. 25).

Stick +x is +x (i) of the front view and stick +y is +y (j). A dead zone of
``dead_zone`` units around the centre maps to the origin so that a stick that
does not return exactly to centre leaves the muscles vented; outside it the
radius is rescaled so that the mapping stays continuous and full deflection
still reaches full scale.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..units import MM

__all__ = ["STICK_FULL_SCALE", "StickMapping", "check_stick"]

#: The stick's full scale in each axis, units (section 5.2: -512 to +512).
STICK_FULL_SCALE = 512


def check_stick(x, y) -> tuple[int, int]:
    """Check one stick sample: whole numbers within +-512, else :class:`InputError`."""
    out = []
    for name, value in (("x", x), ("y", y)):
        if isinstance(value, bool) or not isinstance(value, (int, float, np.integer,
                                                              np.floating)):
            raise InputError(f"stick {name} must be a whole number of stick units, got {value!r}")
        f = float(value)
        if not math.isfinite(f) or f != int(f):
            raise InputError(f"stick {name} must be a whole number of stick units, got {value!r}")
        if abs(f) > STICK_FULL_SCALE:
            raise InputError(f"stick {name} = {int(f)} units is out of range; allowed "
                             f"[-{STICK_FULL_SCALE}, {STICK_FULL_SCALE}] units")
        out.append(int(f))
    return out[0], out[1]


@dataclass(frozen=True)
class StickMapping:
    """Stick units to a front-view target.

    Attributes:
        scale_m: metres per stick unit (section 5.2's scale; see
            :meth:`softcath.inverse.ProjectedWorkspace.stick_scale_m`).
        dead_zone: radius around the centre, stick units, that maps to the
            origin (0 turns it off; must be below full scale).
    """

    scale_m: float
    dead_zone: float = 8.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.scale_m) and self.scale_m > 0):
            raise InputError(f"stick scale = {self.scale_m / MM} mm per unit must be > 0")
        if not (math.isfinite(self.dead_zone) and 0 <= self.dead_zone < STICK_FULL_SCALE):
            raise InputError(f"dead zone = {self.dead_zone} stick units is out of range; "
                             f"allowed [0, {STICK_FULL_SCALE}) units")

    def target_m(self, x, y) -> np.ndarray:
        """The target (x, y) m for stick sample(s) (x, y) in units; scalars or arrays."""
        u = np.stack(np.broadcast_arrays(np.asarray(x, float), np.asarray(y, float)), axis=-1)
        if not np.all(np.isfinite(u)) or np.any(np.abs(u) > STICK_FULL_SCALE):
            raise InputError(f"stick values must be finite and within +-{STICK_FULL_SCALE} "
                             "units")
        dz = self.dead_zone
        if dz == 0:
            return u * self.scale_m
        r = np.linalg.norm(u, axis=-1, keepdims=True)
        gain = np.where(r > dz, (r - dz) / np.where(r > 0, r, 1.0), 0.0)
        gain = gain * (STICK_FULL_SCALE / (STICK_FULL_SCALE - dz))
        return u * gain * self.scale_m

    def target_reference(self, x: float, y: float) -> tuple[float, float]:
        """:meth:`target_m` for one sample, written out in plain Python."""
        dz = self.dead_zone
        r = math.hypot(x, y)
        if r <= dz:
            return 0.0, 0.0
        g = (r - dz) / r * STICK_FULL_SCALE / (STICK_FULL_SCALE - dz) if dz else 1.0
        return x * g * self.scale_m, y * g * self.scale_m
