"""softcath.store across schema versions: the measured tip (version 2) and older files.

``tests/data/recording_v1.db`` was written by softcath's recorder at schema
version 1 (before the measured-tip columns): two sessions (12 and 18 loop steps
of the stick, then a target) and one E-stop event.
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import shutil
import sqlite3
from pathlib import Path

import numpy as np
import pytest

from softcath import PAPER_PROTOTYPE
from softcath.store import SCHEMA_VERSION, STEP_COLUMNS, Recorder, Recording, export_csv
from softcath.store.schema import ADDED_COLUMNS, columns_of
from support.loop import make_loop

V1 = Path(__file__).parent / "data" / "recording_v1.db"
NEW = ADDED_COLUMNS[2]


@pytest.fixture(scope="module")
def records():
    """40 real loop steps; the camera measured the tip in some, the closed loop lost it in
    some, was off (open loop) in some, and some records do not carry the field at all: the
    cases of ``StepRecord.measured_tip_m``."""
    loop = make_loop()
    out = []
    try:
        loop.set_target(0.008, -0.004)
        for k in range(40):
            r = loop.step()
            flags = r.flags
            if k % 5 == 0:
                seen = None                          # a record made without it
            elif k % 5 == 1:
                seen = np.array([np.nan, np.nan])    # open loop
            elif k % 5 == 2:
                seen = np.array([np.nan, np.nan])    # the closed loop lost the mark
                flags = (*flags, "tracking_lost")
            else:
                seen = r.tip_m[:2] + np.array([1e-4, -2e-4]) * (k % 3)
            out.append(dataclasses.replace(r, measured_tip_m=seen, flags=flags))
    finally:
        loop.stop()
    return out


def _dump(path: Path, flag: str = "immutable=1") -> dict:
    """Every row of every table, read with plain sqlite3 (no softcath involved); immutable
    (no log file made beside it) unless a writer has been at it."""
    conn = sqlite3.connect(f"file:{path}?{flag}", uri=True)
    try:
        return {t: conn.execute(f"SELECT * FROM {t} ORDER BY 1, 2").fetchall()
                for t in ("sessions", "steps", "events")}
    finally:
        conn.close()


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_measured_tip_round_trip(tmp_path, records):
    path = tmp_path / "s.db"
    with Recorder(path, design=PAPER_PROTOTYPE) as rec:
        for r in records:
            rec.record(r)
    with Recording(path) as rec:
        assert rec.version == SCHEMA_VERSION == 2
        t = rec.steps()
    for k, r in enumerate(records):
        seen = r.measured_tip_m
        if seen is None or np.isnan(seen[0]):
            lost = "tracking_lost" in r.flags
            assert t.camera_tracking[k] == (0 if lost else -1)
            assert np.all(np.isnan(t.measured_tip_m[k]))
            assert np.all(np.isnan(t.frame(k).measured_tip_m))
        else:
            assert t.camera_tracking[k] == 1
            np.testing.assert_allclose(t.measured_tip_m[k], seen, rtol=1e-12, atol=1e-15)
            np.testing.assert_allclose(t.frame(k).measured_tip_m, seen, rtol=1e-12, atol=1e-15)
    # the raw file: mm, NULL where not measured
    conn = sqlite3.connect(path)
    rows = conn.execute("SELECT measured_tip_x_mm, measured_tip_y_mm, camera_tracking FROM "
                        "steps ORDER BY seq").fetchall()
    conn.close()
    assert rows[0] == rows[1] == (None, None, None) and rows[2] == (None, None, 0)
    assert rows[3][2] == 1 and rows[3][0] == pytest.approx(records[3].measured_tip_m[0] * 1e3)


def test_export_has_the_measured_tip(tmp_path, records):
    path = tmp_path / "s.db"
    with Recorder(path) as rec:
        for r in records[:8]:
            rec.record(r)
    res = export_csv(path, tmp_path / "s.csv")
    assert set(NEW) <= set(res.columns)
    with (tmp_path / "s.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert [r["camera_tracking"] for r in rows[:5]] == ["", "", "0", "1", "1"]
    assert float(rows[3]["measured_tip_y_mm"]) == pytest.approx(
        records[3].measured_tip_m[1] * 1e3, rel=1e-12)
    assert rows[0]["measured_tip_x_mm"] == rows[2]["measured_tip_x_mm"] == ""


def test_version_1_file_reads_as_it_is_without_writing(tmp_path):
    old = tmp_path / "old.db"
    shutil.copyfile(V1, old)
    before = _sha(old)
    raw = _dump(old)
    with Recording(old) as rec:
        assert rec.version == 1
        sessions = rec.sessions()
        assert [s.steps for s in sessions] == [12, 18]
        assert sessions[0].note == "schema version 1" and sessions[0].design == PAPER_PROTOTYPE
        assert [(e.kind, e.detail) for e in rec.events(sessions[0].id)] == [("estop", "fixture")]
        t = rec.steps(sessions[1].id)
        assert len(t) == 18
        # the old columns come back as written; the new ones as "not measured"
        old_cols = columns_of(1)
        first = raw["steps"][12]
        assert first[0] == sessions[1].id and first[1] == 0
        assert t.setpoints_pa[0, 0] == pytest.approx(first[1 + old_cols.index("set_r_kpa")] * 1e3)
        assert np.all(np.isnan(t.measured_tip_m)) and np.all(t.camera_tracking == -1)
        assert t.frame(3).measured_tip_m is None
        assert t.backbone_m[0] is not None
    res = export_csv(old, tmp_path / "old.csv", backbone=True)
    assert res.rows == 30 and set(NEW) <= set(res.columns)
    with (tmp_path / "old.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert all(r["measured_tip_x_mm"] == "" and r["camera_tracking"] == "" for r in rows)
    assert float(rows[5]["set_r_kpa"]) == raw["steps"][5][1 + columns_of(1).index("set_r_kpa")]
    # reading and exporting left the file alone: same bytes, no log beside it
    assert _sha(old) == before
    assert not Path(str(old) + "-wal").exists() and not Path(str(old) + "-shm").exists()


def test_appending_to_a_version_1_file_adds_the_columns_and_keeps_every_row(tmp_path, records):
    old = tmp_path / "old.db"
    shutil.copyfile(V1, old)
    raw = _dump(old)
    with Recorder(old, note="after the upgrade") as rec:
        for r in records[:6]:
            rec.record(r)
    conn = sqlite3.connect(old)
    cols = [r[1] for r in conn.execute("PRAGMA table_info(steps)")]
    meta = dict(conn.execute("SELECT key, value FROM meta"))
    conn.close()
    # the same layout as a file made new at this version
    assert cols == ["session_id"] + [c for c, _, _ in STEP_COLUMNS]
    assert meta["schema_version"] == str(SCHEMA_VERSION) and meta["migrated_from_version"] == "1"
    after = _dump(old, "mode=ro")
    n_old = len(columns_of(1)) + 1
    assert len(after["steps"]) == len(raw["steps"]) + 6
    for was, now in zip(raw["steps"], after["steps"][:len(raw["steps"])], strict=True):
        assert now[:n_old] == was  # every value of every old row, the backbone blobs too
        assert now[n_old:] == (None,) * len(NEW)
    assert after["sessions"][:2] == raw["sessions"] and after["events"] == raw["events"]
    with Recording(old) as rec:
        assert rec.version == SCHEMA_VERSION
        assert [s.steps for s in rec.sessions()] == [12, 18, 6]
        t = rec.steps()
        assert list(t.camera_tracking) == [-1, -1, 0, 1, 1, -1]
        np.testing.assert_allclose(t.measured_tip_m[3], records[3].measured_tip_m, rtol=1e-12)


def test_a_failed_upgrade_changes_nothing(tmp_path):
    # A version-1 file that somehow has one of the new columns already: the upgrade's
    # second ALTER fails, and the first is rolled back with it.
    from softcath.errors import InputError

    old = tmp_path / "old.db"
    shutil.copyfile(V1, old)
    conn = sqlite3.connect(old)
    conn.execute("ALTER TABLE steps ADD COLUMN measured_tip_y_mm REAL")
    conn.commit()
    conn.close()
    raw = _dump(old, "mode=ro")
    with pytest.raises(InputError, match="from schema version 1 to 2: .*nothing was changed"):
        Recorder(old)
    assert _dump(old, "mode=ro") == raw
    conn = sqlite3.connect(old)
    cols = [r[1] for r in conn.execute("PRAGMA table_info(steps)")]
    version = conn.execute("SELECT value FROM meta WHERE key = 'schema_version'").fetchone()
    conn.close()
    assert "measured_tip_x_mm" not in cols and version == ("1",)
