"""The back-end registry: one way to add a pressure back-end (docs/architecture.md)."""

from __future__ import annotations

import sys
import types

import numpy as np
import pytest

from softcath import PAPER_PROTOTYPE
from softcath.errors import InputError
from softcath.hardware import (
    BackendState,
    FirstOrderBackend,
    PressureBackend,
    backend_names,
    clamp_setpoints,
    open_backend,
    register_backend,
)
from softcath.hardware import backend as backend_module


class RecordingBackend(PressureBackend):
    """A back-end of a user's own: keeps every set-point it was sent."""

    name = "recording"

    def __init__(self, design, arg: str) -> None:
        super().__init__(design)
        self.arg = arg
        self.sent: list[np.ndarray] = []
        self.stopped = False

    def set_pressures(self, pressures_pa) -> np.ndarray:
        p = clamp_setpoints(self.design, pressures_pa)
        self.sent.append(p)
        return p

    def read(self) -> BackendState:
        last = self.sent[-1] if self.sent else np.zeros(3)
        return BackendState(time_s=0.0, setpoints_pa=last, measured_pa=last, estop=self.stopped)

    def estop(self) -> None:
        self.stopped = True

    def reset(self) -> None:
        self.stopped = False


@pytest.fixture
def registry(monkeypatch):
    """The registry, restored after the test."""
    monkeypatch.setattr(backend_module, "_REGISTRY", backend_module._REGISTRY.copy())
    return backend_module._REGISTRY


def test_the_built_in_back_ends_are_registered():
    assert {"sim", "simavr", "serial"} <= set(backend_names())
    with open_backend("sim", PAPER_PROTOTYPE) as b:
        assert isinstance(b, FirstOrderBackend)


def test_interface_module_imports_no_back_end():
    # backend.py is the interface only: it names no implementation module.
    src = open(backend_module.__file__).read()
    for impl in ("first_order", "simavr", "linked", "serial_link"):
        assert f"import {impl}" not in src and f".{impl} import" not in src


def test_a_registered_callable_opens_with_its_argument(registry):
    register_backend("recording", RecordingBackend, usage="recording:NAME")
    b = open_backend("recording:bench-1", PAPER_PROTOTYPE)
    assert isinstance(b, RecordingBackend) and b.arg == "bench-1"
    # set-points above the design limit (827 kPa) are clamped, never passed on
    sent = b.set_pressures([900e3, 100e3, -5.0])
    np.testing.assert_allclose(sent, [PAPER_PROTOTYPE.max_pressure, 100e3, 0.0])
    assert "recording" in backend_names()


def test_a_string_opener_is_imported_only_when_opened(registry, monkeypatch):
    mod = types.ModuleType("softcath_test_lazy_backend")
    mod.opened = []

    def open_it(design, arg):
        mod.opened.append(arg)
        return RecordingBackend(design, arg)

    mod.open_it = open_it
    register_backend("lazy", "softcath_test_lazy_backend:open_it")
    # registering did not need the module
    assert "softcath_test_lazy_backend" not in sys.modules
    monkeypatch.setitem(sys.modules, "softcath_test_lazy_backend", mod)
    open_backend("lazy", PAPER_PROTOTYPE)
    assert mod.opened == [""]


def test_registry_refuses_bad_registrations(registry):
    with pytest.raises(InputError, match="already registered"):
        register_backend("sim", RecordingBackend)
    register_backend("sim", RecordingBackend, replace=True)
    assert isinstance(open_backend("sim", PAPER_PROTOTYPE), RecordingBackend)
    with pytest.raises(InputError, match="module:function"):
        register_backend("nofunc", "softcath.hardware.first_order")
    with pytest.raises(InputError, match="must be letters"):
        register_backend("a b", RecordingBackend)
    with pytest.raises(InputError, match="callable"):
        register_backend("notcallable", 42)


def test_unknown_back_end_names_the_choices_with_their_usage():
    with pytest.raises(InputError) as exc:
        open_backend("nope", PAPER_PROTOTYPE)
    msg = str(exc.value)
    assert "unknown back-end 'nope'" in msg
    assert "serial:PORT" in msg and "simavr[:SPEED]" in msg and "sim" in msg


def test_a_registered_back_end_drives_the_control_loop(registry):
    from softcath.control import ControlLoop
    from support.inverse import fake_solver

    register_backend("recording", RecordingBackend)
    backend = open_backend("recording", PAPER_PROTOTYPE)
    t = [0.0]

    def sleep(dt):
        t[0] += dt

    loop = ControlLoop(PAPER_PROTOTYPE, backend, rate_hz=100.0, clock=lambda: t[0],
                       sleep=sleep, solver=fake_solver(), pose="slack")
    loop.set_stick(300, 0)
    stats = loop.run_for(0.1)
    assert stats.steps == 10 and len(backend.sent) >= 10
    assert np.all(backend.sent[-1] >= 0) and np.any(backend.sent[-1] > 0)
    assert np.all(backend.sent[-1] <= PAPER_PROTOTYPE.max_pressure)
