"""Play a recording back on the teleoperation page (``softcath replay FILE.db``).

:class:`ReplaySession` has the views of :class:`~softcath.app.session.TeleopSession`
(``state``, ``config``, ``workspace``, ``stats``) so that the same server and
page show it; instead of driving commands it takes the replay controls play,
pause, seek and speed. Only the step index (sequence numbers and times) is
held in memory; the step under the play-head is read from SQLite when the
page asks for it, so hours of recording replay in constant memory.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from ..control.stick import STICK_FULL_SCALE
from ..design import PAPER_PROTOTYPE
from ..errors import CommandRefused, InputError, check_range
from ..store import Recording
from .state import design_summary, empty_state, state_dict, workspace_dict

__all__ = ["ReplaySession", "REPLAY_ACTIONS", "MAX_SPEED"]

REPLAY_ACTIONS = ("play", "pause", "seek", "speed")

#: Fastest playback, times real time.
MAX_SPEED = 50.0


class ReplaySession:
    """A recorded session, played at ``speed`` times real time, looping if ``repeat``.

    ``workspace_fn(design)`` gives the projected hexagon (an object like
    ``softcath.inverse.ProjectedWorkspace``) for the page's front view; None
    leaves the front view without its hexagon.
    """

    mode = "replay"

    def __init__(self, path: str | Path, *, session_id: int | None = None, speed: float = 1.0,
                 repeat: bool = True, clock: Callable[[], float] = time.monotonic,
                 workspace_fn: Callable[[Any], Any] | None = None) -> None:
        check_range("speed", speed, "x real time", 0.0, MAX_SPEED, low_open=True)
        self.path = Path(path)
        self._rec = Recording(self.path)
        try:
            self.info = self._rec.session(session_id)
            self._seq, self._t = self._rec.index(self.info.id)
        except Exception:
            self._rec.close()
            raise
        if self._seq.size == 0:
            self._rec.close()
            raise InputError(f"session {self.info.id} of {str(self.path)!r} has no steps to replay")
        self.design = self.info.design or PAPER_PROTOTYPE
        self.backend_name = f"replay:{self.info.backend}"
        self.repeat = bool(repeat)
        self._clock = clock
        self._workspace_fn = workspace_fn
        self._lock = threading.Lock()
        self._t0 = float(self._t[0])
        self.duration_s = float(self._t[-1] - self._t[0])
        self._speed = float(speed)
        self._playing = True
        self._pos_at_anchor = 0.0
        self._anchor = clock()
        self._cache: tuple[int, Any] | None = None
        self._workspace: tuple[dict[str, Any] | None] | None = None
        self._served = 0

    # ------------------------------------------------------------------ life
    def start(self) -> None:
        with self._lock:
            self._anchor = self._clock()

    def stop(self) -> None:
        with self._lock:
            self._rec.close()

    # ------------------------------------------------------------------ play-head
    def _position(self) -> float:
        """Play-head time from the first step (s); call with the lock held."""
        pos = self._pos_at_anchor
        if self._playing:
            pos += (self._clock() - self._anchor) * self._speed
        if self.duration_s <= 0:
            return 0.0
        if pos > self.duration_s:
            if self.repeat:
                pos = pos % self.duration_s
            else:
                pos = self.duration_s
                self._playing = False
                self._pos_at_anchor = pos
        return pos

    def _rebase(self, pos: float) -> None:
        self._pos_at_anchor = pos
        self._anchor = self._clock()

    def replay_control(self, action: str, time_s: float | None = None,
                       speed: float | None = None) -> None:
        """``play``, ``pause``, ``seek`` (to ``time_s`` from the start) or ``speed``."""
        if action not in REPLAY_ACTIONS:
            raise InputError(f"unknown replay action {action!r}; choose one of "
                             f"{', '.join(REPLAY_ACTIONS)}")
        with self._lock:
            pos = self._position()
            if action == "play":
                if pos >= self.duration_s and not self.repeat:
                    pos = 0.0
                self._rebase(pos)
                self._playing = True
            elif action == "pause":
                self._rebase(pos)
                self._playing = False
            elif action == "seek":
                if time_s is None:
                    raise InputError("seek needs time_s, the time from the recording's start in s")
                check_range("time_s", time_s, "s", 0.0, self.duration_s)
                self._rebase(float(time_s))
            else:
                if speed is None:
                    raise InputError("speed needs speed, times real time")
                check_range("speed", speed, "x real time", 0.0, MAX_SPEED, low_open=True)
                self._rebase(pos)
                self._speed = float(speed)

    # ------------------------------------------------------------------ commands
    def _refuse(self, *_: Any, **__: Any) -> None:
        raise CommandRefused("this is a replay of a recording; stick, target, E-stop, reset "
                             "and the closed loop are disabled")

    stick = target = estop = reset = closed_loop = camera_target = _refuse

    def heartbeat(self) -> None:
        """Nothing to keep alive in a replay."""

    def camera_image(self) -> None:
        """A recording holds no camera images."""
        return None

    # ------------------------------------------------------------------ views
    def _replay_info(self, pos: float) -> dict[str, Any]:
        return {"path": str(self.path), "session_id": self.info.id,
                "started_utc": self.info.started_utc, "steps": int(self._seq.size),
                "duration_s": round(self.duration_s, 6), "time_s": round(pos, 6),
                "playing": self._playing, "speed": self._speed, "repeat": self.repeat}

    def state(self) -> dict[str, Any]:
        with self._lock:
            pos = self._position()
            k = int(np.searchsorted(self._t, self._t0 + pos, side="right")) - 1
            k = max(0, min(k, self._seq.size - 1))
            seq = int(self._seq[k])
            if self._cache is not None and self._cache[0] == seq:
                frame = self._cache[1]
            else:
                frame = self._rec.frame(self.info.id, seq)
                self._cache = (seq, frame)
            self._served += 1
            info = self._replay_info(pos)
        if frame is None:  # pragma: no cover - index and table come from one file
            out = empty_state(self.backend_name)
        else:
            out = state_dict(frame, step=seq, backend=self.backend_name)
        out["mode"] = self.mode
        out["vent_reason"] = None
        out["replay"] = info
        return out

    def workspace(self) -> dict[str, Any] | None:
        if self._workspace is None:  # built once: it may sample forward kinematics
            ws = None if self._workspace_fn is None else self._workspace_fn(self.design)
            self._workspace = (None if ws is None else workspace_dict(ws),)
        return self._workspace[0]

    def config(self) -> dict[str, Any]:
        with self._lock:
            info = self._replay_info(self._position())
        return {"mode": self.mode, "backend": self.backend_name, "rate_hz": self.info.rate_hz,
                "silence_s": None, "design": design_summary(self.design),
                "target_limit_mm": None, "stick_full_scale": STICK_FULL_SCALE,
                "recording": str(self.path), "replay": info}

    def stats(self) -> dict[str, Any]:
        return {"steps": int(self._seq.size), "frames_served": self._served,
                "duration_s": self.duration_s}
