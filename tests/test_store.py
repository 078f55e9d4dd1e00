"""softcath.store: recording loop steps into SQLite (WAL), reading them back, CSV export."""

from __future__ import annotations

import csv
import sqlite3

import numpy as np
import pytest

from softcath import PAPER_PROTOTYPE
from softcath.errors import InputError
from softcath.store import STEP_COLUMNS, Recorder, Recording, export_csv
from support.loop import make_loop


@pytest.fixture(scope="module")
def records():
    """60 real StepRecords of the control loop: stick moves, a target, an E-stop."""
    loop = make_loop()
    out = []
    try:
        for k in range(60):
            if k == 5:
                loop.set_stick(400, -120)
            if k == 25:
                loop.set_target(0.010, 0.004)
            if k == 45:
                loop.estop()
            out.append(loop.step())
    finally:
        loop.stop()
    return out


def write(path, records, **kw):
    with Recorder(path, design=PAPER_PROTOTYPE, rate_hz=200.0, **kw) as rec:
        for r in records:
            rec.record(r)
        rec.event("estop", "test", time_s=records[-1].time_s)
        assert rec.flush()
        return rec.stats()


def test_round_trip_in_si(tmp_path, records):
    path = tmp_path / "s.db"
    stats = write(path, records)
    assert stats["rows_written"] == len(records) and stats["rows_dropped"] == 0
    with Recording(path) as rec:
        info = rec.session()
        assert info.steps == len(records) and info.backend == "sim" and info.rate_hz == 200.0
        assert info.design == PAPER_PROTOTYPE  # the design JSON reads back exactly
        t = rec.steps()
    assert len(t) == len(records)
    np.testing.assert_array_equal(t.seq, np.arange(len(records)))
    for k, r in enumerate(records):
        # Floats are stored in mm/kPa as doubles: the SI values come back to rounding.
        np.testing.assert_allclose(t.setpoints_pa[k], r.setpoints_pa, rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(t.measured_pa[k], r.measured_pa, rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(t.tip_m[k], r.tip_m, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(t.predicted_tip_m[k], r.predicted_tip_m, rtol=1e-12,
                                   atol=1e-15)
        np.testing.assert_allclose(t.target_m[k], r.target_m, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(t.reached_m[k], r.reached_m, rtol=1e-12, atol=1e-15)
        # The backbone is float32 in mm: 1e-7 relative of ~45 mm is below 0.01 um.
        np.testing.assert_allclose(t.backbone_m[k], r.backbone_m, atol=1e-8)
        f = t.frame(k)
        assert f.stick == r.stick and f.estop == r.estop and f.flags == r.flags
        assert f.clamped == r.clamped and f.sector == r.sector and f.link_ok == r.link_ok
    assert records[30].stick is None and t.frame(30).stick is None  # driven by a target


def test_file_is_wal_and_columns_carry_units(tmp_path, records):
    path = tmp_path / "s.db"
    write(path, records[:3])
    conn = sqlite3.connect(path)
    assert conn.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    cols = [r[1] for r in conn.execute("PRAGMA table_info(steps)")]
    assert cols == ["session_id"] + [c for c, _, _ in STEP_COLUMNS]
    for c in cols:
        if c.startswith(("set_", "meas_")):
            assert c.endswith("_kpa")
        if c.startswith(("tip_", "pred_", "target_", "reached_", "backbone")):
            assert c.endswith("_mm")
    conn.close()


def test_sessions_append_and_events(tmp_path, records):
    path = tmp_path / "s.db"
    write(path, records[:10])
    write(path, records[10:30])
    with Recording(path) as rec:
        sessions = rec.sessions()
        assert [s.steps for s in sessions] == [10, 20]
        assert rec.count() == 30 and rec.count(sessions[0].id) == 10
        assert rec.session().id == sessions[1].id  # the latest by default
        ev = rec.events(sessions[0].id)
        assert [(e.kind, e.detail) for e in ev] == [("estop", "test")]
        seq, times = rec.index(sessions[1].id)
        np.testing.assert_array_equal(seq, np.arange(20))
        assert np.all(np.diff(times) >= 0)
        chunks = list(rec.iter_steps(sessions[1].id, chunk=7))
        assert [len(c) for c in chunks] == [7, 7, 6]
        with pytest.raises(InputError, match="has no session 99; it has 1, 2"):
            rec.steps(99)


def test_commits_are_visible_to_another_reader_before_close(tmp_path, records):
    # A replay may read the file while the recorder writes it: WAL allows both.
    path = tmp_path / "s.db"
    rec = Recorder(path, commit_interval_s=0.05)
    try:
        for r in records[:20]:
            rec.record(r)
        assert rec.flush()
        with Recording(path) as reader:
            assert reader.count() == 20
        assert rec.commits >= 1
    finally:
        rec.close()


def test_overflow_drops_oldest_and_counts(tmp_path, records):
    # With a 1 s commit interval the writer sleeps while 20 steps arrive; 5 fit.
    path = tmp_path / "s.db"
    rec = Recorder(path, commit_interval_s=1.0, max_pending=5)
    for r in records[:20]:
        rec.record(r)
    rec.close()
    assert rec.rows_dropped == 15 and rec.rows_written == 5
    with Recording(path) as reader:
        np.testing.assert_array_equal(reader.steps().seq, np.arange(15, 20))


def test_export_csv(tmp_path, records):
    path = tmp_path / "s.db"
    write(path, records)
    out = tmp_path / "s.csv"
    res = export_csv(path, out, backbone=True)
    assert res.rows == len(records) and res.sessions == (1,)
    with out.open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == len(records)
    r = records[10]
    row = rows[10]
    assert float(row["set_r_kpa"]) == pytest.approx(r.setpoints_pa[0] / 1e3, rel=1e-12)
    assert float(row["tip_x_mm"]) == pytest.approx(r.tip_m[0] * 1e3, rel=1e-12, abs=1e-12)
    assert int(row["stick_x"]) == r.stick[0]
    n = PAPER_PROTOTYPE.segments
    assert float(row[f"bb{n}_z_mm"]) == pytest.approx(r.backbone_m[n, 2] * 1e3, abs=1e-4)
    assert rows[30]["stick_x"] == ""  # driven by a target: no stick
    assert rows[50]["estop"] == "1" and "estop" in rows[50]["flags"]
    plain = export_csv(path, tmp_path / "p.csv")
    assert not any(c.startswith("bb") for c in plain.columns)


@pytest.mark.parametrize("content, match", [
    (None, "does not exist"),
    (b"not a database at all, just text" * 50, "not a softcath recording"),
])
def test_bad_files(tmp_path, content, match):
    path = tmp_path / "x.db"
    if content is not None:
        path.write_bytes(content)
    with pytest.raises(InputError, match=match):
        Recording(path)


def test_foreign_sqlite_and_newer_schema(tmp_path):
    other = tmp_path / "other.db"
    sqlite3.connect(other).execute("CREATE TABLE t (a)").connection.commit()
    with pytest.raises(InputError, match="not a softcath recording"):
        Recording(other)
    newer = tmp_path / "newer.db"
    Recorder(newer).close()
    conn = sqlite3.connect(newer)
    conn.execute("UPDATE meta SET value = '99' WHERE key = 'schema_version'")
    conn.commit()
    conn.close()
    with pytest.raises(InputError, match="schema version 99"):
        Recording(newer)


def test_recorder_arguments(tmp_path):
    with pytest.raises(InputError, match=r"commit_interval_s = 2 s is out of range"):
        Recorder(tmp_path / "a.db", commit_interval_s=2)
    with pytest.raises(InputError, match="max_pending"):
        Recorder(tmp_path / "a.db", max_pending=0)
    with pytest.raises(InputError, match="folder .* does not exist"):
        Recorder(tmp_path / "nope" / "a.db")
    with pytest.raises(InputError, match="folder .* does not exist"):
        export_csv(tmp_path / "a.db", tmp_path / "nope" / "a.csv")
