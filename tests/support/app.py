"""What the app, store and browser tests share: a session on the real control loop.

The sessions here run the real ``softcath.control.ControlLoop`` on the
first-order simulator back-end. The loop's inverse kinematics inverts the
closed-form stand-in forward model of :mod:`support.inverse` (exact and
fast, not a model of the device), so that these tests exercise the app and
the loop, not the kinematics; the command-line tests (``softcath teleop`` in a
subprocess) run the shipped chain with the real forward model.
"""

from __future__ import annotations

import contextlib
import time

from softcath import PAPER_PROTOTYPE
from softcath.hardware import FirstOrderBackend

from .loop import shared_solver

__all__ = ["make_session", "live_server", "wait_for", "real_chain_available"]


def make_session(*, tau_s: float = 0.02, recorder=None, backend=None, **kw):
    """A TeleopSession on the real ControlLoop, the simulator and the stand-in forward model.

    The loop computes the displayed pose in its own slack (``pose="slack"``)
    rather than in a helper process: the stand-in model lives in this folder,
    and a child interpreter per test session would cost a second each. The
    shipped default (a helper process) runs in the command-line tests.
    """
    from softcath.app.session import TeleopSession

    if backend is None:
        backend = FirstOrderBackend(PAPER_PROTOTYPE, time_constant_s=tau_s)
    kw.setdefault("rate_hz", 200.0)
    kw.setdefault("backend_name", backend.name)
    return TeleopSession(PAPER_PROTOTYPE, backend, recorder=recorder,
                         loop_kwargs={"solver": shared_solver(), "pose": "slack"}, **kw)


@contextlib.contextmanager
def live_server(session, **app_kw):
    """The app served by uvicorn on 127.0.0.1 (a free port) for the duration of the block."""
    from softcath.app.server import ServerThread, create_app

    app = create_app(session, **app_kw)
    srv = ServerThread(app, "127.0.0.1", 0).start()
    try:
        yield srv
    finally:
        srv.stop()


def wait_for(predicate, timeout: float = 10.0, interval: float = 0.02):
    """Poll ``predicate`` until it is truthy; return its value (fail after ``timeout``)."""
    deadline = time.monotonic() + timeout
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"condition not met within {timeout} s")
        time.sleep(interval)


def real_chain_available() -> str | None:
    """None when the shipped chain (real forward kinematics) can run, else why not."""
    from softcath.errors import SoftcathError
    from softcath.inverse import get_solver

    try:
        get_solver(PAPER_PROTOTYPE)
    except SoftcathError as exc:
        return str(exc)
    return None


def test_session_runs_the_real_loop():
    # The session must sit on softcath.control's loop, not on a double of it.
    from softcath.control import ControlLoop

    s = make_session()
    try:
        assert type(s.loop) is ControlLoop
        rec = s.loop.step()
        assert rec.setpoints_pa.shape == (3,) and rec.backbone_m.shape == (16, 3)
    finally:
        s.stop()
