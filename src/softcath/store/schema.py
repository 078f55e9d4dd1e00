"""The layout of a softcath recording: one SQLite file, in WAL mode.

A recording holds one or more *sessions* (one ``softcath teleop`` run each)
and, for every control-loop step of a session, one row of ``steps``. The
file speaks the paper's units and names them in every column (``tip_x_mm``,
``set_r_kpa``), so that a recording is readable with any SQLite tool; the
Python reader (:mod:`softcath.store.reader`) converts back to SI.

Tables
------
``meta``      key/value: ``schema_version``, ``created_utc``, ``softcath_version``.
``sessions``  one row per run: start time, back-end, loop rate, design (JSON in
              file units, :func:`softcath.design.design_to_dict`), note.
``steps``     one row per loop step (see :data:`STEP_COLUMNS`); the backbone
              polyline is a little-endian float32 blob of ``(n+1, 3)`` mm.
              From version 2 a step also holds the tip the camera *measured*
              (closed loop), beside the model's ``tip_*_mm``.
``events``    operator and safety events (E-stop, reset, vent on silence,
              clients connecting), with the loop time they happened at.

Versions
--------
1  the first layout.
2  adds ``measured_tip_x_mm``, ``measured_tip_y_mm`` and ``camera_tracking``
   (:data:`ADDED_COLUMNS`) at the end of ``steps``. A version-1 file reads
   as it is (read-only; its steps have no measured tip); appending a session
   to one adds the columns first (:func:`softcath.store.database.open_for_writing`),
   which keeps every row.
"""

from __future__ import annotations

__all__ = ["SCHEMA_VERSION", "STEP_COLUMNS", "ADDED_COLUMNS", "columns_of", "CREATE_SQL",
           "PRAGMAS"]

#: Bumped whenever a table changes; the reader refuses newer files.
SCHEMA_VERSION = 2

#: Columns of ``steps`` after ``session_id``, in insert order, with their meaning.
STEP_COLUMNS: tuple[tuple[str, str, str], ...] = (
    ("seq", "INTEGER", "step number within the session, from 0"),
    ("time_s", "REAL", "loop time of the step (s)"),
    ("stick_x", "INTEGER", "thumb-stick left-right, -512..512; NULL when driven by a target"),
    ("stick_y", "INTEGER", "thumb-stick bottom-top, -512..512; NULL when driven by a target"),
    ("target_x_mm", "REAL", "asked tip target in the front view, x (mm)"),
    ("target_y_mm", "REAL", "asked tip target, y (mm)"),
    ("reached_x_mm", "REAL", "target after clamping to the workspace hexagon, x (mm)"),
    ("reached_y_mm", "REAL", "target after clamping, y (mm)"),
    ("clamped", "INTEGER", "1 when the target lay outside the workspace (paper, Fig. 25)"),
    ("sector", "INTEGER", "muscle pair used: 0 R-G (sector S_1), 1 G-B, 2 B-R; NULL if none"),
    ("set_r_kpa", "REAL", "pressure set-point sent to muscle R (kPa)"),
    ("set_g_kpa", "REAL", "set-point of muscle G (kPa)"),
    ("set_b_kpa", "REAL", "set-point of muscle B (kPa)"),
    ("meas_r_kpa", "REAL", "pressure measured in muscle R (kPa)"),
    ("meas_g_kpa", "REAL", "measured pressure of muscle G (kPa)"),
    ("meas_b_kpa", "REAL", "measured pressure of muscle B (kPa)"),
    ("tip_x_mm", "REAL", "tip by forward kinematics at the measured pressures, x (mm)"),
    ("tip_y_mm", "REAL", "tip at the measured pressures, y (mm)"),
    ("tip_z_mm", "REAL", "tip at the measured pressures, z (mm)"),
    ("pred_x_mm", "REAL", "tip predicted at the set-points (where the tip is going), x (mm)"),
    ("pred_y_mm", "REAL", "tip predicted at the set-points, y (mm)"),
    ("pred_z_mm", "REAL", "tip predicted at the set-points, z (mm)"),
    ("estop", "INTEGER", "1 while the E-stop is engaged"),
    ("link_ok", "INTEGER", "1 while the back-end link is up"),
    ("flags", "TEXT", "comma-separated condition flags of the step"),
    ("backbone_mm", "BLOB", "backbone polyline, float32 (n+1, 3) in mm, or NULL"),
    # version 2
    ("measured_tip_x_mm", "REAL", "tip measured by the camera, front view, x (mm); NULL when "
                                  "not measured (open loop, tracking lost)"),
    ("measured_tip_y_mm", "REAL", "tip measured by the camera, front view, y (mm); NULL when "
                                  "not measured"),
    ("camera_tracking", "INTEGER", "1 when the camera measured the tip, 0 when the closed loop "
                                   "lost the tip mark (flag tracking_lost), NULL otherwise "
                                   "(open loop)"),
)

#: The ``steps`` columns each schema version added (appended in this order).
ADDED_COLUMNS: dict[int, tuple[str, ...]] = {
    2: ("measured_tip_x_mm", "measured_tip_y_mm", "camera_tracking"),
}


def columns_of(version: int) -> tuple[str, ...]:
    """The ``steps`` columns (after ``session_id``) a file of schema ``version`` has."""
    later = {c for v, cols in ADDED_COLUMNS.items() if v > version for c in cols}
    return tuple(c for c, _, _ in STEP_COLUMNS if c not in later)

PRAGMAS = (
    # WAL lets the replay reader and the recorder work on one file at once, and a
    # commit in WAL mode survives a killed process (not a power cut) even with
    # synchronous=NORMAL, which keeps each commit off the disk's fsync path.
    "PRAGMA journal_mode=WAL",
    "PRAGMA synchronous=NORMAL",
    "PRAGMA foreign_keys=ON",
)

CREATE_SQL = (
    "CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL)",
    "CREATE TABLE IF NOT EXISTS sessions ("
    " id INTEGER PRIMARY KEY,"
    " started_utc TEXT NOT NULL,"
    " backend TEXT NOT NULL,"
    " rate_hz REAL,"
    " design_json TEXT,"
    " note TEXT NOT NULL DEFAULT '')",
    "CREATE TABLE IF NOT EXISTS steps ("
    " session_id INTEGER NOT NULL REFERENCES sessions(id),"
    + ",".join(f" {name} {kind}" for name, kind, _ in STEP_COLUMNS)
    + ", PRIMARY KEY (session_id, seq)) WITHOUT ROWID",
    "CREATE TABLE IF NOT EXISTS events ("
    " id INTEGER PRIMARY KEY,"
    " session_id INTEGER NOT NULL REFERENCES sessions(id),"
    " time_s REAL NOT NULL,"
    " kind TEXT NOT NULL,"
    " detail TEXT NOT NULL DEFAULT '')",
)
