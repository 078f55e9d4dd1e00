"""The live session in a process of its own, so that no web request can hold the loop.

In one process the control loop and the web server share one interpreter
lock: while the server parses a large body or answers a flood of requests,
the loop's thread waits for the lock and misses its deadlines (measured
before this split: a 50 MB body cost the 200 Hz loop 140 ticks, a flood of
750 stick posts a second 30 % of them; figures now in docs/performance.md).
:class:`SessionProcess` runs the whole :class:`~softcath.app.session.TeleopSession`
(loop, back-end, silence watchdog, recorder) in a child interpreter and
offers the web server the same :class:`~softcath.app.session.Session`
interface:

- commands are checked here (the same checks as the session's), then queued
  for a sender thread, so that a request handler never waits on the child;
  a stick, target or heartbeat still queued when the next of its kind comes
  is replaced by it (the newest wins, nothing piles up). E-stop and reset
  wait for the child's answer, so the page learns whether they went through;
- the child streams its state after each loop step (at most
  :data:`PUBLISH_HZ` a second); :meth:`SessionProcess.state` returns the
  newest, shown as a lost link once it is older than
  :data:`~softcath.app.session.STALE_AFTER_S` or the child has died; with
  the closed loop it also sends each new camera image for the page (JPEG, at
  the camera's image rate, :meth:`SessionProcess.camera_image`);
- the child vents and stops when told to, and by itself when the server
  process goes away (its end of the socket closes), so a killed server never
  leaves the device pressurized; SIGTERM does the same. It ignores SIGINT:
  Ctrl-C in a terminal reaches the whole process group, and the server stops
  the child in order (vent, stop the loop, close the back-end and recording).

The child is a fresh interpreter (``sys.executable -c``), as for the pose
worker (:mod:`softcath.control.pose_worker`), talking over a socket pair with
:class:`multiprocessing.connection.Connection`.
"""

from __future__ import annotations

import collections
import contextlib
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from multiprocessing.connection import Connection
from typing import Any

from ..design import EndEffectorDesign
from ..errors import BackendError, CommandRefused, InputError
from .session import STALE_AFTER_S, check_stick_command, check_target_mm

__all__ = ["SessionSpec", "SessionProcess", "PUBLISH_HZ", "ControlProcessError"]

#: The most state messages a second the child sends: above the page's 60 frames a
#: second, and half the loop's 200 Hz, since each message wakes a thread in the server
#: that takes the server's interpreter lock (a state is at most 10 ms old).
PUBLISH_HZ = 100.0

#: Commands kept waiting for the child at most (E-stop and reset are never dropped).
_QUEUE_LIMIT = 256


class ControlProcessError(BackendError):
    """The control process did not answer, or has ended."""


@dataclass
class SessionSpec:
    """Everything the child needs to build the session (picklable).

    ``backend`` is a back-end name for :func:`softcath.hardware.open_backend`
    (``sim``, ``simavr``, ``serial:PORT``): the back-end is opened in the
    child, which owns the serial port or the simulator. ``record`` is a
    recording path (a :class:`softcath.store.Recorder` is opened there).
    """

    design: EndEffectorDesign
    backend: str = "sim"
    rate_hz: float = 200.0
    method: str = "model"
    silence_s: float = 1.0
    record: str | None = None
    loop_kwargs: dict[str, Any] = field(default_factory=dict)
    #: the closed loop on the simulated camera (softcath.app.closed_loop.ClosedLoopSpec)
    closed_loop: Any = None


def _build(spec: SessionSpec):
    """The child's session: recorder, back-end and loop, as ``softcath teleop`` makes them."""
    from ..hardware import open_backend
    from .session import TeleopSession

    recorder = None
    if spec.record is not None:  # an empty name is refused by the recorder, never ignored
        from ..store import Recorder

        recorder = Recorder(spec.record, backend=spec.backend, rate_hz=spec.rate_hz,
                            design=spec.design)
    try:
        backend = open_backend(spec.backend, spec.design)
    except BaseException:
        if recorder is not None:
            recorder.close()
        raise
    try:
        return TeleopSession(spec.design, backend, backend_name=spec.backend,
                             rate_hz=spec.rate_hz, method=spec.method,
                             silence_s=spec.silence_s, recorder=recorder,
                             loop_kwargs=spec.loop_kwargs, closed_loop=spec.closed_loop)
    except BaseException:
        backend.close()
        if recorder is not None:
            recorder.close()
        raise


def _picklable(exc: BaseException) -> BaseException:
    import pickle

    try:
        pickle.loads(pickle.dumps(exc))
        return exc
    except Exception:  # noqa: BLE001 - any exception must reach the parent somehow
        return ControlProcessError(f"{type(exc).__name__}: {exc}")


class _Child:
    """The child's side: build the session, run commands, publish the state."""

    def __init__(self, conn: Connection) -> None:
        self.conn = conn
        self.send_lock = threading.Lock()
        self.session = None
        self.stopping = threading.Event()
        self.command_errors = 0

    def send(self, msg) -> None:
        with self.send_lock:
            self.conn.send(msg)

    def publish(self) -> None:
        """Send the state after each new loop step (at most PUBLISH_HZ a second)."""
        gap = 1.0 / PUBLISH_HZ
        last_step = last_image = None
        while not self.stopping.is_set():
            t0 = time.monotonic()
            try:
                st = self.session.state()
                if st["step"] != last_step or st["link"] != "ok":
                    last_step = st["step"]
                    self.send(("state", st))
                image = self.session.camera_image()
                if image is not None and image[0] != last_image:
                    last_image = image[0]
                    self.send(("camera", image))
            except (OSError, ValueError):
                return  # the parent is gone; the main thread vents and stops
            except Exception:  # noqa: BLE001 - publishing must not end on one bad state
                self.command_errors += 1
            # Always some sleep: at real-time priority a thread that never sleeps would
            # keep a processor from everyone else.
            time.sleep(max(gap - (time.monotonic() - t0), gap / 2))

    def run(self) -> None:
        try:
            spec = self.conn.recv()
            self.session = _build(spec)
            self.send(("built", self.session.config(), self.session.workspace()))
        except BaseException as exc:  # noqa: BLE001 - reported to the parent, which raises it
            with contextlib.suppress(Exception):
                self.send(("error", _picklable(exc)))
            return
        try:
            self._serve()
        finally:
            self.stopping.set()
            final = None
            try:
                self.session.stop()  # vent, stop the loop, close back-end and recording
                final = self.session.stats()
                final["command_errors"] = self.command_errors
            finally:
                with contextlib.suppress(Exception):
                    self.send(("stopped", final))

    def _realtime_threads(self) -> None:
        """Every thread of this process at the loop's SCHED_FIFO priority, if the loop has it.

        The loop's thread alone at real-time priority is not enough: the threads
        beside it (commands, publishing the state, the recorder's writer, the
        silence watchdog) share its interpreter lock, and one of them preempted by
        the busy machine while it holds the lock stalls the loop behind it. Each
        sleeps most of the time and works for microseconds to a fraction of a
        millisecond at a time. The pose process, a process of its own, stays at
        normal priority (nice 5).
        """
        loop = self.session.loop
        prio = getattr(loop, "realtime_priority", None)
        if prio is None or getattr(loop, "realtime_error", None):
            return
        with contextlib.suppress(OSError):
            for tid in os.listdir("/proc/self/task"):
                with contextlib.suppress(AttributeError, OSError, ValueError):
                    os.sched_setscheduler(int(tid), os.SCHED_FIFO, os.sched_param(prio))

    def _serve(self) -> None:
        publisher = None
        while True:
            try:
                msg = self.conn.recv()
            except (EOFError, OSError):
                return  # the server process is gone: vent and stop (in run)
            kind = msg[0]
            if kind == "stop":
                return
            if kind == "start":
                try:
                    self.session.start()
                    publisher = threading.Thread(target=self.publish, daemon=True,
                                                 name="softcath-publish")
                    publisher.start()
                    self._realtime_threads()
                    self.send(("started",))
                except BaseException as exc:  # noqa: BLE001 - the parent raises it
                    self.send(("error", _picklable(exc)))
                    return
                continue
            _, mid, name, args = msg
            try:
                result = getattr(self.session, name)(*args)
                error = None
            except Exception as exc:  # noqa: BLE001 - reported, the child carries on
                result, error = None, _picklable(exc)
                self.command_errors += 1
            if mid is not None:
                self.send(("reply", mid, result, error))


def _child_main() -> None:
    """Entry of the child interpreter: ``argv`` = [.., socket fd]."""
    # Ctrl-C reaches the whole process group; the parent stops this process in order.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))  # vents on the way out (run)
    _Child(Connection(int(sys.argv[1]))).run()


_CHILD = "from softcath.app.control_process import _child_main; _child_main()"


class _Reply:
    def __init__(self) -> None:
        self.done = threading.Event()
        self.result: Any = None
        self.error: BaseException | None = None


class SessionProcess:
    """A :class:`~softcath.app.session.TeleopSession` run in a child process.

    Construction starts the child and waits until it has built the session
    (back-end open, recording created): errors there (an unknown back-end, a
    recording path that does not exist) are raised here, as the in-process
    session would. :meth:`start` starts the loop; :meth:`stop` vents and ends
    the child, after which :meth:`stats` gives its final figures.

    Args:
        spec: what to build (:class:`SessionSpec`).
        build_timeout_s: how long the child may take to build the session
            (imports, inverse-kinematics tables), s.
        answer_timeout_s: how long an E-stop, reset or stats request waits
            for the child's answer, s.
    """

    mode = "live"

    def __init__(self, spec: SessionSpec, *, build_timeout_s: float = 120.0,
                 answer_timeout_s: float = 2.0) -> None:
        self.spec = spec
        self.answer_timeout_s = float(answer_timeout_s)
        parent_sock, child_sock = socket.socketpair()
        env = dict(os.environ)
        env["PYTHONPATH"] = os.pathsep.join(p for p in sys.path if p)
        # Its own process group as well: a Ctrl-C in the terminal does not reach it at
        # all (not even while the interpreter is still importing), the parent stops it.
        self._proc = subprocess.Popen([sys.executable, "-c", _CHILD, str(child_sock.fileno())],
                                      pass_fds=(child_sock.fileno(),), env=env,
                                      stdin=subprocess.DEVNULL, process_group=0)
        child_sock.close()
        self._conn = Connection(parent_sock.detach())
        self._send_lock = threading.Lock()
        self._lock = threading.Lock()
        self._wake = threading.Condition(self._lock)
        self._queue: collections.deque = collections.deque()
        self._replies: dict[int, _Reply] = {}
        self._next_id = 0
        self._state: dict[str, Any] | None = None
        self._state_mono = 0.0
        self._camera: tuple[int, bytes, dict[str, Any]] | None = None
        self._final: dict[str, Any] | None = None
        self._dropped = 0
        self._stopped = threading.Event()
        self._closed = False
        self._started = False
        try:
            self._conn.send(spec)
            if not self._conn.poll(build_timeout_s):
                raise ControlProcessError(
                    f"the control process did not build the session within {build_timeout_s:g} s")
            msg = self._conn.recv()
        except BaseException:
            self._kill()
            raise
        if msg[0] == "error":
            self._kill()
            raise msg[1]
        _, self._config, self._workspace = msg
        self._config = {**self._config, "control_process": True}
        self.design = spec.design
        self.backend_name = spec.backend
        self.silence_s = spec.silence_s
        self.rate_hz = spec.rate_hz
        self._limit_mm = float(self._config["target_limit_mm"])
        self._started_ev = threading.Event()
        self._start_error: BaseException | None = None
        self._reader = threading.Thread(target=self._read, name="softcath-control-read",
                                        daemon=True)
        self._sender = threading.Thread(target=self._send_queued, name="softcath-control-send",
                                        daemon=True)
        self._reader.start()
        self._sender.start()

    @property
    def pid(self) -> int:
        """The child's process id."""
        return self._proc.pid

    @property
    def alive(self) -> bool:
        return self._proc.poll() is None

    # ------------------------------------------------------------------ the wire
    def _read(self) -> None:
        while True:
            try:
                msg = self._conn.recv()
            except (EOFError, OSError):
                break
            kind = msg[0]
            if kind == "state":
                with self._lock:
                    self._state, self._state_mono = msg[1], time.monotonic()
            elif kind == "camera":
                with self._lock:
                    self._camera = msg[1]
            elif kind == "reply":
                _, mid, result, error = msg
                with self._lock:
                    reply = self._replies.pop(mid, None)
                if reply is not None:
                    reply.result, reply.error = result, error
                    reply.done.set()
            elif kind == "started":
                self._started_ev.set()
            elif kind == "error":
                self._start_error = msg[1]
                self._started_ev.set()
            elif kind == "stopped":
                self._final = msg[1]
                break
        self._stopped.set()
        with self._lock:
            for reply in self._replies.values():
                reply.error = ControlProcessError("the control process has ended")
                reply.done.set()
            self._replies.clear()
            self._wake.notify_all()

    def _send_queued(self) -> None:
        while True:
            with self._lock:
                while not self._queue and not self._closed:
                    self._wake.wait()
                if not self._queue:
                    return
            # Popped and sent under the send lock: an E-stop or reset sent directly
            # (``_post``) cannot slip between a stick's pop and its send.
            with self._send_lock:
                with self._lock:
                    if not self._queue:
                        continue
                    msg = self._queue.popleft()
                try:
                    self._conn.send(msg)
                except (OSError, ValueError):
                    return  # the child is gone; _read fails the waiting replies

    def _post(self, name: str, *args: Any, wait: bool = False) -> Any:
        """Queue a command for the child; with ``wait``, return its answer (or raise)."""
        reply = None
        with self._lock:
            if self._closed or self._stopped.is_set():
                raise ControlProcessError("the control process has ended; restart softcath "
                                          "teleop")
            mid = None
            if wait:
                mid = self._next_id
                self._next_id += 1
                reply = self._replies[mid] = _Reply()
                # Sent from here, ahead of anything queued: an E-stop overtakes the sticks
                # sent before it, and none of them may move the tip after a reset.
                if name in ("estop", "reset"):
                    self._queue.clear()
            else:
                # The newest stick, target or heartbeat replaces one of its kind not yet sent.
                for i, queued in enumerate(self._queue):
                    if queued[1] is None and queued[2] == name:
                        del self._queue[i]
                        self._dropped += 1
                        break
                if len(self._queue) >= _QUEUE_LIMIT:
                    self._dropped += 1
                    return None
            if not wait:
                self._queue.append(("cmd", mid, name, args))
                self._wake.notify()
                return None
        try:
            with self._send_lock:
                self._conn.send(("cmd", mid, name, args))
        except (OSError, ValueError):
            raise ControlProcessError("the control process has ended; restart softcath "
                                      "teleop") from None
        if not reply.done.wait(self.answer_timeout_s):
            with self._lock:
                self._replies.pop(mid, None)
            raise ControlProcessError(f"the control process did not answer {name} within "
                                      f"{self.answer_timeout_s:g} s")
        if reply.error is not None:
            raise reply.error
        return reply.result

    # ------------------------------------------------------------------ life
    def start(self) -> None:
        """Start the loop and the silence watchdog in the child (waits until they run)."""
        if self._started:
            return
        self._started = True
        with self._send_lock:
            self._conn.send(("start",))
        if not self._started_ev.wait(120.0):
            raise ControlProcessError("the control process did not start its loop in 120 s")
        if self._start_error is not None:
            raise self._start_error

    def stop(self, timeout_s: float = 20.0) -> None:
        """Vent, stop the loop, close back-end and recording; end the child."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            self._queue.clear()
            self._wake.notify_all()
        with contextlib.suppress(OSError, ValueError), self._send_lock:
            self._conn.send(("stop",))
        self._stopped.wait(timeout_s)
        try:
            self._proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            self._kill()
        self._reader.join(2.0)
        self._sender.join(2.0)
        self._conn.close()

    def _kill(self) -> None:
        # SIGTERM first: the child vents and closes the back-end on its way out.
        self._proc.terminate()
        try:
            self._proc.wait(5.0)
        except subprocess.TimeoutExpired:
            self._proc.kill()
            self._proc.wait()

    # ------------------------------------------------------------------ commands
    def stick(self, x: int, y: int, t_ms: float | None = None) -> None:
        """Move the thumb-stick (x, y in -512..512, section 5.2); checked here, sent queued."""
        x, y, _ = check_stick_command(x, y, t_ms)
        self._post("stick", x, y, t_ms)

    def target(self, x_mm: float, y_mm: float) -> None:
        """Ask for a front-view tip target, mm."""
        self._post("target", *check_target_mm(x_mm, y_mm, self._limit_mm))

    def estop(self) -> None:
        """Vent every muscle; returns once the child's session has taken the E-stop."""
        self._post("estop", wait=True)

    def reset(self) -> None:
        """Clear an E-stop or a vent; returns once the child has taken it."""
        self._post("reset", wait=True)

    def heartbeat(self) -> None:
        self._post("heartbeat")

    def closed_loop(self, on: bool) -> None:
        """Close or open the loop on the camera; waits for the child (which may refuse)."""
        if not isinstance(on, bool):
            raise InputError(f"closed loop 'on' must be true or false, got {str(on)[:40]!r}")
        self._post("closed_loop", on, wait=True)

    def camera_target(self, u_px: float, v_px: float) -> None:
        """A target where the camera image was clicked (pixels); the child converts it."""
        self._post("camera_target", u_px, v_px, wait=True)

    def camera_image(self) -> tuple[int, bytes, dict[str, Any]] | None:
        """The newest camera image the child sent, or None."""
        with self._lock:
            return self._camera

    def replay_control(self, *_: Any, **__: Any) -> None:
        raise CommandRefused("this is a live session; replay controls need `softcath replay`")

    # ------------------------------------------------------------------ views
    def state(self) -> dict[str, Any]:
        """The child's newest state; a lost link once it is stale or the child has ended."""
        from .state import empty_state

        with self._lock:
            st, mono = self._state, self._state_mono
        out = empty_state(self.backend_name) if st is None else dict(st)
        out["flags"] = list(out.get("flags", []))
        out["mode"] = self.mode
        if st is not None and (not self.alive or time.monotonic() - mono > STALE_AFTER_S):
            out["link"] = "lost"
            out["age_s"] = round(max(out.get("age_s", 0.0), time.monotonic() - mono), 3)
            if "loop_stopped" not in out["flags"]:
                out["flags"].append("loop_stopped")
        return out

    def config(self) -> dict[str, Any]:
        return dict(self._config)

    def workspace(self) -> dict[str, Any] | None:
        return self._workspace

    def stats(self) -> dict[str, Any]:
        """The child's counters (its final ones once stopped), plus this side's."""
        out = None
        if self._final is not None:
            out = dict(self._final)
        elif not self._stopped.is_set():
            with contextlib.suppress(ControlProcessError):
                out = self._post("stats", wait=True)
        if out is None:  # the child died (or hangs) without its final figures
            out = {"steps": None, "silence_vents": None, "recording": None, "loop": None,
                   "stick_event_to_setpoint": {"n": 0, "p50_ms": None, "p95_ms": None,
                                               "p99_ms": None, "max_ms": None},
                   "error": "the control process ended without its final figures"}
        out["control_process"] = {"pid": self._proc.pid, "alive": self.alive,
                                  "exit_code": self._proc.poll(),
                                  "commands_replaced": self._dropped}
        return out
