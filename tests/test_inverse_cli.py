"""``softcath ik``, ``stick``, ``trace`` and ``ik-accuracy``: fields, units, exit statuses.

These run in-process against the closed-form stand-in (tests/support/inverse.py)
put in place of the design's solver, so they test the command line alone;
test_inverse_fk.py runs the same commands on the real forward model.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from softcath import PAPER_PROTOTYPE, PAPER_SCHEME
from softcath.cli import main
from softcath.inverse import solve as solve_mod
from softcath.inverse.cache import design_key
from support.extras import need
from support.inverse import fake_solver


@pytest.fixture(autouse=True)
def fake(monkeypatch):
    solver = fake_solver()
    # Without --design the paper model runs on the paper_scheme preset, the rod (the
    # default model) on paper_prototype: the stand-in answers for both models.
    for design in (PAPER_PROTOTYPE, PAPER_SCHEME):
        monkeypatch.setitem(solve_mod._SOLVERS, design_key(design), solver)
        monkeypatch.setitem(solve_mod._SOLVERS, design_key(design, model="rod"), solver)
    return solver


def run_json(capsys, *argv):
    code = main([*argv, "--json"])
    out, err = capsys.readouterr()
    assert code == 0, err
    return json.loads(out)


def test_ik_json(capsys, fake):
    d = run_json(capsys, "ik", "--target-mm", "5", "-8")
    for key in ("target_mm", "reached_mm", "clamped", "sector", "pressures_kpa",
                "predicted_tip_mm", "converged"):
        assert key in d
    assert d["target_mm"] == [5.0, -8.0]
    assert d["sector"] in ("R-G", "G-B", "B-R")
    assert set(d["pressures_kpa"]) == {"R", "G", "B"}
    assert len(d["predicted_tip_mm"]) == 3
    # The model method lands on the target (Newton's tolerance is 1e-4 mm).
    assert np.hypot(d["predicted_tip_mm"][0] - 5, d["predicted_tip_mm"][1] + 8) < 1e-3
    # Units at the edge: kPa in, the library's Pa answer /1000.
    res = fake.solve(np.array([5e-3, -8e-3]), "model")
    assert d["pressures_kpa"]["R"] == pytest.approx(res.pressures_pa[0] / 1e3)


def test_ik_paper_and_clamp(capsys):
    d = run_json(capsys, "ik", "--target-mm", "100", "0", "--method", "paper")
    assert d["method"] == "paper" and d["clamped"]
    assert d["reached_mm"][1] == pytest.approx(0.0, abs=1e-9)
    assert 0 < d["reached_mm"][0] < 100
    assert max(d["pressures_kpa"].values()) == pytest.approx(827.0)


def test_ik_table(capsys):
    assert main(["ik", "--target-mm", "3", "4"]) == 0
    out = capsys.readouterr().out
    assert "pressure R G B (kPa)" in out and "predicted tip (mm)" in out


def test_stick_json(capsys, fake):
    d = run_json(capsys, "stick", "--x", "200", "--y", "-100")
    assert d["stick"] == [200, -100]
    # Section 5.2: one unit = max{A_i, |A_i e_i + A_j e_j|} / 512.
    assert d["scale_mm_per_unit"] == pytest.approx(fake.workspace.radius_m / 512 * 1e3)
    assert "pressures_kpa" in d and "predicted_tip_mm" in d
    # Dead zone 8 units, radially rescaled: |target| = (|u| - 8) * 512 / 504 units.
    r = np.hypot(200, -100)
    expected = (r - 8) * 512 / 504 * d["scale_mm_per_unit"]
    assert np.hypot(*d["target_mm"]) == pytest.approx(expected, rel=1e-12)


def test_trace_json_and_plot(capsys, tmp_path):
    need("plot")
    plot = tmp_path / "c.png"
    d = run_json(capsys, "trace", "circle", "--points", "24", "--plot", str(plot))
    assert len(d["points"]) == 24
    assert {"target_mm", "pressures_kpa", "reached_mm"} <= set(d["points"][0])
    assert d["worst_step_kpa"] >= d["smooth_step_kpa"] >= 0
    assert plot.exists() and plot.stat().st_size > 10_000
    d = run_json(capsys, "trace", "line", "--points", "5", "--start-mm", "-5", "0",
                 "--end-mm", "5", "0")
    np.testing.assert_allclose([p["target_mm"] for p in d["points"]],
                               [[-5, 0], [-2.5, 0], [0, 0], [2.5, 0], [5, 0]], atol=1e-12)


def test_ik_accuracy(capsys):
    d = run_json(capsys, "ik-accuracy", "--directions", "12", "--rings", "3")
    assert d["targets"] == 36
    assert d["model_max_error_mm"] < 1e-3
    assert d["paper_far_reach_max_angle_deg"] > 1.0  # the fake turns the paper's sum


@pytest.mark.parametrize("argv, match", [
    (["ik", "--target-mm", "nan", "0"], "finite"),
    (["ik", "--target-mm", "1", "2", "--method", "magic"], "method"),
    (["stick", "--x", "600", "--y", "0"], "stick x = 600"),
    (["stick", "--x", "0", "--y", "-513"], "stick y = -513"),
    (["stick", "--x", "0", "--y", "0", "--dead-zone", "600"], "dead zone"),
    (["trace", "line", "--points", "1"], "points"),
    (["trace", "circle", "--radius-mm", "-2"], "radius"),
    (["trace", "circle", "--start-mm", "0", "0"], "for a line"),
])
def test_bad_input_exit_2(capsys, argv, match):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and match in err


def test_non_integer_stick_is_a_usage_error(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["stick", "--x", "1.5", "--y", "0"])
    assert exc.value.code == 2
    assert capsys.readouterr().err.count("\n") == 1


def test_ik_outside_says_clamped_and_how_far(capsys):
    code = main(["ik", "--target-mm", "100", "100"])
    out = capsys.readouterr().out
    assert code == 0
    d = run_json(capsys, "ik", "--target-mm", "100", "100")
    # The distance from the target to the point it was moved to (closed form: a hypot).
    moved = float(np.hypot(100 - d["reached_mm"][0], 100 - d["reached_mm"][1]))
    assert d["clamped"] and d["clamped_by_mm"] == pytest.approx(moved)
    assert f"moved {moved:.3f} mm onto its edge" in out
    assert "to the clamped point" in out and "tip to reached (mm)" in out
