"""Calibrating on a closed-loop session: the recording's measured tips and pressures.

The counting tests build sessions step by step (known answers);
``servo --tour --record`` writes one from the simulated device. The fit to a
recorded session of a mismatched device is in test_calibrate_session_fit.py.
"""

from __future__ import annotations

import json
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from softcath import PAPER_PROTOTYPE
from softcath.calibrate import load_data, load_session
from softcath.cli import main
from softcath.errors import InputError
from softcath.store import Recorder

V1 = Path(__file__).parent / "data" / "recording_v1.db"
DT = 1 / 32  # s between steps: exact in binary, so the 0.125 s window is 4 steps exactly
WINDOW_S = 4 * DT
SEGMENTS_KPA = [(600, 0, 300), (0, 500, 400), (450, 650, 0), (0, 0, 800), (300, 0, 700)]
SEG_TIPS_MM = [(6.0, -9.0), (-8.0, 2.0), (-2.0, -11.0), (3.0, 9.0), (11.0, 1.0)]


def _step(k, p_kpa, tip_mm, *, flags=(), link_ok=True, readings=True):
    p = np.asarray(p_kpa, float) * 1e3
    return SimpleNamespace(
        time_s=k * DT, stick=None, target_m=np.zeros(2), reached_m=np.zeros(2), clamped=False,
        sector=0, setpoints_pa=p, measured_pa=p if readings else np.full(3, np.nan),
        tip_m=np.array([0.01, 0.0, 0.04]), predicted_tip_m=None, backbone_m=None, estop=False,
        link_ok=link_ok, flags=tuple(flags),
        measured_tip_m=None if tip_mm is None else np.asarray(tip_mm, float) * 1e-3)


def _segment_steps(segments: int):
    """20 steps at each segment's pressures, then 10 open-loop steps; in the first segment
    the mark is lost at steps 5-6 and the loop repeats step 10's frame at 11-12; the link is
    down at step 30; the last segment has no transducer readings (set-points only)."""
    out = []
    for k in range(20 * segments):
        s = k // 20
        tip = np.array(SEG_TIPS_MM[s]) + 0.01 * np.array([np.sin(k), np.cos(k)])
        if k in (11, 12):
            tip = out[10].measured_tip_m * 1e3
        flags, link = (), True
        if k in (5, 6):
            tip, flags = np.full(2, np.nan), ("tracking_lost",)
        if k == 30:
            link = False
        out.append(_step(k, SEGMENTS_KPA[s], tip, flags=flags, link_ok=link,
                         readings=s < 4))
    for k in range(20 * segments, 20 * segments + 10):
        out.append(_step(k, SEGMENTS_KPA[segments - 1], np.full(2, np.nan)))
    return out


def _write(path, sessions):
    for steps in sessions:
        with Recorder(path, design=PAPER_PROTOTYPE, rate_hz=32.0) as rec:
            for s in steps:
                rec.record(s)
    return path


def test_session_counts_and_dwells(tmp_path):
    steps = _segment_steps(5)
    db = _write(tmp_path / "s.db", [steps])
    t = load_session(db, steady_s=WINDOW_S)
    # 110 steps: 98 measured (2 lost, 10 open loop); of the measured 2 repeat a frame, 1 has
    # the link down, 16 follow a change of pressure within the window (4 steps after each of
    # the 4 changes): 79 used, in one dwell per segment
    assert t.counts() == {"session": 1, "steps": 110, "measured": 98, "used": 79, "dwells": 5,
                          "tracking_lost": 2, "open_loop": 10, "repeated": 2, "moving": 16,
                          "link_down": 1, "from_setpoints": 16}
    assert list(t.dwell_steps) == [16, 15, 16, 16, 16]
    np.testing.assert_allclose(t.pressures, np.array(SEGMENTS_KPA) * 1e3)
    first = [k for k in range(20) if k not in (5, 6, 11, 12)]
    np.testing.assert_allclose(t.tip[0, :2], np.mean([steps[k].measured_tip_m for k in first],
                                                     axis=0), rtol=1e-12)
    assert np.all(np.isnan(t.tip[:, 2])) and not t.has_z
    # load_data reads a recording without --tips as its session's measured tips
    assert len(load_data(db, steady_s=WINDOW_S)) == 5


def test_session_refusals(tmp_path):
    db = _write(tmp_path / "s.db", [_segment_steps(2)])
    with pytest.raises(InputError, match=r"session 1: 31 usable measured step\(s\) in 2 "
                                         r"dwell\(s\) .*2 with tracking lost, 10 open loop.*"
                                         r"needs the tip held still at 5 places at least"):
        load_session(db, steady_s=WINDOW_S)
    with pytest.raises(InputError, match="schema version 1 holds no measured tips"):
        load_session(V1)
    none = _write(tmp_path / "n.db", [[_step(k, (500, 0, 0), None) for k in range(20)]])
    with pytest.raises(InputError, match="none of its 20 steps holds a measured tip"):
        load_session(none)
    with pytest.raises(InputError, match="steady_kpa"):
        load_session(db, steady_kpa=0)


def test_cli_refuses_a_thin_session_in_one_line(tmp_path, capsys):
    db = _write(tmp_path / "s.db", [_segment_steps(2)])
    code = main(["calibrate", "--data", str(db), "--steady-ms", str(WINDOW_S * 1e3)])
    out, err = capsys.readouterr()
    assert code == 2 and out == "" and err.count("\n") == 1
    assert "31 usable measured step(s) in 2 dwell(s)" in err


def test_servo_tour_records_a_session(tmp_path, capsys):
    # two targets, 0.2 s each, on the quick pneumatics: the command's recording, not the fit
    db = tmp_path / "tour.db"
    code = main(["servo", "--tour", "2", "--hold-s", "0.2", "--pneumatics", "lag", "--fps", "30",
                 "--record", str(db), "--json"])
    text, err = capsys.readouterr()
    assert code == 0, err
    data = json.loads(text)
    assert data["record"]["session_id"] == 1 and data["record"]["rows_dropped"] == 0
    from softcath.store import Recording

    with Recording(db) as rec:
        info = rec.session()
        t = rec.steps()
    # one step a camera frame: 0.4 s at 30 frames a second, and the frame at t = 0
    assert len(t) == data["frames"] == data["record"]["rows_written"] == 12
    assert info.design == PAPER_PROTOTYPE and "mismatch_pct" in info.note
    assert np.sum(t.camera_tracking == 1) >= 10  # the first frame is not delivered yet
    assert np.all(np.isfinite(t.measured_pa)) and np.all(np.isfinite(t.tip_m))
    assert main(["servo", "--json"]) == 2
    assert "give one of --target-mm X Y" in capsys.readouterr().err
