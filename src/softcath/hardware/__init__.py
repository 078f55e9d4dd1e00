"""Pressure back-ends: one interface, a simulator and real devices behind it.

- ``open_backend("sim")``: a first-order lag (:class:`FirstOrderBackend`).
- ``open_backend("simavr")``: the real firmware ELF in simavr, coupled to the
  pneumatic plant model, paced to the wall clock (``simavr:2`` runs twice as
  fast); :class:`softcath.hardware.simavr.SimavrBackend` also runs it in
  lockstep simulated time for tests.
- ``open_backend("serial:/dev/ttyACM0")``: an Arduino Mega 2560 running the
  firmware (:class:`softcath.hardware.linked.SerialBackend`).

Each back-end is its own module and registers itself by name below
(:func:`register_backend`); :mod:`.backend` holds only the interface. The
modules: :mod:`.backend` (interface, registry, the host-side clamp),
:mod:`.first_order` (the ``sim`` back-end), :mod:`.protocol` (the wire format, shared with
``firmware/src/proto.h``), :mod:`.plant` (the pneumatics of the paper's
section 2), :mod:`.serial_link` (pyserial driver), :mod:`.linked` and
:mod:`.simavr` (the back-ends), :mod:`.hil` (step, watchdog and fault
experiments), :mod:`.fwlib` (the firmware's logic compiled for the host).
The simavr and serial modules are imported only when used.
"""

from .backend import (
           BackendState,
           PressureBackend,
           backend_names,
           clamp_setpoints,
           open_backend,
           register_backend,
)
from .first_order import FirstOrderBackend

__all__ = ["BackendState", "PressureBackend", "FirstOrderBackend", "open_backend",
           "register_backend", "backend_names", "clamp_setpoints"]

# The built-in back-ends. simavr and serial need pyserial (the 'hardware' extra):
# their modules are imported only when one is opened.
register_backend("sim", "softcath.hardware.first_order:open_first_order")
register_backend("simavr", "softcath.hardware.simavr:open_paced", usage="simavr[:SPEED]")
register_backend("serial", "softcath.hardware.linked:open_serial", usage="serial:PORT")
