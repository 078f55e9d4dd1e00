"""The pressure back-end interface and the registry of back-ends.

Every back-end (simulator, simavr co-simulation, a real board over serial)
takes pressure set-points for muscles R, G, B and reports measured pressures.
Set-points are checked and clamped here, on the host, before anything is sent;
the firmware clamps again (it does not trust the host).

This module holds only the interface: each back-end lives in its own module
and registers an opener with :func:`register_backend` (the built-in ones in
``softcath/hardware/__init__.py``); :func:`open_backend` opens one by name.
docs/architecture.md, "Adding a pressure back-end", tells how to add one.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ..design import EndEffectorDesign
from ..errors import InputError
from ..registry import Registry
from ..units import KPA

__all__ = ["BackendState", "PressureBackend", "Opener", "open_backend", "register_backend",
           "backend_names", "clamp_setpoints"]


@dataclass(frozen=True)
class BackendState:
    """A snapshot of a back-end. Pressures in Pa, order R, G, B."""

    time_s: float
    setpoints_pa: np.ndarray
    measured_pa: np.ndarray
    link_ok: bool = True
    estop: bool = False
    faults: tuple[str, ...] = field(default_factory=tuple)


def clamp_setpoints(design: EndEffectorDesign, pressures_pa) -> np.ndarray:
    """Check three set-points (Pa) and clamp them to [0, design.max_pressure].

    NaN, infinite values or a wrong count are refused with :class:`InputError`:
    nothing is sent. Values above the limit are clamped, never passed on.
    """
    p = np.asarray(pressures_pa, dtype=float)
    if p.shape != (3,):
        raise InputError(f"need 3 set-points (R, G, B) in kPa, got shape {p.shape}")
    if not np.all(np.isfinite(p)):
        raise InputError(f"set-points must be finite numbers of kPa, got {(p / KPA).tolist()}")
    return np.clip(p, 0.0, design.max_pressure)


class PressureBackend(ABC):
    """What the control loop needs from a pressure source."""

    name: str = "abstract"

    def __init__(self, design: EndEffectorDesign) -> None:
        self.design = design

    @abstractmethod
    def set_pressures(self, pressures_pa) -> np.ndarray:
        """Send set-points (Pa); returns what was actually sent (after clamping)."""

    @abstractmethod
    def read(self) -> BackendState:
        """The latest state."""

    @abstractmethod
    def estop(self) -> None:
        """Vent every muscle and refuse set-points until :meth:`reset`."""

    @abstractmethod
    def reset(self) -> None:
        """Clear an E-stop or a fault; set-points return to zero."""

    def heartbeat(self) -> None:  # noqa: B027 - optional for back-ends without a watchdog
        """Tell the device the host is alive (back-ends with a watchdog override this)."""

    def close(self) -> None:  # noqa: B027
        """Release the device."""

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


#: ``opener(design, argument)`` -> an open back-end; the argument is what follows
#: the colon of the spec (``serial:/dev/ttyACM0`` -> ``"/dev/ttyACM0"``, else ``""``).
Opener = Callable[[EndEffectorDesign, str], PressureBackend]


_REGISTRY = Registry("back-end", "package.module:function")


def register_backend(name: str, opener: Opener | str, *, usage: str | None = None,
                     replace: bool = False) -> None:
    """Make ``open_backend(name)`` (and ``--backend NAME``) open a back-end.

    ``opener`` is a callable ``(design, arg) -> PressureBackend`` or the string
    ``"package.module:function"`` of one; a string is imported only when the
    back-end is opened, so a back-end that needs an optional dependency costs
    nothing until it is used. ``usage`` is how an error message names it
    (default: ``name``). Registering a taken name is refused unless ``replace``.
    """
    _REGISTRY.register(name, opener, replace=replace, usage=usage or name)


def backend_names() -> list[str]:
    """The registered back-end names, sorted."""
    return sorted(_REGISTRY.names())


def open_backend(spec: str, design: EndEffectorDesign) -> PressureBackend:
    """Open a back-end from its spec ``NAME`` or ``NAME:ARG`` (``sim``, ``simavr``,
    ``serial:PORT``, or any name given to :func:`register_backend`)."""
    name, _, arg = spec.partition(":")
    if name not in _REGISTRY:
        raise InputError(f"unknown back-end {spec!r}; choose one of "
                         f"{', '.join(_REGISTRY.details(n)['usage'] for n in backend_names())}")
    return _REGISTRY.factory(name)(design, arg)
