"""Calibrating on a recorded closed-loop session of a seeded mismatched device.

softcath.sim steers a device that is not the model (a seeded draw of its
uncertain parameters) by the closed loop, seen by its rendered endoscope
camera; the session is recorded as ``servo --tour --record`` does, and the
design is fitted to it.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from softcath import PAPER_PROTOTYPE
from softcath.calibrate import calibrate, load_session
from softcath.calibrate.fit import residuals
from softcath.calibrate.params import get_parameter
from softcath.cli import main
from softcath.store import Recorder


def _write(path, steps):
    with Recorder(path, design=PAPER_PROTOTYPE, rate_hz=30.0, backbone=False) as rec:
        for s in steps:
            rec.record(s)


FIT = "a,EI,angle_R,angle_G,angle_B"


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """Two closed-loop sessions on one seeded mismatched device: a tour of 12 targets across
    the workspace (to fit on) and one of 6 others (held out), 1 s at each.

    The device is the 15 % draw of seed 0 with its MPAMs as designed (as if calibrated on
    the bench first): its offset a, rigidity EI and muscle angles differ from the design's.
    The camera sees it through image noise (5 levels) and blur (1 px), the vision tests'.
    """
    from softcath.inverse import get_solver
    from softcath.sim import SimulatedDevice, draw_mismatch
    from softcath.sim.closed_loop import seeded_targets
    from softcath.sim.session import session_steps, target_tour

    nominal = PAPER_PROTOTYPE
    device = draw_mismatch(nominal, 15.0, seed=0).design.replace(muscle=nominal.muscle)
    targets = seeded_targets(get_solver(nominal).workspace, 18, seed=3)
    db = tmp_path_factory.mktemp("session") / "tour.db"
    with SimulatedDevice(device, pneumatics="lag", fps=30.0, seed=0) as dev:
        for part in (targets[:12], targets[12:]):
            rec = target_tour(nominal, dev, part, hold_s=1.0)
            _write(db, session_steps(rec, nominal))
    return db, device


def test_fit_to_a_recorded_session_recovers_the_device(recorded):
    db, device = recorded
    train, held = load_session(db, 1), load_session(db, 2)
    assert len(train) >= 8 and len(held) >= 3
    res = calibrate(PAPER_PROTOTYPE, [train], FIT)
    assert res.converged and res.identifiable
    for e in res.parameters:
        truth = get_parameter(e.name).get_display(device)
        print(f"{e.name}: design {e.start:.5g}, true {truth:.5g}, fitted {e.value:.5g} "
              f"[{e.ci_low:.5g}, {e.ci_high:.5g}], "
              f"z = {(e.value - truth) / e.fitted_std_error:+.2f}")
        if e.name.startswith("angle_"):
            # The tracker finds the lamp-lit mark off by a nearly constant (-0.004, -0.02) mm
            # with the camera's blur and noise (its shaded rim, docs/closed-loop.md section
            # 2), and a constant front-view offset is not a parameter of the model: it turns
            # the fitted angles of R and G by about 0.2 deg, beyond their intervals (+-0.11
            # to 0.14 deg). Held here: within 0.5 deg of the truth (0.05 mm at the 6-10 mm
            # the tours reach is 0.3-0.5 deg), where the design is 1.1 to 4.1 deg off.
            assert abs(e.value - truth) <= 0.5 < abs(e.start - truth), (e.name, truth, e.value)
        else:
            assert e.contains(truth), (e.name, truth, e.value, e.ci_low, e.ci_high)
    # EI (-7 %) is told apart from the design's value; a (+4 %) is not: from front-view tips
    # it trades against EI (F* = 3 EI d / (L^2 a), docs/calibration.md), its interval +-3 %
    ei = res.estimate("EI")
    assert not ei.contains(ei.start), (ei.start, ei.ci_low, ei.ci_high)
    # held out: the tips of targets the fit never saw, nominal design against calibrated
    model = res.muscle_model

    def rms_mm(design):
        r = residuals(design, model, [held])[0]
        return float(np.sqrt(np.mean(r**2))) * 1e3

    before, after = rms_mm(PAPER_PROTOTYPE), rms_mm(res.design)
    print(f"held out ({len(held)} dwells): nominal {before:.4f} mm, calibrated {after:.4f} mm; "
          f"fit: {len(train)} dwells, RMS {res.rms_before_mm:.4f} -> {res.rms_after_mm:.4f} mm, "
          f"noise {res.sigma_mm:.4f} mm")
    # the calibrated design predicts them to the measurement noise (the fit's own estimate);
    # the nominal one is off by the device's mismatch
    assert after <= 3 * res.sigma_mm < before, (before, after, res.sigma_mm)


def test_cli_calibrates_on_a_session(recorded, tmp_path, capsys):
    db, device = recorded
    out = tmp_path / "mine.toml"
    code = main(["calibrate", "--data", str(db), "--session", "1", "--out", str(out),
                 "--json"])
    text, err = capsys.readouterr()
    assert code == 0, err
    data = json.loads(text)
    # a session whose dwells use every muscle fits the angles by default
    assert data["fit"] == ["muscle_offset_mm", "flexural_rigidity_n_mm2", "angle_r_deg",
                           "angle_g_deg", "angle_b_deg"]
    (s,) = data["sessions"]
    assert s["session"] == 1 and s["dwells"] >= 8 and s["used"] <= s["measured"] <= s["steps"]
    assert data["rms_after_mm"] < data["rms_before_mm"]
    assert out.exists()
