"""``softcath fk`` and ``softcath workspace``: JSON fields, tables, plots and bad input.

The MPAM model is replaced by test_kinematics.table1_contraction (a test double
through Table 1's two points) so that these tests check the command alone; the
backbone model is the paper's scheme (``--model paper``), which that double
feeds (the rod's commands are tested in test_rod.py).
"""

import json

import pytest

from softcath.cli import main
from softcath.kinematics import equilibrium
from support.extras import need
from test_kinematics import table1_contraction


@pytest.fixture(autouse=True)
def _table1_mpam(monkeypatch):
    monkeypatch.setattr(equilibrium, "default_contraction",
                        lambda design, method="fast", model="improved": table1_contraction)


def run_json(capsys, *args):
    assert main([*args, "--model", "paper", "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def test_fk_json_fields(capsys):
    data = run_json(capsys, "fk", "--pressure-kpa", "R=689.4", "--design", "paper_scheme")
    assert data["pressures_kpa"] == {"R": 689.4, "G": 0.0, "B": 0.0}
    assert len(data["tip_mm"]) == 3
    assert len(data["backbone_mm"]) == 16 and len(data["backbone_mm"][0]) == 3
    assert data["converged"] is True
    assert set(data["bending_plane"]) == {"l", "m", "angle_to_j_deg"}
    # every muscle reports pressure, force, fibre and MPAM length; the pressurised
    # one also its equilibrium iterations (Table 1)
    assert set(data["muscles"]) == {"R", "G", "B"}
    assert {k for k, m in data["muscles"].items() if "iterations" in m} == {"R"}
    r = data["muscles"]["R"]
    rows = r["iterations"]
    assert set(rows[0]) == {"force_n", "contraction_mm", "deflection_mm", "force_star_n"}
    # Table 1 row 1 (section 4.1): 7.6 mm -> 22.8 mm, 1.69 N (within 10 %).
    assert rows[0]["contraction_mm"] == pytest.approx(7.6, rel=1e-9)
    assert rows[0]["deflection_mm"] == pytest.approx(22.8, rel=0.10)
    assert rows[0]["force_star_n"] == pytest.approx(1.69, rel=0.10)
    assert r["deflection_mm"] == pytest.approx(data["deflection_mm"], rel=1e-9)
    assert r["force_n"] == pytest.approx(1.51, rel=0.10)
    assert set(data["muscle_polylines_mm"]) == {"R", "G", "B"}


def test_fk_two_muscles_and_segments(capsys):
    data = run_json(capsys, "fk", "--pressure-kpa", "R=413", "--pressure-kpa", "g=689.4",
                    "--segments", "10")
    assert {k for k, m in data["muscles"].items() if "iterations" in m} == {"R", "G"}
    assert len(data["backbone_mm"]) == 11
    assert 0 <= data["bending_plane"]["angle_to_j_deg"] <= 90


def test_fk_table_and_plot(capsys, tmp_path):
    need("plot")
    out = tmp_path / "pose.png"
    assert main(["fk", "--model", "paper", "--pressure-kpa", "G=551.6", "--plot", str(out)]) == 0
    text = capsys.readouterr().out
    assert "deflection (mm)" in text and "MPAM G at 551.6 kPa" in text
    assert out.stat().st_size > 10_000


def test_fk_four_bar_method(capsys):
    fast = run_json(capsys, "fk", "--pressure-kpa", "R=689.4")
    four = run_json(capsys, "fk", "--pressure-kpa", "R=689.4", "--method", "four-bar")
    assert four["method"] == "four-bar"
    assert four["deflection_mm"] < fast["deflection_mm"]


@pytest.mark.parametrize("args, words", [
    (["--pressure-kpa", "X=100"], "unknown muscle"),
    (["--pressure-kpa", "R=900"], "out of range"),
    (["--pressure-kpa", "R=nan"], "finite"),
    (["--pressure-kpa", "R=abc"], "not a number"),
    (["--pressure-kpa", "R=100", "--segments", "0"], "segments"),
])
def test_fk_bad_input_exit_2(capsys, args, words):
    assert main(["fk", "--model", "paper", *args]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    assert captured.err.count("\n") == 1 and words in captured.err


def test_workspace_json_and_plot(capsys, tmp_path):
    need("plot")
    out = tmp_path / "ws.png"
    data = run_json(capsys, "workspace", "--samples", "10", "--plot", str(out))
    assert set(data["A_mm"]) == {"R", "G", "B"}
    assert data["directions_deg"]["R"] == pytest.approx(307.5 - 360, abs=1e-9)
    assert len(data["hexagon_mm"]) == 6 and all(len(v) == 2 for v in data["hexagon_mm"])
    assert data["max_deflection_mm"] >= max(data["A_mm"].values())
    assert data["pressure_pairs"] == 300
    assert out.stat().st_size > 10_000


def test_workspace_bad_samples(capsys):
    assert main(["workspace", "--model", "paper", "--samples", "1"]) == 2
    assert "samples" in capsys.readouterr().err
