"""Record every control-loop step into SQLite, committed in small batches.

:class:`Recorder` is fed from the control loop's ``on_step`` callback
(``softcath.control.ControlLoop``), which runs at the loop rate (200 Hz by
default). :meth:`Recorder.record` therefore only appends the step to a queue; a
writer thread converts the queued steps to rows (file units: mm, kPa;
:mod:`softcath.store.schema`) and commits them every ``commit_interval_s``
(0.25 s by default).

What a recording promises:

- **Nothing is lost silently.** A write that fails (a full disk, another process
  holding the file's lock, an I/O error) is retried with a growing pause, the
  rows kept in order; :attr:`Recorder.state` turns ``"retrying"`` with the
  reason in :attr:`Recorder.error` until a write succeeds again. Only when the
  queue (``max_pending`` steps, 60 s at 200 Hz) overflows are the oldest steps
  dropped, and every dropped step is counted (:attr:`Recorder.rows_dropped`), so
  ``rows_written + rows_pending + rows_dropped`` is always the number of steps
  given to :meth:`Recorder.record`.
- **The ``.db`` file alone is the recording**, but for its last seconds: the
  log (``FILE.db-wal``) is checkpointed into it every ``checkpoint_interval_s``
  and truncated on :meth:`Recorder.close`. A process killed with SIGKILL loses
  at most the last uncommitted batch; a copy of ``FILE.db`` without its log
  loses at most the steps since the last checkpoint.
- The file is created private (0600) and only ever in a file that is new or
  already a softcath recording (:mod:`softcath.store.database`).
"""

from __future__ import annotations

import collections
import json
import sqlite3
import threading
import time
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError
from ..units import KPA, MM
from .database import open_for_writing
from .schema import STEP_COLUMNS

__all__ = ["Recorder", "step_row", "flags_text", "measured_tip_fields"]

_INSERT_STEP = (
    "INSERT INTO steps (session_id, " + ", ".join(c for c, _, _ in STEP_COLUMNS) + ") VALUES ("
    + ", ".join("?" * (len(STEP_COLUMNS) + 1)) + ")"
)


def flags_text(flags: Iterable[str] | str | None) -> str:
    """A step's flags (``StepRecord.flags``, a tuple of words) as stored: joined by commas."""
    if flags is None:
        return ""
    if isinstance(flags, str):
        return flags
    return ",".join(str(f) for f in flags)


def _opt_float(value: float) -> float | None:
    v = float(value)
    return v if np.isfinite(v) else None


def measured_tip_fields(measured_tip_m, flags: Iterable[str] | str | None = None
                        ) -> tuple[float | None, float | None, int | None]:
    """``(measured_tip_x_mm, measured_tip_y_mm, camera_tracking)`` of a step's measured tip.

    ``measured_tip_m`` is ``StepRecord.measured_tip_m``: the camera's front-view
    tip (x, y) in m, NaN when not measured, None for a record made without it.
    A step not measured whose ``flags`` say ``tracking_lost`` (the closed loop
    lost the tip mark) is stored with ``camera_tracking`` 0; one without that
    flag (open loop) with NULL.
    """
    if measured_tip_m is None:
        return None, None, None
    xy = np.asarray(measured_tip_m, dtype=float).reshape(-1)
    if xy.size != 2:
        raise ValueError(f"measured_tip_m needs (x, y) in m, got {xy.size} values")
    if np.all(np.isfinite(xy)):
        return float(xy[0] / MM), float(xy[1] / MM), 1
    words = flags.split(",") if isinstance(flags, str) else (flags or ())
    return None, None, (0 if "tracking_lost" in words else None)


def step_row(session_id: int, seq: int, rec: Any, *, backbone: bool = True) -> tuple:
    """One ``steps`` row (file units) from a loop step record (SI).

    ``rec`` is a ``softcath.control.StepRecord`` or anything with its fields
    (``time_s``, ``stick`` (None when driven by a target), ``target_m``,
    ``reached_m``, ``clamped``, ``sector``, ``setpoints_pa``, ``measured_pa``,
    ``tip_m``, ``predicted_tip_m`` (optional), ``backbone_m``, ``estop``,
    ``link_ok``, ``flags``, ``measured_tip_m`` (optional,
    :func:`measured_tip_fields`)).
    """
    stick = rec.stick if rec.stick is not None else (None, None)
    target = np.asarray(rec.target_m, dtype=float) / MM
    reached = np.asarray(rec.reached_m, dtype=float) / MM
    setp = np.asarray(rec.setpoints_pa, dtype=float) / KPA
    meas = np.asarray(rec.measured_pa, dtype=float) / KPA
    tip = np.asarray(rec.tip_m, dtype=float) / MM
    pred = getattr(rec, "predicted_tip_m", None)
    pred = np.full(3, np.nan) if pred is None else np.asarray(pred, dtype=float) / MM
    blob = None
    bb = getattr(rec, "backbone_m", None)
    if backbone and bb is not None:
        blob = (np.asarray(bb, dtype=float) / MM).astype("<f4").tobytes()
    sector = getattr(rec, "sector", None)
    return (
        session_id, seq, float(rec.time_s),
        None if stick[0] is None else int(stick[0]), None if stick[1] is None else int(stick[1]),
        _opt_float(target[0]), _opt_float(target[1]),
        _opt_float(reached[0]), _opt_float(reached[1]),
        int(bool(rec.clamped)), None if sector is None else int(sector),
        *(_opt_float(v) for v in setp), *(_opt_float(v) for v in meas),
        *(_opt_float(v) for v in tip), *(_opt_float(v) for v in pred),
        int(bool(rec.estop)), int(bool(rec.link_ok)), flags_text(getattr(rec, "flags", None)),
        blob, *measured_tip_fields(getattr(rec, "measured_tip_m", None),
                                   getattr(rec, "flags", None)),
    )


def _utc_now() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())


class Recorder:
    """Append a new session to ``path`` and record every step given to :meth:`record`.

    Parameters
    ----------
    path:
        The SQLite file; created (0600) if missing, a new session appended if it is
        a softcath recording already; anything else is refused.
    backend, rate_hz, design, note:
        What the session was run with (stored in ``sessions``).
    commit_interval_s:
        Longest time a step waits before it is committed (s); bounds what a
        crash can lose. Must lie in (0, 1].
    max_pending:
        Most steps held in memory waiting for the disk; older ones are dropped
        (and counted) beyond it. Default: 60 s of steps at 200 Hz.
    backbone:
        Store each step's backbone polyline (about 200 bytes a step for 15
        segments); the replay page needs it to draw the 3-D view.
    checkpoint_interval_s:
        How often the log is copied into the ``.db`` file (s), in [commit_interval_s, 60].
    """

    #: Longest pause between two attempts at a failing write (s).
    MAX_RETRY_PAUSE_S = 2.0

    def __init__(self, path: str | Path, *, backend: str = "sim", rate_hz: float | None = None,
                 design=None, note: str = "", commit_interval_s: float = 0.25,
                 max_pending: int = 12_000, backbone: bool = True,
                 checkpoint_interval_s: float = 2.0) -> None:
        if not (isinstance(commit_interval_s, (int, float)) and 0 < commit_interval_s <= 1.0):
            raise InputError(f"commit_interval_s = {commit_interval_s} s is out of range; "
                             "allowed (0, 1] s")
        if not (isinstance(max_pending, int) and max_pending >= 1):
            raise InputError(f"max_pending = {max_pending!r} must be a whole number >= 1")
        if not (isinstance(checkpoint_interval_s, (int, float))
                and commit_interval_s <= checkpoint_interval_s <= 60.0):
            raise InputError(f"checkpoint_interval_s = {checkpoint_interval_s} s is out of range; "
                             f"allowed [{commit_interval_s:g}, 60] s")
        self.path = Path(path)
        self.commit_interval_s = float(commit_interval_s)
        self.checkpoint_interval_s = float(checkpoint_interval_s)
        self.max_pending = max_pending
        self._backbone = backbone
        self._conn = open_for_writing(self.path)
        design_json = None
        if design is not None:
            from ..design import design_to_dict

            design_json = json.dumps(design_to_dict(design))
        try:
            with self._conn:
                cur = self._conn.execute(
                    "INSERT INTO sessions (started_utc, backend, rate_hz, design_json, note) "
                    "VALUES (?, ?, ?, ?, ?)", (_utc_now(), backend, rate_hz, design_json, note))
        except sqlite3.Error as exc:
            self._conn.close()
            raise InputError(f"cannot start a session in {str(self.path)!r}: {exc}") from None
        self.session_id: int = int(cur.lastrowid)
        # Steps not yet converted, then rows converted but not yet committed (kept in
        # order across failed attempts); both count against max_pending.
        self._steps: collections.deque = collections.deque()
        self._rows: collections.deque = collections.deque()
        self._events: collections.deque = collections.deque()
        self._lock = threading.Lock()
        self._committed = threading.Condition(self._lock)
        self._seq = 0
        self._last_time_s = 0.0
        self._written = 0
        self._dropped = 0
        self._bad = 0
        self._commits = 0
        self._checkpoints = 0
        self._failures = 0
        self._retrying = False
        self._error: str | None = None
        self._last_checkpoint = time.monotonic()
        self._closed = False
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="softcath-recorder", daemon=True)
        self._thread.start()

    # ------------------------------------------------------------------ feeding
    def record(self, rec: Any) -> None:
        """Queue one step record (cheap; safe to call from the loop's thread)."""
        with self._lock:
            seq = self._seq
            self._seq += 1
            if self._closed:
                self._dropped += 1  # after close: counted, never silently ignored
                return
            self._last_time_s = float(rec.time_s)
            self._steps.append((seq, rec))
            while len(self._steps) + len(self._rows) > self.max_pending:
                if self._rows:
                    self._rows.popleft()
                else:
                    self._steps.popleft()
                self._dropped += 1

    def event(self, kind: str, detail: str = "", time_s: float | None = None) -> None:
        """Queue an event (E-stop, reset, vent on silence...) at ``time_s`` (loop time)."""
        with self._lock:
            if self._closed:
                return
            t = self._last_time_s if time_s is None else float(time_s)
            self._events.append((self.session_id, t, str(kind), str(detail)))

    # ------------------------------------------------------------------ writing
    def _run(self) -> None:
        pause = self.commit_interval_s
        while not self._stop.wait(pause):
            ok = self._drain()
            pause = self.commit_interval_s if ok else min(
                self.MAX_RETRY_PAUSE_S, max(pause * 2, self.commit_interval_s))
            if ok and time.monotonic() - self._last_checkpoint >= self.checkpoint_interval_s:
                self._checkpoint("PASSIVE")

    def _convert(self) -> None:
        """Turn queued steps into rows; a step that cannot be converted is dropped and counted."""
        with self._lock:
            steps = list(self._steps)
            self._steps.clear()
        rows = []
        bad = 0
        last_bad = None
        for seq, rec in steps:
            try:
                rows.append(step_row(self.session_id, seq, rec, backbone=self._backbone))
            except (ValueError, TypeError, AttributeError, IndexError) as exc:
                bad += 1
                last_bad = f"step {seq} could not be stored: {type(exc).__name__}: {exc}"
        with self._lock:
            self._rows.extend(rows)
            if bad:
                self._dropped += bad
                self._bad += bad
                self._error = last_bad

    def _drain(self) -> bool:
        """Commit what is queued; False when the write failed (it is kept for the next try)."""
        self._convert()
        with self._lock:
            rows = list(self._rows)
            events = list(self._events)
        if not rows and not events:
            with self._lock:
                self._committed.notify_all()
            return True
        try:
            with self._conn:  # one transaction per batch: all of it lands, or none
                self._conn.executemany(_INSERT_STEP, rows)
                self._conn.executemany(
                    "INSERT INTO events (session_id, time_s, kind, detail) VALUES (?, ?, ?, ?)",
                    events)
        except sqlite3.Error as exc:
            # Full disk, a lock held elsewhere, an I/O error: keep the rows, say so, retry.
            with self._lock:
                self._failures += 1
                self._retrying = True
                self._error = f"write failed, retrying: {type(exc).__name__}: {exc}"
                self._committed.notify_all()
            return False
        with self._lock:
            # The batch's rows leave the queue. An overflow while the write ran dropped (and
            # counted) the oldest queued rows, which this batch held and has now written:
            # those are written, not dropped.
            committed_seqs = {r[1] for r in rows}
            before = len(self._rows)
            self._rows = collections.deque(r for r in self._rows if r[1] not in committed_seqs)
            self._dropped -= len(rows) - (before - len(self._rows))
            for _ in range(len(events)):
                if self._events:
                    self._events.popleft()
            self._written += len(rows)
            self._commits += 1
            if self._retrying:
                self._retrying = False
                self._error = None
            self._committed.notify_all()
        return True

    def _checkpoint(self, mode: str) -> None:
        try:
            self._conn.execute(f"PRAGMA wal_checkpoint({mode})").fetchone()
        except sqlite3.Error:
            return  # a reader or a busy disk: the next checkpoint catches up
        self._checkpoints += 1
        self._last_checkpoint = time.monotonic()

    def flush(self, timeout: float = 5.0) -> bool:
        """Wait until every step queued so far is committed; False on timeout or failure."""
        deadline = time.monotonic() + timeout
        with self._lock:
            target = self._seq
            while self._written + self._dropped < target:
                left = deadline - time.monotonic()
                if left <= 0 or not self._thread.is_alive():
                    return False
                self._committed.wait(min(left, self.commit_interval_s))
            return not self._retrying

    def close(self, timeout: float = 10.0) -> None:
        """Commit what is queued (retrying up to ``timeout`` s), checkpoint, close the file.

        Whatever still cannot be written after ``timeout`` is counted in
        :attr:`rows_dropped`, and :attr:`error` says why.
        """
        with self._lock:
            if self._closed:
                return
            self._closed = True
        self._stop.set()
        self._thread.join(timeout=30.0)
        deadline = time.monotonic() + timeout
        pause = 0.05
        while not self._drain() and time.monotonic() < deadline:
            time.sleep(pause)
            pause = min(pause * 2, self.MAX_RETRY_PAUSE_S)
        with self._lock:
            lost = len(self._rows) + len(self._steps)
            if lost:
                self._dropped += lost
                self._rows.clear()
                self._steps.clear()
                self._error = (f"{lost} step(s) could not be written before closing: "
                               f"{self._error or 'unknown error'}")
            self._committed.notify_all()
        self._checkpoint("TRUNCATE")
        try:
            self._conn.close()
        except sqlite3.Error:
            pass

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ------------------------------------------------------------------ status
    @property
    def rows_written(self) -> int:
        """Steps committed to the file so far."""
        return self._written

    @property
    def rows_dropped(self) -> int:
        """Steps lost: the queue overflowed, a step could not be stored, or close gave up."""
        return self._dropped

    @property
    def commits(self) -> int:
        """Transactions committed so far."""
        return self._commits

    @property
    def error(self) -> str | None:
        """Why the last write failed (while :attr:`state` is ``"retrying"``) or steps were lost."""
        return self._error

    @property
    def state(self) -> str:
        """``"ok"``, ``"retrying"`` (writes failing, rows kept), ``"lossy"`` (steps were
        dropped; writing works again) or ``"closed"``."""
        if self._closed:
            return "closed"
        if self._retrying:
            return "retrying"
        return "lossy" if self._dropped else "ok"

    def stats(self) -> dict[str, Any]:
        """Counters for the app's status line, ``/api/stats`` and the exit summary."""
        with self._lock:
            pending = len(self._steps) + len(self._rows)
            return {"path": str(self.path), "session_id": self.session_id,
                    "state": self.state, "rows_recorded": self._seq,
                    "rows_written": self._written, "rows_pending": pending,
                    "rows_dropped": self._dropped, "rows_unstorable": self._bad,
                    "commits": self._commits, "failed_writes": self._failures,
                    "checkpoints": self._checkpoints,
                    "commit_interval_s": self.commit_interval_s, "error": self._error}
