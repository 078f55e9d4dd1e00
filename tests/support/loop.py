"""The real control loop on the first-order simulator, inverting the stand-in forward model.

Core only (numpy, scipy): the store and control tests use it without the app.
"""

from __future__ import annotations

from softcath import PAPER_PROTOTYPE
from softcath.control import ControlLoop
from softcath.hardware import FirstOrderBackend

from .inverse import fake_solver

__all__ = ["shared_solver", "make_loop"]

_SOLVER = None


def shared_solver():
    """One IK solver on the stand-in forward model, built once per test run."""
    global _SOLVER
    if _SOLVER is None:
        _SOLVER = fake_solver()
    return _SOLVER


def make_loop(*, tau_s: float = 0.02, rate_hz: float = 200.0, **kw) -> ControlLoop:
    """A ControlLoop on a FirstOrderBackend (time constant ``tau_s``) and the shared solver.

    The displayed pose is computed in the loop's slack (``pose="slack"``), not in a
    helper process: the stand-in model lives in this folder.
    """
    backend = FirstOrderBackend(PAPER_PROTOTYPE, time_constant_s=tau_s)
    kw.setdefault("pose", "slack")
    return ControlLoop(PAPER_PROTOTYPE, backend, rate_hz=rate_hz, solver=shared_solver(), **kw)
