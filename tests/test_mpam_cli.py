"""``softcath mpam ...``: JSON fields, tables, plots and every bad-input path."""

import json

import pytest

from softcath.cli import main
from softcath.design import PAPER_PROTOTYPE, save_design
from support.extras import need


def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_contraction_json(capsys):
    code, out, err = run(capsys, "mpam", "contraction", "--length-mm", "45", "--pressure-kpa",
                         "689.4", "--design", "paper_scheme", "--json")
    assert code == 0 and err == ""
    data = json.loads(out)
    for key in ("model", "length_mm", "pressure_kpa", "force_n", "contraction_mm",
                "final_length_mm", "braid_angle_deg", "phase", "critical_pressure_kpa"):
        assert key in data
    assert data["model"] == "improved" and data["phase"] == "contraction"
    # Section 4.1: 7.6 mm free at 689.4 kPa; l_a = 45 - 7.6 = 37.4 mm.
    assert data["contraction_mm"] == pytest.approx(7.6, abs=0.4)
    assert data["final_length_mm"] == pytest.approx(45.0 - data["contraction_mm"])


def test_contraction_table_and_models(capsys):
    code, out, _ = run(capsys, "mpam", "contraction", "--pressure-kpa", "100", "--force-n",
                       "0", "--design", "paper_scheme")
    assert code == 0 and "elongation" in out and "critical pressure" in out
    for model in ("ideal", "tondu", "hocking"):
        code, out, _ = run(capsys, "mpam", "contraction", "--pressure-kpa", "689.4",
                           "--model", model, "--json")
        assert code == 0 and json.loads(out)["model"] == model


def test_curve_json_and_plot(capsys, tmp_path):
    need("plot")
    target = tmp_path / "new" / "curves.png"
    code, out, _ = run(capsys, "mpam", "curve", "--length-mm", "45", "--points", "12",
                       "--plot", str(target), "--json")
    assert code == 0
    data = json.loads(out)
    assert len(data["pressure_kpa"]) == 12 == len(data["contraction_mm"])
    assert data["pressure_kpa"][-1] == pytest.approx(827.0)
    assert set(data["models"]) == {"improved", "ideal", "tondu", "hocking", "braid-energy"}
    assert target.stat().st_size > 10_000  # the folder was created and a figure written
    code, out, _ = run(capsys, "mpam", "curve", "--from-kpa", "100", "--to-kpa", "500",
                       "--points", "5", "--model", "tondu")
    assert code == 0 and "tondu model" in out and "500.0" in out


def test_stiffness_json_and_plot(capsys, tmp_path):
    need("plot")
    target = tmp_path / "fig8.png"
    code, out, _ = run(capsys, "mpam", "stiffness", "--length-mm", "45", "--pressure-kpa",
                       "758", "--points", "9", "--plot", str(target), "--json")
    assert code == 0
    data = json.loads(out)
    assert data["stiffness_n_per_mm"] > 0 and len(data["force_n"]) == 9
    assert data["paper_model_stiffness_n_per_mm"] == 0.94  # Fig. 8
    assert data["paper_measured_stiffness_n_per_mm"] == 0.63
    assert target.exists()


def test_design_file_and_length_override(capsys, tmp_path):
    path = tmp_path / "d.toml"
    save_design(PAPER_PROTOTYPE.replace(muscle=PAPER_PROTOTYPE.muscle.replace(length=60e-3)),
                path)
    _, out, _ = run(capsys, "mpam", "contraction", "--design", str(path), "--pressure-kpa",
                    "689.4", "--json")
    assert json.loads(out)["length_mm"] == pytest.approx(60.0)
    _, out, _ = run(capsys, "mpam", "contraction", "--design", str(path), "--length-mm", "40",
                    "--pressure-kpa", "689.4", "--json")
    assert json.loads(out)["length_mm"] == pytest.approx(40.0)


@pytest.mark.parametrize("argv, words", [
    (["contraction", "--pressure-kpa", "-5"], ["--pressure-kpa = -5 kPa", "[0, 827] kPa"]),
    (["contraction", "--pressure-kpa", "nan"], ["--pressure-kpa", "finite", "kPa"]),
    # the design's limit, as fk and the device (paper section 2: 120 psi)
    (["contraction", "--pressure-kpa", "1100"], ["--pressure-kpa = 1100 kPa", "[0, 827] kPa"]),
    (["contraction", "--pressure-kpa", "100", "--length-mm", "10"],
     ["--length-mm = 10 mm", "(10, inf) mm"]),
    (["contraction", "--pressure-kpa", "100", "--length-mm", "-3"], ["--length-mm = -3 mm"]),
    (["contraction", "--pressure-kpa", "100", "--model", "schulte"],
     ["unknown MPAM model 'schulte'", "improved, ideal, tondu, hocking"]),
    (["contraction", "--pressure-kpa", "100", "--force-n", "-1"], ["--force-n = -1 N"]),
    (["contraction", "--pressure-kpa", "abc"], ["--pressure-kpa", "invalid float"]),
    (["contraction"], ["--pressure-kpa"]),
    (["curve", "--points", "1"], ["--points = 1", "[2, 100000]"]),
    (["curve", "--from-kpa", "500", "--to-kpa", "100"], ["--to-kpa = 100 kPa", "above"]),
    (["curve", "--to-kpa", "inf"], ["--to-kpa", "finite"]),
    (["stiffness", "--max-force-n", "0"], ["--max-force-n = 0 N"]),
    (["stiffness", "--pressure-kpa", "2000"], ["--pressure-kpa = 2000 kPa"]),
    (["bogus"], ["invalid choice"]),
])
def test_bad_input_exit_2_one_line(capsys, argv, words):
    # argparse's own errors (unknown choice, not a number, missing flag) exit via
    # SystemExit(2); the handlers' InputError returns 2: both print one line on stderr.
    try:
        code = main(["mpam", *argv])
    except SystemExit as exc:
        code = exc.code
    err = capsys.readouterr().err
    assert code == 2
    assert err.count("\n") == 1 and "Traceback" not in err
    for w in words:
        assert w in err


def test_loaded_muscle_explains_phase_and_critical_pressure(capsys):
    # 1.69 N stretches the muscle at 50 kPa, and the load alone has closed the
    # tube-braid gap (the improved model's eq. (4) root is negative).
    code, out, _ = run(capsys, "mpam", "contraction", "--force-n", "1.69", "--pressure-kpa",
                       "50", "--design", "paper_scheme")
    assert code == 0
    assert "negative: the load stretches it" in out
    assert "contraction (tube pressed on the braid" in out
    assert "0 kPa (the load alone has closed the tube-braid gap)" in out
