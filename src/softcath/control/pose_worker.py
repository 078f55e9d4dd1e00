"""Forward kinematics for the display, in a child process, so the control loop never waits.

A pose computed in a thread of the loop's own process holds the interpreter
lock the loop needs to wake on time; in a child process it cannot, so the
loop's timing does not depend on what the forward model costs (milliseconds
for ``combine="paper"`` or the reference solver). The measurements behind
this choice, and how the pose in the loop's slack (``pose="slack"``) compares,
are in docs/performance.md ("The displayed pose"). :class:`PoseProcess` runs
the forward model in a child process (a fresh interpreter, safe next to other
threads). The loop
:meth:`~PoseProcess.post`\\ s the latest measured pressures and
:meth:`~PoseProcess.poll`\\ s for a finished pose; both return at once. The
child works on one request at a time, at most ``rate_hz`` a second, and the
parent only ever keeps the newest request waiting, so nothing queues up.
:meth:`~PoseProcess.wait_ready` waits for the child's start-up (imports, the
model's own tables), so that a loop does not start its schedule while a new
process competes for the processor.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from multiprocessing.connection import Connection

import numpy as np

__all__ = ["PoseProcess"]


def _serve(conn, rate_hz: float) -> None:
    """The child: the forward model, then pressures in, (pressures, tip, backbone) out."""
    gap = 1.0 / rate_hz
    try:
        forward = conn.recv()
    except Exception as exc:
        conn.send(("error", None, repr(exc), None))
        return
    try:
        forward.pose(np.zeros(3))  # imports and the model's own tables, before the loop runs
        conn.send(("ready", None, None, None))
    except Exception as exc:
        conn.send(("error", None, repr(exc), None))
        return
    while True:
        try:
            p = conn.recv()
        except (EOFError, OSError):
            return
        if p is None:
            return
        t0 = time.perf_counter()
        try:
            tip, backbone = forward.pose(p)
            # the second item keeps its type: a camera's "pose" is an 8-bit image
            conn.send(("pose", p, np.asarray(tip, float), np.asarray(backbone)))
        except Exception as exc:  # reported to the parent, which keeps its last pose
            conn.send(("error", p, repr(exc), None))
        rest = gap - (time.perf_counter() - t0)
        if rest > 0:
            time.sleep(rest)


class PoseProcess:
    """``forward.pose`` in a child process.

    The child is a fresh interpreter running :func:`_child_main`, not a
    ``multiprocessing`` child: those
    re-run the parent's main script, which a script without a ``__main__``
    guard does not survive. The two talk over a socket pair with
    :class:`multiprocessing.connection.Connection`.

    Args:
        forward: a picklable forward model with ``pose(pressures_pa) -> (tip, backbone)``
            (its module must be importable from the parent's ``sys.path``); anything
            with such a ``pose`` serves (the simulated endoscope camera,
            :mod:`softcath.app.closed_loop`, answers with its image).
        rate_hz: the most poses a second the child computes.
        nice: the child's niceness (5: the display can wait; 0: a simulated
            camera, which is the device's and keeps its frame rate).
    """

    def __init__(self, forward, rate_hz: float = 30.0, nice: int = 5) -> None:
        parent_sock, child_sock = socket.socketpair()
        env = dict(os.environ)
        env["PYTHONPATH"] = os.pathsep.join(p for p in sys.path if p)
        # Its own process group: a Ctrl-C in the terminal goes to the whole foreground
        # group, and a child still importing would die of it with a traceback; the
        # parent ends this process (close), or it ends when the parent's socket closes.
        self._proc = subprocess.Popen(
            [sys.executable, "-c", _CHILD, str(child_sock.fileno()), repr(float(rate_hz)),
             str(int(nice))],
            pass_fds=(child_sock.fileno(),), env=env, stdin=subprocess.DEVNULL,
            process_group=0)
        child_sock.close()
        self._conn = Connection(parent_sock.detach())
        self._conn.send(forward)
        self._busy = True  # until the child says it is ready
        self.ready = False
        self._pending: np.ndarray | None = None
        self.errors = 0
        self.last_error: str | None = None

    def post(self, pressures_pa: np.ndarray) -> None:
        """Ask for the pose at these pressures (replaces any request not yet sent)."""
        self._pending = np.asarray(pressures_pa, float).copy()
        self._send()

    def _send(self) -> None:
        if self.ready and not self._busy and self._pending is not None:
            try:
                self._conn.send(self._pending)
                self._busy = True
            except (OSError, ValueError):
                pass  # the child is gone; the loop keeps its last pose
            self._pending = None

    def poll(self):
        """A finished pose ``(pressures, tip, backbone)``, or None; never blocks."""
        if not self.ready or not self._busy:
            return None
        try:
            if not self._conn.poll():
                return None
            kind, p, a, b = self._conn.recv()
        except (EOFError, OSError):
            self._busy = False
            return None
        self._busy = False
        self._send()
        if kind == "pose":
            return p, a, b
        self.errors += 1
        self.last_error = a
        return None

    def wait_ready(self, timeout_s: float = 60.0) -> bool:
        """Wait until the child has loaded the model (True), failed or timed out (False).

        ``timeout_s=0`` only looks.
        """
        if self.ready:
            return True
        try:
            if not self._conn.poll(timeout_s):
                return False
            kind, _, a, _ = self._conn.recv()
        except (EOFError, OSError):
            return False
        if kind != "ready":
            self.errors += 1
            self.last_error = a
            return False
        self.ready = True
        self._busy = False
        self._send()
        return True

    @property
    def alive(self) -> bool:
        return self._proc.poll() is None

    def close(self) -> None:
        """Stop the child (it finishes the pose in hand first, or is terminated after 2 s)."""
        try:
            self._conn.send(None)
        except (OSError, ValueError):
            pass
        try:
            self._proc.wait(2.0)
        except subprocess.TimeoutExpired:
            self._proc.terminate()
            try:
                self._proc.wait(1.0)
            except subprocess.TimeoutExpired:
                self._proc.kill()
                self._proc.wait()
        self._conn.close()


def _child_main() -> None:
    """Entry of the child interpreter: ``argv`` = [.., socket fd, rate, niceness]."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent stops this process
    try:
        # the display can wait (nice 5): the control loop and everyone else first
        os.nice(int(sys.argv[3]))
    except OSError:
        pass
    _serve(Connection(int(sys.argv[1])), float(sys.argv[2]))


# Run with -c rather than -m: the package imports this module, and running a
# module of an imported package with -m makes runpy import it twice.
_CHILD = "from softcath.control.pose_worker import _child_main; _child_main()"
