"""Open a recording file: for writing (the recorder) or strictly for reading.

Writing creates the file private (0600, :mod:`softcath.fileio`), in WAL mode,
and refuses a path that is empty, a folder, not an SQLite file, or an SQLite
database that is not a softcath recording (softcath never adds its tables to
somebody else's database). A recording of an older schema version gets the
columns added since (:data:`softcath.store.schema.ADDED_COLUMNS`) in one
transaction before a session is appended: every older row stays as it was,
with NULL in the new columns.

Reading never writes: not the WAL mode, not a checkpoint, not a ``-shm`` file
beside a recording on a read-only mount or of another user. A file with no
``-wal`` and no ``-shm`` beside it has no writer and is opened ``immutable``;
otherwise ``mode=ro`` (and ``query_only``). Where SQLite cannot open a WAL file
read-only in place (its folder is read-only and no ``-shm`` exists), the file and
its log are copied into a private temporary folder and read there, so that no
committed step is lost. A damaged log (:mod:`softcath.store.wal`) is reported
on :attr:`ReadConnection.damage`. A file of an older schema version is read as
it is, never migrated (:attr:`ReadConnection.version` says which it is).
"""

from __future__ import annotations

import os
import shutil
import sqlite3
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from urllib.parse import quote

from ..errors import InputError
from ..fileio import PRIVATE, create_private, is_sqlite_file
from .schema import ADDED_COLUMNS, CREATE_SQL, PRAGMAS, SCHEMA_VERSION, STEP_COLUMNS
from .wal import check_wal

__all__ = ["open_for_writing", "open_for_reading", "ReadConnection", "BUSY_TIMEOUT_S"]

#: How long one statement waits on another connection's lock before it fails (s); the
#: recorder retries a failed batch itself, so its writer thread never sleeps long inside
#: SQLite.
BUSY_TIMEOUT_S = 0.5

_TABLES = ("meta", "sessions", "steps", "events")


def _check_path(path) -> Path:
    if path is None or not str(path).strip():
        raise InputError("a recording needs a file name, got ''")
    p = Path(path)
    if p.is_dir():
        raise InputError(f"recording {str(p)!r} is a folder; give a file name such as "
                         f"{str(p / 'session.db')!r}")
    return p


def _softcath_version(conn: sqlite3.Connection, p: Path) -> int:
    """The file's schema version; InputError when it is not a softcath recording."""
    try:
        tables = {r[0] for r in conn.execute(
            "SELECT name FROM sqlite_master WHERE type = 'table'")}
        if "meta" not in tables:
            raise InputError(f"{str(p)!r} is an SQLite database but not a softcath recording "
                             "(it has no meta table)")
        row = conn.execute("SELECT value FROM meta WHERE key = 'schema_version'").fetchone()
    except sqlite3.DatabaseError as exc:
        raise InputError(f"{str(p)!r} is not a readable softcath recording: {exc}") from None
    if row is None:
        raise InputError(f"{str(p)!r} is an SQLite database but not a softcath recording "
                         "(no schema_version)")
    try:
        version = int(row[0])
    except (TypeError, ValueError):
        raise InputError(f"recording {str(p)!r} has a bad schema version {row[0]!r}; "
                         "expected a whole number") from None
    if not 1 <= version <= SCHEMA_VERSION:
        raise InputError(f"recording {str(p)!r} has schema version {version}; this softcath "
                         f"reads 1 to {SCHEMA_VERSION}")
    missing = set(_TABLES) - tables
    if missing:
        raise InputError(f"{str(p)!r} is not a complete softcath recording "
                         f"(missing tables: {', '.join(sorted(missing))})")
    return version


def open_for_writing(path) -> sqlite3.Connection:
    """Open (creating it private if missing) a recording to append a session to."""
    p = _check_path(path)
    if str(p.parent) and not p.parent.is_dir():
        raise InputError(f"cannot create recording {str(p)!r}: folder {str(p.parent)!r} "
                         "does not exist")
    fresh = not p.exists() or p.stat().st_size == 0
    if not fresh and not is_sqlite_file(p):
        raise InputError(f"{str(p)!r} exists and is not an SQLite file; refusing to write a "
                         "recording into it (give another file name)")
    if not fresh:
        # Look before touching: never add softcath's tables to somebody else's database.
        with open_for_reading(p) as probe:
            del probe
    create_private(p, PRIVATE)
    try:
        conn = sqlite3.connect(str(p), check_same_thread=False, timeout=BUSY_TIMEOUT_S)
        for pragma in PRAGMAS:
            conn.execute(pragma)
        with conn:
            for sql in CREATE_SQL:
                conn.execute(sql)
            from .. import __version__

            conn.executemany("INSERT OR IGNORE INTO meta VALUES (?, ?)", [
                ("schema_version", str(SCHEMA_VERSION)),
                ("created_utc", time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())),
                ("softcath_version", __version__)])
    except sqlite3.Error as exc:
        raise InputError(f"cannot write recording {str(p)!r}: {exc}") from None
    try:
        version = _softcath_version(conn, p)
        if version < SCHEMA_VERSION:
            _migrate(conn, version, p)
    except InputError:
        conn.close()
        raise
    return conn


def _migrate(conn: sqlite3.Connection, version: int, p: Path) -> None:
    """Add the ``steps`` columns of every version after ``version``, all or nothing."""
    kinds = {name: kind for name, kind, _ in STEP_COLUMNS}
    try:
        conn.execute("BEGIN IMMEDIATE")
        try:
            for v in range(version + 1, SCHEMA_VERSION + 1):
                for name in ADDED_COLUMNS.get(v, ()):
                    conn.execute(f"ALTER TABLE steps ADD COLUMN {name} {kinds[name]}")
            conn.execute("UPDATE meta SET value = ? WHERE key = 'schema_version'",
                         (str(SCHEMA_VERSION),))
            conn.execute("INSERT OR REPLACE INTO meta VALUES ('migrated_from_version', ?)",
                         (str(version),))
        except BaseException:
            conn.rollback()
            raise
        conn.commit()
    except sqlite3.Error as exc:
        raise InputError(f"cannot bring recording {str(p)!r} from schema version {version} to "
                         f"{SCHEMA_VERSION}: {exc}; nothing was changed") from None


@dataclass
class ReadConnection:
    """A read-only connection to a recording, and what opening it found."""

    conn: sqlite3.Connection
    path: Path
    version: int
    damage: str | None = None  # why some written data cannot be read, or None
    copied_to: Path | None = None  # the private copy read instead (read-only folder)
    _tmp: tempfile.TemporaryDirectory | None = field(default=None, repr=False)

    def close(self) -> None:
        try:
            self.conn.close()
        finally:
            if self._tmp is not None:
                self._tmp.cleanup()
                self._tmp = None

    def __enter__(self) -> ReadConnection:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _connect_ro(p: Path, immutable: bool) -> sqlite3.Connection:
    flag = "immutable=1" if immutable else "mode=ro"
    uri = f"file:{quote(str(p.resolve()))}?{flag}"
    conn = sqlite3.connect(uri, uri=True, check_same_thread=False, timeout=BUSY_TIMEOUT_S)
    conn.execute("PRAGMA query_only=1")
    conn.execute("SELECT COUNT(*) FROM sqlite_master").fetchone()  # opens the file for real
    return conn


def open_for_reading(path) -> ReadConnection:
    """Open a recording read-only (see the module's docstring)."""
    p = _check_path(path)
    if not p.is_file():
        raise InputError(f"recording {str(p)!r} does not exist")
    if not os.access(p, os.R_OK):
        raise InputError(f"cannot read recording {str(p)!r}: permission denied")
    if not is_sqlite_file(p):
        raise InputError(f"{str(p)!r} is not a softcath recording (not an SQLite file)")
    wal = Path(str(p) + "-wal")
    shm = Path(str(p) + "-shm")
    report = check_wal(p)
    damage = None
    if report is not None and report.damaged:
        damage = report.describe()
    tmp = None
    copied = None
    try:
        if not wal.exists() and not shm.exists():
            conn = _connect_ro(p, immutable=True)
        else:
            try:
                conn = _connect_ro(p, immutable=False)
            except sqlite3.OperationalError:
                # A WAL file that cannot be opened read-only in place: read a private copy.
                tmp = tempfile.TemporaryDirectory(prefix="softcath-read-")
                copied = Path(tmp.name) / p.name
                shutil.copyfile(p, copied)
                if wal.exists():
                    shutil.copyfile(wal, str(copied) + "-wal")
                conn = sqlite3.connect(str(copied), check_same_thread=False)
                conn.execute("PRAGMA query_only=1")
    except (sqlite3.DatabaseError, OSError) as exc:
        if tmp is not None:
            tmp.cleanup()
        raise InputError(f"cannot read recording {str(p)!r}: {exc}") from None
    try:
        version = _softcath_version(conn, p)
    except InputError:
        conn.close()
        if tmp is not None:
            tmp.cleanup()
        raise
    return ReadConnection(conn, p, version, damage, copied, tmp)
