"""Read a recording back: sessions, steps as numpy arrays (SI), events.

The reader converts the file's units (mm, kPa; :mod:`softcath.store.schema`)
back to SI, so that a replayed step looks to the rest of softcath like the
control loop's own ``StepRecord``: :meth:`StepTable.frame` returns a
:class:`StepFrame` with the same fields.

A reader never writes to the file (:func:`softcath.store.database.open_for_reading`):
recordings on a read-only mount or of another user read as well as one's own. A
damaged file raises :class:`~softcath.errors.InputError` naming the file and what
is wrong (never a bare ``sqlite3`` error); :attr:`Recording.damage` says when
part of what was written cannot be read (a damaged write-ahead log).

A file of an older schema version (:mod:`softcath.store.schema`) reads as it
is: the columns it does not have read as NULL (a version-1 file's steps have
no measured tip).
"""

from __future__ import annotations

import json
import sqlite3
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError
from ..units import KPA, MM
from .database import open_for_reading
from .schema import STEP_COLUMNS, columns_of

__all__ = ["Recording", "SessionInfo", "StepTable", "StepFrame", "EventRow"]

_COLS = [c for c, _, _ in STEP_COLUMNS]


@dataclass(frozen=True)
class SessionInfo:
    """One recorded run."""

    id: int
    started_utc: str
    backend: str
    rate_hz: float | None
    design: Any  # EndEffectorDesign or None when the run did not store it
    note: str
    steps: int
    first_time_s: float | None
    last_time_s: float | None

    @property
    def duration_s(self) -> float:
        """Time between the first and last recorded step (s)."""
        if self.first_time_s is None or self.last_time_s is None:
            return 0.0
        return self.last_time_s - self.first_time_s


@dataclass(frozen=True)
class StepFrame:
    """One recorded step in SI, with the fields of ``softcath.control.StepRecord``."""

    seq: int
    time_s: float
    stick: tuple[int, int] | None
    target_m: np.ndarray
    reached_m: np.ndarray
    clamped: bool
    sector: int | None
    setpoints_pa: np.ndarray
    measured_pa: np.ndarray
    tip_m: np.ndarray
    predicted_tip_m: np.ndarray
    backbone_m: np.ndarray | None
    estop: bool
    link_ok: bool
    flags: tuple[str, ...]
    #: (2,) front-view tip the camera measured, m; NaN when not measured (as
    #: ``StepRecord.measured_tip_m``); None for a file without the column (version 1)
    measured_tip_m: np.ndarray | None = None


@dataclass(frozen=True)
class StepTable:
    """Steps of one session as arrays (SI). Row ``k`` of every array is step ``seq[k]``."""

    session_id: int
    seq: np.ndarray  # (N,) int
    time_s: np.ndarray  # (N,)
    stick: np.ndarray  # (N, 2) float stick units, NaN where driven by a target
    target_m: np.ndarray  # (N, 2)
    reached_m: np.ndarray  # (N, 2)
    clamped: np.ndarray  # (N,) bool
    sector: np.ndarray  # (N,) int, -1 where none
    setpoints_pa: np.ndarray  # (N, 3)
    measured_pa: np.ndarray  # (N, 3)
    tip_m: np.ndarray  # (N, 3)
    predicted_tip_m: np.ndarray  # (N, 3), NaN where not recorded
    estop: np.ndarray  # (N,) bool
    link_ok: np.ndarray  # (N,) bool
    flags: tuple[str, ...]  # (N,) comma-separated text
    backbone_m: list[np.ndarray | None]  # N polylines (n+1, 3), None where not stored
    measured_tip_m: np.ndarray  # (N, 2) tip the camera measured (front view), NaN where not
    camera_tracking: np.ndarray  # (N,) int: 1 measured, 0 tracking lost, -1 neither (open loop)

    #: the file has the measured-tip columns (schema version 2 or later)
    measured: bool = True

    def __len__(self) -> int:
        return int(self.seq.shape[0])

    def frame(self, k: int) -> StepFrame:
        """Row ``k`` as a step record."""
        sector = int(self.sector[k])
        flags = tuple(f for f in self.flags[k].split(",") if f)
        sx, sy = self.stick[k]
        stick = None if np.isnan(sx) or np.isnan(sy) else (int(sx), int(sy))
        return StepFrame(
            seq=int(self.seq[k]), time_s=float(self.time_s[k]), stick=stick,
            target_m=self.target_m[k].copy(), reached_m=self.reached_m[k].copy(),
            clamped=bool(self.clamped[k]), sector=None if sector < 0 else sector,
            setpoints_pa=self.setpoints_pa[k].copy(), measured_pa=self.measured_pa[k].copy(),
            tip_m=self.tip_m[k].copy(), predicted_tip_m=self.predicted_tip_m[k].copy(),
            backbone_m=self.backbone_m[k],
            estop=bool(self.estop[k]), link_ok=bool(self.link_ok[k]), flags=flags,
            measured_tip_m=self.measured_tip_m[k].copy() if self.measured else None)

    def index_at(self, time_s: float) -> int:
        """Index of the last step at or before ``time_s`` (0 before the first)."""
        k = int(np.searchsorted(self.time_s, time_s, side="right")) - 1
        return max(0, min(k, len(self) - 1))


@dataclass(frozen=True)
class EventRow:
    """An operator or safety event."""

    session_id: int
    time_s: float
    kind: str
    detail: str


def _floats(rows: list[tuple], idx: int) -> np.ndarray:
    return np.array([np.nan if r[idx] is None else r[idx] for r in rows], dtype=float)


def _decode_backbone(blob: bytes | None) -> np.ndarray | None:
    if blob is None:
        return None
    arr = np.frombuffer(blob, dtype="<f4")
    if arr.size % 3:
        return None
    return arr.reshape(-1, 3).astype(float) * MM


class Recording:
    """A recording file opened for reading (the recorder may still be writing it)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._rc = open_for_reading(self.path)
        self._conn: sqlite3.Connection = self._rc.conn
        #: The file's schema version (:data:`softcath.store.schema.SCHEMA_VERSION` or older).
        self.version: int = self._rc.version
        self._have = set(columns_of(self.version))
        #: Why some written steps cannot be read (a damaged write-ahead log), or None.
        self.damage: str | None = self._rc.damage

    def close(self) -> None:
        self._rc.close()

    def execute(self, sql: str, params=()) -> sqlite3.Cursor:
        """Run a raw, read-only query on the file (tables: :mod:`softcath.store.schema`)."""
        try:
            return self._conn.execute(sql, params)
        except sqlite3.DatabaseError as exc:
            raise self._damaged(exc) from None

    def _damaged(self, exc: BaseException) -> InputError:
        return InputError(f"recording {str(self.path)!r} is damaged: {exc}")

    def query(self, sql: str, params=()) -> list[tuple]:
        """Every row of a read-only query; a damaged file raises :class:`InputError`."""
        try:
            return self._conn.execute(sql, params).fetchall()
        except sqlite3.DatabaseError as exc:
            raise self._damaged(exc) from None

    def _one(self, sql: str, params=()) -> tuple | None:
        try:
            return self._conn.execute(sql, params).fetchone()
        except sqlite3.DatabaseError as exc:
            raise self._damaged(exc) from None

    def __enter__(self) -> Recording:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ------------------------------------------------------------------ sessions
    def sessions(self) -> list[SessionInfo]:
        """Every session in the file, oldest first, with its step count."""
        rows = self.query(
            "SELECT s.id, s.started_utc, s.backend, s.rate_hz, s.design_json, s.note,"
            " COUNT(t.seq), MIN(t.time_s), MAX(t.time_s)"
            " FROM sessions s LEFT JOIN steps t ON t.session_id = s.id"
            " GROUP BY s.id ORDER BY s.id")
        out = []
        for sid, started, backend, rate, design_json, note, n, t0, t1 in rows:
            design = None
            if design_json:
                from ..design import design_from_dict

                try:
                    design = design_from_dict(json.loads(design_json))
                except (InputError, ValueError):
                    design = None  # a design this softcath cannot read; steps still replay
            try:
                out.append(SessionInfo(int(sid), str(started), str(backend),
                                       None if rate is None else float(rate), design,
                                       str(note or ""), int(n),
                                       None if t0 is None else float(t0),
                                       None if t1 is None else float(t1)))
            except (TypeError, ValueError) as exc:
                raise InputError(f"recording {str(self.path)!r} has a bad session row "
                                 f"(id {sid!r}): {exc}") from None
        return out

    def session_ids(self) -> list[int]:
        """The ids of the sessions in the file, oldest first, read without touching the steps
        (so that a damaged steps table does not hide which sessions there are)."""
        try:
            return [int(r[0]) for r in self.query("SELECT id FROM sessions ORDER BY id")]
        except (TypeError, ValueError) as exc:
            raise InputError(f"recording {str(self.path)!r} has a bad session id: {exc}") from None

    def session(self, session_id: int | None = None) -> SessionInfo:
        """Session ``session_id``, or the latest one."""
        sessions = self.sessions()
        if not sessions:
            raise InputError(f"recording {str(self.path)!r} holds no session")
        if session_id is None:
            return sessions[-1]
        for s in sessions:
            if s.id == session_id:
                return s
        raise InputError(f"recording {str(self.path)!r} has no session {session_id}; "
                         f"it has {', '.join(str(s.id) for s in sessions)}")

    def _resolve(self, session_id: int | None) -> int:
        """The id of session ``session_id`` (checked), or of the latest; cheap on big files."""
        if session_id is None:
            row = self._one("SELECT MAX(id) FROM sessions")
            if row[0] is None:
                raise InputError(f"recording {str(self.path)!r} holds no session")
            return int(row[0])
        if isinstance(session_id, bool) or not isinstance(session_id, (int, np.integer)):
            raise InputError(f"session must be a whole number, got {session_id!r}")
        row = self._one("SELECT id FROM sessions WHERE id = ?", (int(session_id),))
        if row is None:
            return self.session(int(session_id)).id  # raises, listing the sessions there are
        return int(row[0])

    def count(self, session_id: int | None = None) -> int:
        """Number of steps (of one session, or of all)."""
        if session_id is None:
            return int(self._one("SELECT COUNT(*) FROM steps")[0])
        return int(self._one("SELECT COUNT(*) FROM steps WHERE session_id = ?",
                                      (session_id,))[0])

    # ------------------------------------------------------------------ steps
    def steps(self, session_id: int | None = None, *, start: int = 0, stop: int | None = None,
              backbone: bool = True) -> StepTable:
        """Steps ``start <= seq < stop`` of a session (the latest by default) as arrays."""
        sid = self._resolve(session_id)
        select = ", ".join(self.select_columns(backbone))
        sql = f"SELECT {select} FROM steps WHERE session_id = ? AND seq >= ?"
        params: list[Any] = [sid, int(start)]
        if stop is not None:
            sql += " AND seq < ?"
            params.append(int(stop))
        rows = self.query(sql + " ORDER BY seq", params)
        return self._table(sid, rows, backbone)

    def select_columns(self, backbone: bool = True, columns=None) -> list[str]:
        """SELECT terms for ``columns`` (default: every step column of the current schema,
        in order) in this file: NULL for a column its version does not have, and for the
        backbone when ``backbone`` is False."""
        names = _COLS if columns is None else list(columns)
        return [c if c in self._have and (backbone or c != "backbone_mm") else f"NULL AS {c}"
                for c in names]

    def index(self, session_id: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """``(seq, time_s)`` of every step of a session: enough to seek in a replay."""
        sid = self._resolve(session_id)
        rows = self.query("SELECT seq, time_s FROM steps WHERE session_id = ?"
                                  " ORDER BY seq", (sid,))
        seq = np.array([r[0] for r in rows], dtype=int)
        t = np.array([r[1] for r in rows], dtype=float)
        return seq, t

    def frame(self, session_id: int, seq: int) -> StepFrame:
        """Step ``seq`` of session ``session_id`` as a step record (SI)."""
        table = self.steps(session_id, start=seq, stop=seq + 1)
        if len(table) == 0:
            raise InputError(f"session {session_id} of {str(self.path)!r} has no step {seq}")
        return table.frame(0)

    def iter_steps(self, session_id: int | None = None, *, chunk: int = 5000,
                   backbone: bool = True) -> Iterator[StepTable]:
        """The steps of a session in chunks, for files too big to load at once."""
        sid = self._resolve(session_id)
        start = 0
        while True:
            table = self.steps(sid, start=start, stop=start + chunk, backbone=backbone)
            if len(table) == 0:
                last = self._one("SELECT MAX(seq) FROM steps WHERE session_id = ?",
                                          (sid,))[0]
                if last is None or start > last:
                    return
            else:
                yield table
            start += chunk

    def _table(self, sid: int, rows: list[tuple], backbone: bool) -> StepTable:
        try:
            return _step_table(sid, rows, backbone, "camera_tracking" in self._have)
        except (TypeError, ValueError) as exc:
            raise InputError(f"recording {str(self.path)!r}, session {sid}: a step holds a bad "
                             f"value ({exc})") from None

    def events(self, session_id: int | None = None) -> list[EventRow]:
        """Events of a session (the latest by default), in time order."""
        sid = self._resolve(session_id)
        rows = self.query(
            "SELECT session_id, time_s, kind, detail FROM events WHERE session_id = ?"
            " ORDER BY time_s, id", (sid,))
        try:
            return [EventRow(int(a), float(b), str(c), str(d)) for a, b, c, d in rows]
        except (TypeError, ValueError) as exc:
            raise InputError(f"recording {str(self.path)!r}, session {sid}: an event holds a "
                             f"bad value ({exc})") from None


def _step_table(sid: int, rows: list[tuple], backbone: bool, measured: bool = True
                ) -> StepTable:
    """Rows of ``steps`` (file units) as a :class:`StepTable` (SI)."""
    ix = {c: i for i, c in enumerate(_COLS)}
    n = len(rows)

    def f(*names: str) -> np.ndarray:
        arr = np.column_stack([_floats(rows, ix[c]) for c in names]) if n else \
            np.zeros((0, len(names)))
        return arr

    mm, kpa = MM, KPA
    sector = np.array([-1 if r[ix["sector"]] is None else r[ix["sector"]] for r in rows],
                      dtype=int)
    return StepTable(
        session_id=sid,
        seq=np.array([r[ix["seq"]] for r in rows], dtype=int),
        time_s=_floats(rows, ix["time_s"]),
        stick=f("stick_x", "stick_y"),
        target_m=f("target_x_mm", "target_y_mm") * mm,
        reached_m=f("reached_x_mm", "reached_y_mm") * mm,
        clamped=np.array([bool(r[ix["clamped"]]) for r in rows], dtype=bool),
        sector=sector,
        setpoints_pa=f("set_r_kpa", "set_g_kpa", "set_b_kpa") * kpa,
        measured_pa=f("meas_r_kpa", "meas_g_kpa", "meas_b_kpa") * kpa,
        tip_m=f("tip_x_mm", "tip_y_mm", "tip_z_mm") * mm,
        predicted_tip_m=f("pred_x_mm", "pred_y_mm", "pred_z_mm") * mm,
        estop=np.array([bool(r[ix["estop"]]) for r in rows], dtype=bool),
        link_ok=np.array([bool(r[ix["link_ok"]]) for r in rows], dtype=bool),
        flags=tuple(str(r[ix["flags"]] or "") for r in rows),
        backbone_m=[_decode_backbone(r[ix["backbone_mm"]]) if backbone else None
                    for r in rows],
        measured_tip_m=f("measured_tip_x_mm", "measured_tip_y_mm") * mm,
        camera_tracking=np.array([-1 if r[ix["camera_tracking"]] is None
                                  else int(r[ix["camera_tracking"]]) for r in rows], dtype=int),
        measured=measured,
    )
