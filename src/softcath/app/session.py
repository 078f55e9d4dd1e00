"""The live teleoperation session: the control loop, its back-end, recording, safety.

:class:`TeleopSession` owns one ``softcath.control.ControlLoop`` running
against a pressure back-end (``softcath.hardware.open_backend``) and adds what
the page needs around it:

- commands from any number of clients (stick, target, E-stop, reset), in the
  paper's units at the edge (section 5.2: the stick is -512..+512 per axis);
- the **vent-on-silence** rule: once a client has commanded motion, if no
  command or heartbeat arrives for ``silence_s`` the set-points are vented
  (the loop's E-stop; an explicit reset resumes). The firmware's watchdog is the
  second line behind it;
- recording of every loop step (:class:`softcath.store.Recorder`);
- the stick-to-set-point latency: the time from a client's stick event
  (its ``t_ms`` stamp, or the server's receipt) to the moment the back-end's
  ``set_pressures`` returned with the set-points of the first step that used it;
- with ``closed_loop`` (``softcath teleop --closed-loop``), the closed loop on
  the simulated endoscope camera (:mod:`softcath.app.closed_loop`): the
  toggle, a click on the camera image as a target, the image itself.

The loop runs in its own thread; commands arrive from the web server's
threads. Everything shared is guarded by one lock. ``softcath teleop`` runs
the whole session in a process of its own
(:class:`softcath.app.control_process.SessionProcess`), so that no request
can hold the loop; :class:`Session` is what the web server needs of either,
and of a replay.
"""

from __future__ import annotations

import collections
import logging
import threading
import time
from collections.abc import Callable
from typing import Any, Protocol

import numpy as np

from ..control.stick import STICK_FULL_SCALE, check_stick
from ..design import EndEffectorDesign
from ..errors import CommandRefused, InputError, check_range
from ..hardware.backend import BackendState, PressureBackend
from ..units import MM, MS
from .state import design_summary, empty_state, state_dict, workspace_dict

__all__ = ["Session", "TeleopSession", "percentiles_ms", "check_target_mm",
           "target_limit_mm", "DEFAULT_SILENCE_S"]

_log = logging.getLogger(__name__)

#: Vent after this long without a command or heartbeat (s); the page beats every 0.1 s.
DEFAULT_SILENCE_S = 1.0

#: A step older than this means the loop has stalled: the page shows the link as lost.
STALE_AFTER_S = 0.5


class Session(Protocol):
    """What the web server (``softcath.app.server.create_app``) needs of a session.

    A live :class:`TeleopSession`, the same in its own process
    (``softcath.app.control_process.SessionProcess``) and a replay
    (``softcath.app.replay.ReplaySession``) all are one. Commands raise
    :class:`~softcath.errors.InputError` (bad value) or :class:`CommandRefused`.
    """

    mode: str

    def start(self) -> None: ...
    def stop(self) -> None: ...
    def state(self) -> dict[str, Any]: ...
    def config(self) -> dict[str, Any]: ...
    def workspace(self) -> dict[str, Any] | None: ...
    def stats(self) -> dict[str, Any]: ...
    def stick(self, x: int, y: int, t_ms: float | None = None) -> None: ...
    def target(self, x_mm: float, y_mm: float) -> None: ...
    def estop(self) -> None: ...
    def reset(self) -> None: ...
    def heartbeat(self) -> None: ...
    def closed_loop(self, on: bool) -> None: ...
    def camera_target(self, u_px: float, v_px: float) -> None: ...
    def camera_image(self) -> tuple[int, bytes, dict[str, Any]] | None: ...
    def replay_control(self, action: str, time_s: float | None = None,
                       speed: float | None = None) -> None: ...


def target_limit_mm(design: EndEffectorDesign) -> float:
    """Largest |x| or |y| a target may have (mm): the end-effector's length.

    The tip cannot move sideways farther than the end-effector is long;
    targets between the hexagon and this bound are moved onto the hexagon by
    the loop (Fig. 25) and reported as ``clamped``.
    """
    return max(design.backbone_length, design.beam_length) / MM


def check_target_mm(x_mm: float, y_mm: float, limit_mm: float) -> tuple[float, float]:
    """A front-view target (mm) checked against +-``limit_mm``; InputError otherwise."""
    for name, v in (("x_mm", x_mm), ("y_mm", y_mm)):
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise InputError(f"target {name} must be a number of mm, got {str(v)[:40]!r}")
        check_range(f"target {name}", v, "mm", -limit_mm, limit_mm)
    return float(x_mm), float(y_mm)


def check_stick_command(x: int, y: int, t_ms: float | None) -> tuple[int, int, float | None]:
    """A stick command checked: (x, y) in stick units, the client's event time in s or None."""
    x, y = check_stick(x, y)
    if t_ms is None:
        return x, y, None
    check_range("t_ms", t_ms, "ms", 0.0)
    return x, y, float(t_ms) * MS


def percentiles_ms(samples_s, qs=(50, 95, 99)) -> dict[str, float | int | None]:
    """Percentiles of latencies given in seconds, as ``p50_ms``... plus ``n``."""
    arr = np.asarray(list(samples_s), dtype=float)
    out: dict[str, float | int | None] = {"n": int(arr.size)}
    for q in qs:
        out[f"p{q}_ms"] = round(float(np.percentile(arr, q)) / MS, 3) if arr.size else None
    out["max_ms"] = round(float(arr.max()) / MS, 3) if arr.size else None
    return out


class _StampedBackend(PressureBackend):
    """The real back-end, with the wall-clock time each ``set_pressures`` returned."""

    def __init__(self, inner: PressureBackend) -> None:
        super().__init__(inner.design)
        self.inner = inner
        self.name = getattr(inner, "name", "backend")
        self.last_set_wall: float | None = None

    def set_pressures(self, pressures_pa) -> np.ndarray:
        sent = self.inner.set_pressures(pressures_pa)
        self.last_set_wall = time.time()
        return sent

    def read(self) -> BackendState:
        return self.inner.read()

    def estop(self) -> None:
        self.inner.estop()

    def reset(self) -> None:
        self.inner.reset()

    def heartbeat(self) -> None:
        self.inner.heartbeat()

    def close(self) -> None:
        self.inner.close()

    def __getattr__(self, name: str) -> Any:
        # Anything else a loop may ask of a particular back-end goes to it unchanged.
        return getattr(self.inner, name)


def _default_loop_factory():
    from ..control import ControlLoop

    return ControlLoop


class TeleopSession:
    """One control loop on one back-end, shared by every connected page.

    Parameters
    ----------
    design, backend:
        The device and an open pressure back-end (the session closes it on
        :meth:`stop`).
    backend_name:
        What the page shows (``sim``, ``simavr``, ``serial:/dev/ttyACM0``).
    rate_hz, method:
        Passed to the control loop.
    silence_s:
        Vent after this long without a command or heartbeat, s, in (0, 60].
    recorder:
        A :class:`softcath.store.Recorder`, or None; closed on :meth:`stop`.
    loop_factory:
        The loop class; ``softcath.control.ControlLoop`` unless a test gives another.
    """

    mode = "live"

    def __init__(self, design: EndEffectorDesign, backend: PressureBackend, *,
                 backend_name: str | None = None, rate_hz: float = 200.0,
                 method: str = "model", silence_s: float = DEFAULT_SILENCE_S,
                 recorder=None, loop_factory: Callable[..., Any] | None = None,
                 loop_kwargs: dict[str, Any] | None = None, closed_loop=None) -> None:
        check_range("silence_s", silence_s, "s", 0.0, 60.0, low_open=True)
        self.design = design
        self.backend_name = backend_name or getattr(backend, "name", "backend")
        self.silence_s = float(silence_s)
        self.rate_hz = float(rate_hz)
        self.recorder = recorder
        self._backend = _StampedBackend(backend)
        self._lock = threading.Lock()
        self._latest: Any = None
        self._latest_mono = 0.0
        self._steps = 0
        self._last_command_mono: float | None = None
        self._armed = False
        self._vent_reason: str | None = None
        self._silence_vents = 0
        self._silence_errors = 0
        self._last_estop_unix_s: float | None = None
        self._silence_last_error: str | None = None
        self._pending_stick: tuple[int, int, float | None, float] | None = None
        self._lat_event: collections.deque = collections.deque(maxlen=5000)
        self._lat_receive: collections.deque = collections.deque(maxlen=5000)
        self._started_mono: float | None = None
        factory = loop_factory or _default_loop_factory()
        self.loop = factory(design, self._backend, rate_hz=rate_hz, method=method,
                            on_step=self._on_step, **(loop_kwargs or {}))
        #: the closed loop on the camera (softcath.app.closed_loop.CameraServo), or None
        self.servo = None
        if closed_loop is not None:
            from ..sim.closed_loop import servo_settings
            from .closed_loop import CameraServo

            # The controller's predictor and lead must be the pneumatics' own lag: the
            # firmware's plant meets a set-point within a frame, the first-order back-end
            # lags by its tau (docs/closed-loop.md, "Pneumatics").
            pneumatics = "plant" if self.backend_name == "simavr" else "lag"
            settings = servo_settings(pneumatics, getattr(backend, "tau", 0.05))
            self.servo = CameraServo(design, self.loop, closed_loop, settings=settings)
            self.loop.set_feedback(self.servo.feedback)
        self._stop = threading.Event()
        self._watchdog = threading.Thread(target=self._watch, name="softcath-silence",
                                          daemon=True)
        self._running = False
        self._closed = False

    # ------------------------------------------------------------------ life
    def start(self) -> None:
        """Start the loop and the silence watchdog."""
        if self._running:
            return
        self._running = True
        # Start-up work before the schedule starts, so that the loop does not begin
        # with a burst of missed deadlines: the loop's helper process for the
        # displayed pose (if it has one), then one tick (the first solve may build
        # look-up tables). The server starts serving only afterwards.
        prepare = getattr(self.loop, "prepare", None)
        if callable(prepare):
            prepare()
        self.loop.step()
        self._started_mono = time.monotonic()
        self.loop.start()
        self._watchdog.start()
        if self.servo is not None:
            try:
                self.servo.start()  # the camera's process and its first frames
            except BaseException:
                self.stop()
                raise

    def stop(self) -> None:
        """Vent, stop the loop, close the back-end and the recording."""
        if not self._running:
            if self.servo is not None:
                self.servo.stop()
            self._close_backend()
            return
        self._running = False
        self._stop.set()
        if self.servo is not None:
            self.servo.stop()  # its last set-points hold until the vent below
        try:
            try:
                self.loop.estop()  # leave nothing pressurized behind
                self._wait_for_vented_step()
            finally:
                self.loop.stop()  # re-raises an error that ended the loop's thread
        finally:
            self._watchdog.join(timeout=2.0)
            self._close_backend()

    def _wait_for_vented_step(self, timeout_s: float = 0.5) -> None:
        """Let the loop run until a step shows the vent, so that the recording ends with it."""
        with self._lock:
            seen = self._steps
        deadline = time.monotonic() + timeout_s
        while getattr(self.loop, "running", False) and time.monotonic() < deadline:
            with self._lock:
                rec, steps = self._latest, self._steps
            if steps > seen and rec is not None and rec.estop:
                return
            time.sleep(min(0.005, 1.0 / self.rate_hz))

    def _close_backend(self) -> None:
        if self._closed:  # stop() may come from the server's shut-down and from the CLI
            return
        self._closed = True
        try:
            self._backend.close()
        finally:
            if self.recorder is not None:
                self.recorder.close()

    # ------------------------------------------------------------------ loop side
    def _on_step(self, rec: Any) -> None:
        """Called by the loop after every step, in the loop's thread (keep it short)."""
        now = time.time()
        with self._lock:
            self._latest = rec
            self._latest_mono = time.monotonic()
            self._steps += 1
            pending = self._pending_stick
            stick = rec.stick
            if pending is not None and rec.estop:
                # Nothing reaches the valves during an E-stop: no latency to measure.
                self._pending_stick = None
            elif pending is not None and stick is not None and \
                    (int(stick[0]), int(stick[1])) == pending[:2]:
                sent = self._backend.last_set_wall or now
                if pending[2] is not None:
                    self._lat_event.append(max(0.0, sent - pending[2]))
                self._lat_receive.append(max(0.0, sent - pending[3]))
                self._pending_stick = None
        if self.recorder is not None:
            self.recorder.record(rec)

    def _watch(self) -> None:
        """The silence watchdog's thread: nothing may end it but :meth:`stop`."""
        period = min(0.05, self.silence_s / 4)
        while not self._stop.wait(period):
            try:
                self._check_silence()
            except Exception as exc:  # noqa: BLE001 - the rule must outlive any failure
                # Still armed: the vent is tried again next period until it goes through.
                with self._lock:
                    self._silence_errors += 1
                    self._silence_last_error = f"{type(exc).__name__}: {exc}"[:200]
                _log.warning("vent on silence failed (retrying): %s", exc)

    def _check_silence(self) -> None:
        with self._lock:
            due = (self._armed and self._last_command_mono is not None
                   and time.monotonic() - self._last_command_mono > self.silence_s)
        if due:
            self._vent("silence", f"no command for {self.silence_s:g} s")

    def _vent(self, reason: str, detail: str) -> None:
        with self._lock:
            self._vent_reason = reason
        # The loop's reset() recentres the target, so the tip does not jump back afterwards.
        # The loop stops sending set-points before it asks the back-end to vent, so even a
        # failing back-end gets no more pressure from here; the exception (if any) goes on
        # with the silence rule still armed, and the watchdog tries again.
        self.loop.estop()
        with self._lock:
            self._armed = False
            if reason == "silence":
                self._silence_vents += 1
        if self.recorder is not None:
            self.recorder.event("vent" if reason == "silence" else "estop", detail)

    # ------------------------------------------------------------------ commands
    def _touch(self, arm: bool) -> None:
        with self._lock:
            self._last_command_mono = time.monotonic()
            if arm and self._vent_reason is None:
                self._armed = True

    def stick(self, x: int, y: int, t_ms: float | None = None) -> None:
        """Move the thumb-stick to (x, y), each in -512..512 (section 5.2).

        ``t_ms`` is the client's wall-clock time of the stick event (ms since
        the epoch); it only feeds the latency figure.
        """
        x, y, t_client = check_stick_command(x, y, t_ms)
        self._touch(arm=True)
        with self._lock:
            # Timed only when it can reach the valves (not during an E-stop or a vent).
            vented = self._vent_reason is not None
            self._pending_stick = None if vented else (x, y, t_client, time.time())
        self.loop.set_stick(x, y)

    def target_limit_mm(self) -> float:
        """Largest |x| or |y| a target may have (mm); see :func:`target_limit_mm`."""
        return target_limit_mm(self.design)

    def target(self, x_mm: float, y_mm: float) -> None:
        """Ask for a tip target in the front view, in mm."""
        x_mm, y_mm = check_target_mm(x_mm, y_mm, self.target_limit_mm())
        self._touch(arm=True)
        self.loop.set_target(x_mm * MM, y_mm * MM)

    def estop(self) -> None:
        """Vent every muscle now; set-points stay zero until :meth:`reset`."""
        self._touch(arm=False)
        self._vent("operator", "E-stop pressed")
        with self._lock:
            self._last_estop_unix_s = time.time()  # when it reached the loop and back-end

    def reset(self) -> None:
        """Clear an E-stop or a vent; the stick returns to centre."""
        self._touch(arm=False)
        with self._lock:
            self._vent_reason = None
            self._armed = False
        if self.servo is not None:
            self.servo.restart()  # from the vented muscles, within its rate limit
        self.loop.reset()
        if self.recorder is not None:
            self.recorder.event("reset", "")

    def heartbeat(self) -> None:
        """A client is still there (the page sends one every 0.1 s)."""
        self._touch(arm=False)

    def replay_control(self, *_: Any, **__: Any) -> None:
        raise CommandRefused("this is a live session; replay controls need `softcath replay`")

    def _servo_or_refuse(self):
        if self.servo is None:
            raise CommandRefused("closed loop needs a camera on the tip, and this session has "
                                 "none: start it with `softcath teleop --closed-loop` (the "
                                 "simulated endoscope camera, sim or simavr back-end)")
        return self.servo

    def closed_loop(self, on: bool) -> None:
        """Close (True) or open the loop on the camera; refused without one."""
        servo = self._servo_or_refuse()
        servo.set_closed(on)
        self._touch(arm=bool(on))
        if self.recorder is not None:
            self.recorder.event("closed_loop", "on" if on else "off")

    def camera_target(self, u_px: float, v_px: float) -> None:
        """A target where the camera image was clicked (pixels): the front-view point
        seen there at the model's tip height."""
        xy = self._servo_or_refuse().pixel_to_target_m(u_px, v_px)
        self.target(float(xy[0]) / MM, float(xy[1]) / MM)

    def camera_image(self) -> tuple[int, bytes, dict[str, Any]] | None:
        """The camera's newest JPEG (number, bytes, what the page draws on it), or None."""
        return None if self.servo is None else self.servo.latest_image()

    # ------------------------------------------------------------------ views
    def state(self) -> dict[str, Any]:
        """The latest step in mm/kPa, with the safety status."""
        with self._lock:
            rec, step, mono = self._latest, self._steps, self._latest_mono
            vent_reason = self._vent_reason
        if rec is None:
            out = empty_state(self.backend_name)
        else:
            age = time.monotonic() - mono
            out = state_dict(rec, step=step - 1, backend=self.backend_name,
                             link_fresh=age < STALE_AFTER_S, age_s=age)
        if self._running and not getattr(self.loop, "running", True):
            # The loop's thread ended on an error: nothing reaches the valves any more.
            out["flags"].append("loop_stopped")
            out["link"] = "lost"
        out["mode"] = self.mode
        out["vent_reason"] = vent_reason if out["estop"] or vent_reason else None
        out["recording"] = self._recording_status()
        out["servo"] = None if self.servo is None else self.servo.status()
        return out

    def _recording_status(self) -> dict[str, Any] | None:
        """What the page shows of the recording: its state, counts, and why it struggles."""
        if self.recorder is None:
            return None
        st = self.recorder.stats()
        return {key: st[key] for key in ("state", "rows_written", "rows_pending",
                                         "rows_dropped", "error")}

    def workspace(self) -> dict[str, Any] | None:
        """The projected workspace hexagon the loop's inverse kinematics uses, in mm."""
        solver = getattr(self.loop, "solver", None)
        ws = getattr(solver, "workspace", None)
        if ws is None:
            return None
        return workspace_dict(ws, solver if hasattr(solver, "surface") else None)

    def config(self) -> dict[str, Any]:
        """What the page needs once: mode, back-end, design, rates, safety settings."""
        return {"mode": self.mode, "backend": self.backend_name, "rate_hz": self.rate_hz,
                "silence_s": self.silence_s, "design": design_summary(self.design),
                "target_limit_mm": self.target_limit_mm(),
                "stick_full_scale": STICK_FULL_SCALE,
                "recording": None if self.recorder is None else str(self.recorder.path),
                "camera": None if self.servo is None else self.servo.config()}

    def stats(self) -> dict[str, Any]:
        """Counters: steps, measured rate, latencies, silence vents, recording."""
        with self._lock:
            steps = self._steps
            lat_e = list(self._lat_event)
            lat_r = list(self._lat_receive)
            vents = self._silence_vents
            vent_errors, vent_error = self._silence_errors, self._silence_last_error
            last_estop = self._last_estop_unix_s
        elapsed = None if self._started_mono is None else time.monotonic() - self._started_mono
        loop_stats = None
        if hasattr(self.loop, "stats"):
            try:
                loop_stats = self.loop.stats()
            except Exception as exc:  # noqa: BLE001 - a stats call must never break the page
                loop_stats = {"error": str(exc)}
            if hasattr(loop_stats, "__dataclass_fields__"):
                import dataclasses

                loop_stats = dataclasses.asdict(loop_stats)
        return {
            "steps": steps,
            "elapsed_s": None if elapsed is None else round(elapsed, 3),
            "step_rate_hz": None if not elapsed else round(steps / elapsed, 2),
            "stick_event_to_setpoint": percentiles_ms(lat_e),
            "stick_receive_to_setpoint": percentiles_ms(lat_r),
            "silence_vents": vents,
            "silence_vent_errors": vent_errors,
            "silence_last_error": vent_error,
            "last_estop_unix_s": last_estop,
            "recording": None if self.recorder is None else self.recorder.stats(),
            "loop": loop_stats,
            "loop_realtime_error": getattr(self.loop, "realtime_error", None),
            "camera": None if self.servo is None else self.servo.stats(),
        }
