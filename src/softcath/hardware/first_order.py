"""The simplest pressure back-end: each muscle follows its set-point with a first-order lag."""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable

import numpy as np

from ..design import EndEffectorDesign
from ..errors import InputError
from .backend import BackendState, PressureBackend, clamp_setpoints

__all__ = ["FirstOrderBackend", "open_first_order"]


class FirstOrderBackend(PressureBackend):
    """Each muscle's pressure follows its set-point with a first-order lag.

    ``p' = (p_set - p) / tau``, integrated exactly between calls using
    ``clock`` (wall-clock by default; tests pass a fake clock). Enough for the
    control loop and the app; ``softcath.hardware.plant`` models the real
    pneumatics.
    """

    name = "sim"

    def __init__(self, design: EndEffectorDesign, time_constant_s: float = 0.05,
                 clock: Callable[[], float] = time.monotonic) -> None:
        super().__init__(design)
        if not (math.isfinite(time_constant_s) and time_constant_s > 0):
            raise InputError(f"time_constant_s = {time_constant_s} s must be > 0")
        self.tau = time_constant_s
        self.clock = clock
        self._lock = threading.Lock()
        self._t = clock()
        self._set = np.zeros(3)
        self._p = np.zeros(3)
        self._estop = False

    def _advance(self) -> float:
        now = self.clock()
        dt = max(0.0, now - self._t)
        self._t = now
        target = np.zeros(3) if self._estop else self._set
        self._p = target + (self._p - target) * math.exp(-dt / self.tau)
        return now

    def set_pressures(self, pressures_pa) -> np.ndarray:
        sent = clamp_setpoints(self.design, pressures_pa)
        with self._lock:
            self._advance()
            if not self._estop:
                self._set = sent
            return self._set.copy()

    def read(self) -> BackendState:
        with self._lock:
            now = self._advance()
            return BackendState(time_s=now, setpoints_pa=self._set.copy(),
                                measured_pa=self._p.copy(), estop=self._estop)

    def estop(self) -> None:
        with self._lock:
            self._advance()
            self._estop = True
            self._set = np.zeros(3)

    def reset(self) -> None:
        with self._lock:
            self._advance()
            self._estop = False
            self._set = np.zeros(3)


def open_first_order(design: EndEffectorDesign, arg: str) -> PressureBackend:
    """The ``sim`` back-end of :func:`~softcath.hardware.backend.open_backend`."""
    return FirstOrderBackend(design)
