"""Write a recording out as CSV, in the file units (mm, kPa), one row per step.

The CSV has the ``steps`` columns of :mod:`softcath.store.schema` with their
units in the names, plus ``session_id`` (the measured tip of schema version 2,
``measured_tip_x_mm, measured_tip_y_mm, camera_tracking``, empty for an older
recording); with ``backbone=True`` the backbone
polyline follows as ``bb0_x_mm, bb0_y_mm, bb0_z_mm, bb1_x_mm, ...``. Rows are
streamed from SQLite, so a recording of hours does not have to fit in memory.

The CSV is created private (0600). It is never written over its recording (or
its ``-wal``/``-shm``) nor over any SQLite file. A recording whose write-ahead
log is damaged, or whose pages cannot all be read, is refused unless
``salvage=True``: then every readable row is written, and
:attr:`ExportResult.rows_unreadable` and :attr:`ExportResult.damage` say what
was not.
"""

from __future__ import annotations

import csv
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError, check_writable_path
from ..fileio import PRIVATE, refuse_same_file
from .reader import Recording
from .schema import STEP_COLUMNS

__all__ = ["ExportResult", "export_csv"]


@dataclass(frozen=True)
class ExportResult:
    """What :func:`export_csv` wrote."""

    path: Path
    rows: int
    sessions: tuple[int, ...]
    columns: tuple[str, ...]
    rows_unreadable: int = 0  # rows that salvage could not read (damaged pages)
    damage: str | None = None  # what is wrong with the recording, when salvaged


def _fmt(v) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return repr(v)
    return str(v)


def export_csv(recording: str | Path, out: str | Path, *, session_id: int | None = None,
               backbone: bool = False, salvage: bool = False) -> ExportResult:
    """Export the steps of one session (or, with ``session_id=None``, of all) to ``out``.

    The CSV is written to a private temporary file beside ``out`` and renamed
    over it only when complete: a failed export leaves no half file and keeps
    an older CSV of that name.
    """
    out_path = check_writable_path(out, "CSV file")
    refuse_same_file(out_path, [recording], "CSV file")
    with Recording(recording) as rec:
        if rec.damage is not None and not salvage:
            raise InputError(f"recording {str(recording)!r} is damaged: {rec.damage}; "
                             "export --salvage writes the rows that can be read")
        ids = tuple(rec.session_ids())
        if session_id is not None:
            if session_id not in ids:
                rec.session(session_id)  # raises, naming the sessions there are
            ids = (session_id,)
        cols = [c for c, _, _ in STEP_COLUMNS if c != "backbone_mm"]
        # An older file lacks the newer columns: they are exported empty.
        select = ["session_id", *rec.select_columns(columns=cols)] + (
            ["backbone_mm"] if backbone else [])
        nodes = 0
        if backbone:
            placeholders = ", ".join("?" * len(ids)) or "NULL"
            first = rec.query(
                f"SELECT backbone_mm FROM steps WHERE session_id IN ({placeholders})"
                " AND backbone_mm IS NOT NULL LIMIT 1", ids)
            nodes = len(first[0][0]) // 12 if first and isinstance(first[0][0], bytes) else 0
        header = ["session_id", *cols]
        header += [f"bb{k}_{ax}_mm" for k in range(nodes) for ax in "xyz"]
        rows = 0
        unreadable = 0
        fd, tmp_name = tempfile.mkstemp(prefix=f".{out_path.name}.", suffix=".part",
                                        dir=out_path.parent if str(out_path.parent) else ".")
        try:
            with os.fdopen(fd, "w", newline="", encoding="utf-8") as fh:
                writer = csv.writer(fh)
                writer.writerow(header)
                for sid in ids:
                    batches = (_salvaged(rec, sid, select) if salvage
                               else _streamed(rec, sid, select))
                    for batch, lost in _with_salvage_hint(batches):
                        unreadable += lost
                        for row in batch:
                            writer.writerow(_csv_fields(row, len(cols), backbone, nodes))
                        rows += len(batch)
            os.chmod(tmp_name, PRIVATE)
            os.replace(tmp_name, out_path)
        except OSError as exc:
            raise InputError(f"cannot write {str(out_path)!r}: {exc.strerror}") from None
        finally:
            if os.path.exists(tmp_name):
                os.unlink(tmp_name)
        damage = rec.damage
    if unreadable and damage is None:
        damage = f"{unreadable} step(s) are on pages SQLite cannot read"
    return ExportResult(out_path, rows, ids, tuple(header), unreadable,
                        damage if salvage else None)


def _csv_fields(row: tuple, ncols: int, backbone: bool, nodes: int) -> list[str]:
    fields = [_fmt(v) for v in row[: ncols + 1]]
    if backbone:
        blob = row[-1]
        if not isinstance(blob, bytes) or len(blob) != 12 * nodes:
            fields += [""] * (3 * nodes)
        else:
            fields += [f"{v:.4f}" for v in np.frombuffer(blob, "<f4")]
    return fields


_CHUNK = 2000


def _with_salvage_hint(batches):
    """Pass ``batches`` on; a damaged page met on the way says how to get the rest."""
    try:
        yield from batches
    except InputError as exc:
        raise InputError(f"{exc}; export --salvage writes the rows that can be read") from None


def _streamed(rec: Recording, sid: int, select: list[str]):
    """The steps of session ``sid`` in chunks of rows; a damaged page raises InputError."""
    start = 0
    while True:
        batch = rec.query(f"SELECT {', '.join(select)} FROM steps WHERE session_id = ?"
                          " AND seq >= ? ORDER BY seq LIMIT ?", (sid, start, _CHUNK))
        if not batch:
            return
        yield batch, 0
        start = int(batch[-1][1]) + 1


def _salvaged(rec: Recording, sid: int, select: list[str]):
    """Like :func:`_streamed`, but a range SQLite cannot read is split until what can be
    read is read; yields ``(rows, seq numbers that could not be read)``."""
    # The first and the last step by walking the key's edges (MIN/MAX with a WHERE may
    # read the whole table, and so fail on any damaged page).
    edge = "SELECT seq FROM steps WHERE session_id = ? ORDER BY seq {} LIMIT 1"
    try:
        first = rec.query(edge.format("ASC"), (sid,))
        last = rec.query(edge.format("DESC"), (sid,))
    except InputError:
        return  # not even the range can be read: nothing of this session is recoverable
    if not first or not last:
        return
    lo, hi = first[0][0], last[0][0]
    sql = (f"SELECT {', '.join(select)} FROM steps WHERE session_id = ? AND seq >= ?"
           " AND seq < ? ORDER BY seq")
    todo = [(int(lo), int(hi) + 1)]
    while todo:
        a, b = todo.pop(0)
        try:
            rows = rec.query(sql, (sid, a, b))
        except InputError:
            if b - a == 1:
                yield [], 1
            else:
                mid = (a + b) // 2
                todo[:0] = [(a, mid), (mid, b)]
            continue
        yield rows, 0
