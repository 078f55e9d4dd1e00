"""A recording is never lost, silently truncated or overwritten.

Each test here broke a recording before :mod:`softcath.store` was hardened:
an export over its own recording, a full disk that stopped the recorder for
good, a reader that could not open a read-only file, a ``.db`` that held
nothing without its ``-wal``, a damaged log exported as 0 rows with exit 0,
corrupt files that ended in tracebacks, and ``--record`` onto an empty name or
somebody else's database.
"""

from __future__ import annotations

import os
import shutil
import signal
import sqlite3
import stat
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from softcath.cli import main
from softcath.errors import InputError
from softcath.store import Recorder, Recording, export_csv
from softcath.store.wal import check_wal

# A step record with the fields softcath.store.step_row reads (the control loop's
# StepRecord has the same names); plain floats, so a subprocess can build them fast.
FAKE_STEP = textwrap.dedent("""
    import types
    import numpy as np

    def fake_step(k, rate_hz=200.0):
        return types.SimpleNamespace(
            time_s=k / rate_hz, stick=(k % 512, -(k % 300)),
            target_m=np.array([0.001 * (k % 10), 0.0]), reached_m=np.array([0.001, 0.0]),
            clamped=False, sector=0, setpoints_pa=np.array([1e3 * (k % 800), 0.0, 0.0]),
            measured_pa=np.array([990.0 * (k % 800), 0.0, 0.0]),
            tip_m=np.array([0.002, 0.001, 0.044]), predicted_tip_m=None,
            backbone_m=np.zeros((16, 3)), estop=False, link_ok=True, flags=())
""")
exec(FAKE_STEP)  # defines fake_step here too  # noqa: S102


def record(path, n, **kw):
    with Recorder(path, **kw) as rec:
        for k in range(n):
            rec.record(fake_step(k))  # noqa: F821 - defined by FAKE_STEP
        assert rec.flush(timeout=120.0), rec.stats()  # generous: a busy machine is slow
    return rec.stats()


def run_child(script: str, *args: str, timeout: float = 60.0) -> subprocess.CompletedProcess:
    """Run ``script`` (after FAKE_STEP) in a fresh interpreter with ``args`` as sys.argv[1:]."""
    code = FAKE_STEP + textwrap.dedent(script)
    return subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True,
                          timeout=timeout)


def cli(capsys, *argv):
    """Run the softcath command in-process: (exit status, stdout, stderr)."""
    try:
        code = main(list(argv))
    except SystemExit as exc:
        code = exc.code
    out = capsys.readouterr()
    return code, out.out, out.err


# ---------------------------------------------------------------- export never overwrites
@pytest.mark.parametrize("target", ["self", "wal", "other-sqlite"])
def test_export_refuses_to_overwrite_a_recording(tmp_path, capsys, target):
    db = tmp_path / "r.db"
    record(db, 50)
    before = db.read_bytes()
    out = {"self": db, "wal": Path(str(db) + "-wal"), "other-sqlite": tmp_path / "o.db"}[target]
    if target == "other-sqlite":
        record(out, 5)
    other_before = out.read_bytes() if out.exists() else None
    code, _, err = cli(capsys, "export", str(db), "--csv", str(out))
    assert code == 2 and err.count("\n") == 1, err
    assert db.read_bytes() == before
    if other_before is not None:
        assert out.read_bytes() == other_before
    with Recording(db) as rec:
        assert rec.count() == 50


def test_export_is_private_and_atomic(tmp_path):
    db = tmp_path / "r.db"
    record(db, 30)
    out = tmp_path / "r.csv"
    old = os.umask(0o022)
    try:
        res = export_csv(db, out)
    finally:
        os.umask(old)
    assert res.rows == 30
    assert stat.S_IMODE(out.stat().st_mode) == 0o600
    assert [p.name for p in tmp_path.iterdir() if p.name.endswith(".part")] == []


def test_recording_is_private(tmp_path):
    db = tmp_path / "r.db"
    old = os.umask(0o022)
    try:
        record(db, 3)
    finally:
        os.umask(old)
    assert stat.S_IMODE(db.stat().st_mode) == 0o600


# ---------------------------------------------------------------- --record refusals
def test_record_refuses_an_empty_name(capsys):
    with pytest.raises(InputError, match="file name"):
        Recorder("")
    code, _, err = cli(capsys, "teleop", "--record", "", "--port", "0")
    assert code == 2 and "file name" in err and err.count("\n") == 1


def test_record_refuses_a_foreign_sqlite_file(tmp_path):
    other = tmp_path / "notes.db"
    conn = sqlite3.connect(other)
    conn.execute("CREATE TABLE notes (text)")
    conn.execute("INSERT INTO notes VALUES ('keep me')")
    conn.commit()
    conn.close()
    before = other.read_bytes()
    with pytest.raises(InputError, match="not a softcath recording"):
        Recorder(other)
    assert other.read_bytes() == before
    tables = {r[0] for r in sqlite3.connect(other).execute(
        "SELECT name FROM sqlite_master WHERE type = 'table'")}
    assert tables == {"notes"}


def test_record_refuses_a_file_that_is_not_sqlite(tmp_path):
    text = tmp_path / "notes.txt"
    text.write_text("field notes\n" * 100)
    with pytest.raises(InputError, match="not an SQLite file"):
        Recorder(text)
    assert text.read_text() == "field notes\n" * 100


# ---------------------------------------------------------------- a full disk
_FULL_DISK = """
    import resource, signal, sys, time
    from softcath.store import Recorder, Recording
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a write past the limit fails with EFBIG
    path, max_pending = sys.argv[1], int(sys.argv[2])
    rec = Recorder(path, commit_interval_s=0.05, max_pending=max_pending)
    for k in range(200):
        rec.record(fake_step(k))
        if k % 50 == 49:
            assert rec.flush(10), rec.stats()   # all 200 on disk before it fills
    soft, hard = resource.getrlimit(resource.RLIMIT_FSIZE)
    resource.setrlimit(resource.RLIMIT_FSIZE, (1, hard))      # the disk is full
    for k in range(200, 800):
        rec.record(fake_step(k))
    t0 = time.monotonic()
    while rec.state != "retrying" and time.monotonic() - t0 < 10:
        time.sleep(0.01)
    print("during", rec.state, rec.error, flush=True)
    time.sleep(0.5)
    resource.setrlimit(resource.RLIMIT_FSIZE, (soft, hard))   # space again
    ok = rec.flush(20)
    s = rec.stats()
    rec.close()
    with Recording(path) as r:
        seqs = r.steps(backbone=False).seq.tolist()
    print("after", ok, s["rows_written"], s["rows_dropped"], s["rows_pending"], s["state"],
          len(seqs), seqs[0], seqs[-1], flush=True)
"""


def test_full_disk_is_retried_and_nothing_is_lost(tmp_path):
    # Before: the first failed write stopped the recorder for good (1,208 of 3,045 steps).
    proc = run_child(_FULL_DISK, str(tmp_path / "r.db"), "12000")
    assert proc.returncode == 0, proc.stderr
    during, after = proc.stdout.splitlines()
    assert during.startswith("during retrying"), during
    assert "full" in during.lower() or "disk" in during.lower() or "large" in during.lower()
    _, ok, written, dropped, pending, state, n, first, last = after.split()
    assert ok == "True" and state == "ok"
    assert (int(written), int(dropped), int(pending), int(n)) == (800, 0, 0, 800)
    assert (int(first), int(last)) == (0, 799)


def test_full_disk_overflow_is_counted_exactly(tmp_path):
    # Before: rows_dropped said 50 when about 1,800 were lost.
    proc = run_child(_FULL_DISK, str(tmp_path / "r.db"), "100")
    assert proc.returncode == 0, proc.stderr
    _, ok, written, dropped, pending, state, n, first, last = proc.stdout.splitlines()[1].split()
    # 200 written before the disk filled; of the 600 that came while it was full, the
    # queue held the newest 100: 500 dropped, every one counted.
    assert (int(written), int(dropped), int(pending), int(n)) == (300, 500, 0, 300)
    assert state == "lossy" and (int(first), int(last)) == (0, 799)


def test_a_lock_held_elsewhere_is_waited_out(tmp_path):
    db = tmp_path / "r.db"
    rec = Recorder(db, commit_interval_s=0.05)
    try:
        other = sqlite3.connect(db, timeout=5)
        other.execute("BEGIN EXCLUSIVE")
        for k in range(100):
            rec.record(fake_step(k))  # noqa: F821
        deadline = time.monotonic() + 10
        while rec.state != "retrying" and time.monotonic() < deadline:
            time.sleep(0.01)
        assert rec.state == "retrying" and "locked" in rec.error
        other.rollback()
        other.close()
        assert rec.flush(10)
        assert rec.rows_written == 100 and rec.rows_dropped == 0 and rec.state == "ok"
    finally:
        rec.close()


def test_record_after_close_is_counted(tmp_path):
    rec = Recorder(tmp_path / "r.db")
    rec.close()
    rec.record(fake_step(0))  # noqa: F821
    assert rec.rows_dropped == 1 and rec.stats()["rows_recorded"] == 1


# ---------------------------------------------------------------- the .db alone holds the data
_KILLED = """
    import os, signal, sys, time
    from softcath.store import Recorder
    path, checkpoint = sys.argv[1], float(sys.argv[2])
    rec = Recorder(path, commit_interval_s=0.05, checkpoint_interval_s=checkpoint)
    for k in range(600):
        rec.record(fake_step(k))
        time.sleep(0.005)
    assert rec.flush(10)
    time.sleep(0.3)
    print(rec.stats()["checkpoints"], flush=True)
    os.kill(os.getpid(), signal.SIGKILL)
"""


def _killed_recording(tmp_path, checkpoint_s):
    db = tmp_path / "r.db"
    proc = run_child(_KILLED, str(db), str(checkpoint_s))
    assert proc.returncode == -signal.SIGKILL, proc.stderr
    return db, int(proc.stdout.split()[0])


def test_the_db_file_alone_holds_all_but_the_last_seconds(tmp_path):
    db, checkpoints = _killed_recording(tmp_path, 0.5)
    assert checkpoints >= 1
    alone = tmp_path / "copy"
    alone.mkdir()
    shutil.copyfile(db, alone / "r.db")  # only the .db, as a user copying "the recording"
    with Recording(alone / "r.db") as rec:
        n = rec.count()
    # 600 steps over >= 3 s, the last checkpoint at most 0.5 s + one commit before the kill.
    assert n >= 400, n
    with Recording(db) as rec:  # with its log: everything committed
        assert rec.count() == 600


def test_a_clean_close_leaves_everything_in_the_db(tmp_path):
    db = tmp_path / "r.db"
    record(db, 250)
    wal = Path(str(db) + "-wal")
    assert not wal.exists() or wal.stat().st_size == 0
    alone = tmp_path / "copy.db"
    shutil.copyfile(db, alone)
    with Recording(alone) as rec:
        assert rec.count() == 250


def test_a_damaged_log_is_not_exported_as_fewer_rows(tmp_path, capsys):
    db, _ = _killed_recording(tmp_path, 60.0)  # no checkpoint: every step is in the log
    wal = Path(str(db) + "-wal")
    data = bytearray(wal.read_bytes())
    data[len(data) // 2] ^= 0x01  # one flipped bit in the middle of the log
    wal.write_bytes(bytes(data))
    report = check_wal(db)
    assert report is not None and report.damaged and report.frames_unreadable > 0
    out = tmp_path / "r.csv"
    code, _, err = cli(capsys, "export", str(db), "--csv", str(out))
    assert code == 2 and "damaged" in err and "--salvage" in err and err.count("\n") == 1
    assert not out.exists()
    code, stdout, err = cli(capsys, "export", str(db), "--csv", str(out), "--salvage", "--json")
    assert code == 0 and "warning" in err and "damaged" in err
    import json

    rows = json.loads(stdout)["rows"]
    assert 0 < rows < 600
    assert json.loads(stdout)["damage"]


def test_a_damaged_log_header_is_reported(tmp_path, capsys):
    db, _ = _killed_recording(tmp_path, 60.0)
    wal = Path(str(db) + "-wal")
    data = bytearray(wal.read_bytes())
    data[5] ^= 0x01
    wal.write_bytes(bytes(data))
    code, _, err = cli(capsys, "replay", str(db), "--list")
    # The sessions table was written in the log too: without it nothing can be listed,
    # and the message says why instead of a traceback or an empty list.
    assert code in (0, 2) and "Traceback" not in err
    assert "damaged" in err or "not a softcath recording" in err


# ---------------------------------------------------------------- readers never write
def test_reader_writes_nothing(tmp_path):
    db = tmp_path / "r.db"
    record(db, 40)
    before = sorted(p.name for p in tmp_path.iterdir())
    data = db.read_bytes()
    with Recording(db) as rec:
        assert rec.count() == 40
        assert sorted(p.name for p in tmp_path.iterdir()) == before  # no -wal, no -shm
    assert db.read_bytes() == data


_READ_AS = """
    import os, sys
    from softcath.store import Recording   # imported first: nobody cannot read root's Python
    if os.geteuid() == 0:
        os.setgid(65534)
        os.setuid(65534)   # nobody: may read the file, may write neither it nor its folder
    with Recording(sys.argv[1]) as rec:
        print(rec.count(), flush=True)
"""


def _read_only_copy(tmp_path, src_db, with_wal):
    ro = tmp_path / "ro"
    ro.mkdir()
    shutil.copyfile(src_db, ro / "r.db")
    if with_wal:
        shutil.copyfile(str(src_db) + "-wal", ro / "r.db-wal")
        shutil.copyfile(str(src_db) + "-shm", ro / "r.db-shm")
    for p in ro.iterdir():
        p.chmod(0o444)
    ro.chmod(0o555)
    for parent in [tmp_path, *tmp_path.parents]:
        if parent == Path("/"):
            break
        parent.chmod(parent.stat().st_mode | 0o005)  # nobody may walk to it
    return ro / "r.db"


@pytest.mark.parametrize("with_wal", [False, True], ids=["closed", "killed-with-wal"])
def test_read_only_recording_can_be_read(tmp_path, with_wal):
    src = tmp_path / "src"
    src.mkdir()
    if with_wal:
        db, _ = _killed_recording(src, 60.0)
        expected = 600
    else:
        db = src / "r.db"
        record(db, 120)
        expected = 120
    ro_db = _read_only_copy(tmp_path, db, with_wal)
    try:
        proc = run_child(_READ_AS, str(ro_db))
        assert proc.returncode == 0, proc.stderr
        assert int(proc.stdout.split()[0]) == expected
    finally:
        ro_db.parent.chmod(0o755)


# ---------------------------------------------------------------- corrupt files
@pytest.fixture(scope="module")
def good_recording(tmp_path_factory) -> Path:
    db = tmp_path_factory.mktemp("good") / "good.db"
    record(db, 3000)  # many pages of steps
    return db


def _good(tmp_path, good_recording) -> Path:
    db = tmp_path / "good.db"
    shutil.copyfile(good_recording, db)
    return db


def _corrupt_pages(db: Path, seed: int, pages: int = 3) -> None:
    data = bytearray(db.read_bytes())
    rng = np.random.default_rng(seed)
    page = 4096
    for p in rng.choice(np.arange(1, len(data) // page), size=pages, replace=False):
        data[p * page:(p + 1) * page] = rng.integers(0, 256, page, dtype=np.uint8).tobytes()
    db.write_bytes(bytes(data))


def _sql(db: Path, *statements: str) -> None:
    conn = sqlite3.connect(db)
    for s in statements:
        conn.execute(s)
    conn.commit()
    conn.close()


CASES = {
    "pages-1": lambda db: _corrupt_pages(db, 1),
    "pages-2": lambda db: _corrupt_pages(db, 2),
    "pages-3": lambda db: _corrupt_pages(db, 3, pages=8),
    "page-one": lambda db: db.write_bytes(db.read_bytes()[:100] + os.urandom(3996)
                                          + db.read_bytes()[4096:]),
    "truncated": lambda db: db.write_bytes(db.read_bytes()[: len(db.read_bytes()) // 2]),
    "header-only": lambda db: db.write_bytes(db.read_bytes()[:100]),
    "empty": lambda db: db.write_bytes(b""),
    "random": lambda db: db.write_bytes(b"SQLite format 3\x00" + os.urandom(8000)),
    "version-text": lambda db: _sql(db, "UPDATE meta SET value='abc' WHERE key='schema_version'"),
    "version-future": lambda db: _sql(db, "UPDATE meta SET value='99' WHERE key='schema_version'"),
    "version-missing": lambda db: _sql(db, "DELETE FROM meta WHERE key='schema_version'"),
    "no-steps": lambda db: _sql(db, "DROP TABLE steps"),
    "bad-float": lambda db: _sql(db, "UPDATE steps SET tip_x_mm='abc' WHERE seq=3"),
    "bad-time": lambda db: _sql(db, "UPDATE steps SET time_s=x'00ff' WHERE seq=7"),
    "bad-blob": lambda db: _sql(db, "UPDATE steps SET backbone_mm='text' WHERE seq=9"),
    "bad-session": lambda db: _sql(db, "UPDATE sessions SET rate_hz='fast'"),
    "bad-event": lambda db: _sql(db, "INSERT INTO events (session_id, time_s, kind) "
                                     "VALUES (1, 'late', 'estop')"),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_corrupt_files_give_one_line_not_a_traceback(tmp_path, capsys, case, good_recording):
    db = _good(tmp_path, good_recording)
    CASES[case](db)
    for argv in (["replay", str(db), "--list"],
                 ["export", str(db), "--csv", str(tmp_path / "o.csv")],
                 ["export", str(db), "--csv", str(tmp_path / "s.csv"), "--salvage"]):
        code, _, err = cli(capsys, *argv)
        assert code in (0, 2), (argv, code, err)
        assert "Traceback" not in err
        if code == 2:
            assert err.count("\n") == 1 and str(db) in err, err
    # Reading every step (what replay does) also ends in an InputError, if anything.
    try:
        with Recording(db) as rec:
            rec.steps()
            rec.events()
    except InputError as exc:
        assert str(db) in str(exc)


def _step_leaf_pages(db: Path) -> list[int]:
    """Page numbers of the ``steps`` table's leaves (SQLite's dbstat table)."""
    conn = sqlite3.connect(db)
    try:
        return [r[0] for r in conn.execute("SELECT pageno FROM dbstat WHERE name = 'steps' "
                                           "AND pagetype = 'leaf' ORDER BY pageno")]
    finally:
        conn.close()


def test_salvage_recovers_the_readable_rows(tmp_path, capsys, good_recording):
    db = _good(tmp_path, good_recording)
    leaves = _step_leaf_pages(db)
    assert len(leaves) > 20
    # Two leaves of steps in the middle overwritten: the schema, the sessions and the
    # index pages above them stay readable, so a salvage can walk around the damage.
    data = bytearray(db.read_bytes())
    rng = np.random.default_rng(11)
    page = 4096
    for p in (leaves[len(leaves) // 3], leaves[2 * len(leaves) // 3]):
        data[(p - 1) * page:p * page] = rng.integers(0, 256, page, dtype=np.uint8).tobytes()
    db.write_bytes(bytes(data))
    out = tmp_path / "s.csv"
    code, _, err = cli(capsys, "export", str(db), "--csv", str(out))
    assert code == 2 and "damaged" in err and err.count("\n") == 1
    code, stdout, err = cli(capsys, "export", str(db), "--csv", str(out), "--salvage", "--json")
    import json

    data = json.loads(stdout)
    assert code == 0 and 0 < data["rows"] < 3000 and data["rows_unreadable"] > 0
    assert data["rows"] + data["rows_unreadable"] <= 3000
    assert len(out.read_text().splitlines()) == data["rows"] + 1
