"""``softcath calibrate`` and the data files: layouts, bad input, recordings, JSON tips.

Bad input is refused with exit status 2 and one line on stderr that names the
row, the column or the parameter (cli/_common.py's contract).
"""

from __future__ import annotations

import json
import os
from types import SimpleNamespace

import numpy as np
import pytest

from softcath import PAPER_PROTOTYPE
from softcath.calibrate import load_data
from softcath.calibrate.params import get_parameter, with_display_values
from softcath.cli import main
from softcath.design import load_design
from softcath.errors import InputError
from softcath.mpam import get_model
from support.extras import need

TRUE_THETA = 33.0  # deg, the synthetic muscle's braid angle (the preset's is 36, Fig. 6-8)


def _write_muscle_csv(path, rows=None, header="pressure_kpa,force_n,contraction_mm", seed=0):
    if rows is None:
        truth = with_display_values(PAPER_PROTOTYPE, [get_parameter("theta0")], [TRUE_THETA])
        p, f = np.meshgrid(np.linspace(150, 800, 6), [0.0, 0.8, 1.5])
        p, f = p.ravel(), f.ravel()
        c = np.asarray(get_model("tondu").contraction(truth.muscle, p * 1e3, f)) * 1e3
        c = c + np.random.default_rng(seed).normal(0.0, 0.02, c.size)
        rows = [f"{a:.3f},{b:.3f},{x:.5f}" for a, b, x in zip(p, f, c, strict=True)]
    path.write_text("# bench run, tondu synthetic\n" + header + "\n" + "\n".join(rows) + "\n")
    return path


def run(capsys, *args):
    code = main(list(args))
    out, err = capsys.readouterr()
    return code, out, err


def error_of(capsys, *args) -> str:
    code, out, err = run(capsys, *args)
    assert code == 2, (code, out, err)
    assert out == "" and err.count("\n") == 1 and "Traceback" not in err
    return err


# --------------------------------------------------------------------------- the command

def test_cli_fits_writes_design_and_plot(tmp_path, capsys):
    need("plot")
    data = _write_muscle_csv(tmp_path / "bench.csv")
    out = tmp_path / "mine.toml"
    plot = tmp_path / "fit.png"
    code, text, _ = run(capsys, "calibrate", "--data", str(data), "--fit", "theta0",
                        "--model", "tondu", "--out", str(out), "--plot", str(plot), "--json")
    assert code == 0
    d = json.loads(text)
    assert d["fit"] == ["braid_angle_deg"] and d["model"] == "tondu"
    (est,) = d["parameters"]
    assert est["ci_low"] <= TRUE_THETA <= est["ci_high"]
    assert d["rms_after_mm"] < d["rms_before_mm"]
    assert d["before"][0]["rows"] == 18 and set(d["after"][0]) >= {"rms_mm", "max_mm"}
    assert d["converged"] is True and d["dof"] == 17
    assert load_design(out).muscle.braid_angle == pytest.approx(np.radians(est["value"]))
    assert plot.stat().st_size > 10_000


def test_cli_table_for_people(tmp_path, capsys):
    data = _write_muscle_csv(tmp_path / "bench.csv")
    code, text, _ = run(capsys, "calibrate", "--data", str(data), "--fit", "theta0",
                        "--model", "tondu")
    assert code == 0
    assert "braid_angle_deg" in text and "95 % interval" in text and "RMS before" in text


def test_default_fit_for_loaded_muscle_data_includes_kappa(tmp_path, capsys):
    # E, gap and kappa are the defaults for MPAM data with loads (the improved model's).
    data = _write_muscle_csv(tmp_path / "bench.csv")
    code, text, err = run(capsys, "calibrate", "--data", str(data), "--model", "tondu",
                          "--json")
    # The Tondu model has no bladder modulus: the default fit is refused, by name.
    assert code == 2 and "bladder_modulus_mpa has no effect" in err


# --------------------------------------------------------------------------- bad input

def test_too_few_points(tmp_path, capsys):
    data = _write_muscle_csv(tmp_path / "few.csv", rows=["400,0,3.1", "600,0,5.2"])
    err = error_of(capsys, "calibrate", "--data", str(data), "--fit", "theta0", "--model",
                   "tondu")
    assert "too few" in err and "at least 3" in err
    data = _write_muscle_csv(tmp_path / "four.csv", rows=["400,0,3.1", "600,0,5.2",
                                                          "700,0,6", "800,0,6.5"])
    err = error_of(capsys, "calibrate", "--data", str(data), "--fit", "theta0,gap,phi",
                   "--model", "tondu")
    assert "too few to fit 3 parameter(s)" in err


def test_nan_and_empty_cells(tmp_path, capsys):
    data = _write_muscle_csv(tmp_path / "nan.csv", rows=["400,0,3.1", "600,0,nan", "800,0,6"])
    err = error_of(capsys, "calibrate", "--data", str(data), "--fit", "theta0")
    assert "column 'contraction_mm' is NaN" in err and "row 4" in err  # line 4 of the file
    data = _write_muscle_csv(tmp_path / "empty.csv", rows=["400,,3.1", "600,0,5", "800,0,6"])
    assert "is empty" in error_of(capsys, "calibrate", "--data", str(data), "--fit", "theta0")


@pytest.mark.parametrize("header, message", [
    ("pressure_psi,force_n,contraction_mm", "is in psi"),
    ("pressure_kpa,force_n,contraction_m", "is in m;"),
    ("pressure,force_n,contraction_mm", "does not say its unit"),
    ("pressure_kpa,force_kgf,contraction_mm", "is in kgf"),
    ("pressure_kpa,force_n", "cannot tell the layout"),
    ("pressure_kpa,force_n,contraction_mm,tip_x_mm", "mixes muscle columns"),
    ("pressure_r_kpa,pressure_g_kpa,tip_x_mm,tip_y_mm", "missing column(s) pressure_b_kpa"),
])
def test_wrong_columns_and_units(tmp_path, capsys, header, message):
    n = header.count(",") + 1
    rows = [",".join(["1"] * n)] * 5
    data = _write_muscle_csv(tmp_path / "bad.csv", rows=rows, header=header)
    assert message in error_of(capsys, "calibrate", "--data", str(data), "--fit", "theta0")


def test_values_in_the_wrong_unit(tmp_path, capsys):
    # Pressures in Pa: above the 1034 kPa transducer range (section 2).
    data = _write_muscle_csv(tmp_path / "pa.csv",
                             rows=["400000,0,3.1", "600000,0,5.2", "800000,0,6"])
    assert "were the pressures given in Pa or psi" in error_of(
        capsys, "calibrate", "--data", str(data), "--fit", "theta0")
    # Contractions in metres: a real MPAM contracts millimetres at 800 kPa (Fig. 3).
    data = _write_muscle_csv(tmp_path / "m.csv",
                             rows=["400,0,0.0031", "600,0,0.0052", "800,0,0.006"])
    assert "in metres" in error_of(capsys, "calibrate", "--data", str(data), "--fit",
                                   "theta0")
    # Tips in micrometres: farther from the base than the end-effector reaches.
    tips = tmp_path / "tips.csv"
    tips.write_text("pressure_r_kpa,pressure_g_kpa,pressure_b_kpa,tip_x_mm,tip_y_mm,tip_z_mm\n"
                    + "\n".join(f"{p},0,0,{p * 20},{-p * 30},44000" for p in (300, 500, 700))
                    + "\n")
    assert "farther than the end-effector can reach" in error_of(
        capsys, "calibrate", "--data", str(tips), "--fit", "a")


def test_negative_values(tmp_path, capsys):
    data = _write_muscle_csv(tmp_path / "neg.csv", rows=["400,-1,3.1", "600,0,5", "800,0,6"])
    assert "only takes tension" in error_of(capsys, "calibrate", "--data", str(data), "--fit",
                                            "theta0")


def test_unknown_and_unsuitable_fit_names(tmp_path, capsys):
    data = _write_muscle_csv(tmp_path / "bench.csv")
    err = error_of(capsys, "calibrate", "--data", str(data), "--fit", "E,stiffness")
    assert "unknown parameter 'stiffness' in --fit" in err and "kappa" in err
    err = error_of(capsys, "calibrate", "--data", str(data), "--fit", "gap,gap")
    assert "named twice" in err
    err = error_of(capsys, "calibrate", "--data", str(data), "--fit", "a", "--model", "tondu")
    assert "parameter of the end-effector" in err
    err = error_of(capsys, "calibrate", "--data", str(data), "--fit", "theta0", "--model",
                   "nonsense")
    assert "unknown MPAM model 'nonsense'" in err


def test_unwritable_output(tmp_path, capsys):
    data = _write_muscle_csv(tmp_path / "bench.csv")
    err = error_of(capsys, "calibrate", "--data", str(data), "--fit", "theta0",
                   "--out", str(tmp_path / "no" / "such" / "dir" / "x.toml"))
    assert "does not exist" in err
    err = error_of(capsys, "calibrate", "--data", str(data), "--fit", "theta0",
                   "--out", str(tmp_path))
    assert "is a directory" in err
    if os.geteuid() != 0:  # root writes anywhere; the check is for everyone else
        ro = tmp_path / "ro"
        ro.mkdir()
        ro.chmod(0o500)
        err = error_of(capsys, "calibrate", "--data", str(data), "--fit", "theta0",
                       "--out", str(ro / "x.toml"))
        assert "permission denied" in err


def test_missing_and_unknown_files(tmp_path, capsys):
    assert "does not exist" in error_of(capsys, "calibrate", "--data",
                                        str(tmp_path / "none.csv"), "--fit", "a")
    other = tmp_path / "data.xlsx"
    other.write_bytes(b"PK")
    assert "unknown kind '.xlsx'" in error_of(capsys, "calibrate", "--data", str(other),
                                              "--fit", "a")


# --------------------------------------------------------------------------- JSON and recordings

def test_json_tips_with_pressures(tmp_path):
    path = tmp_path / "tips.json"
    path.write_text(json.dumps({"measurements": [
        {"tip_mm": [10.0, -5.0, 40.0], "pressures_kpa": {"R": 600, "G": 0, "B": 0}},
        {"tip_mm": [1.0, 12.0, 41.0], "pressures_kpa": [0, 0, 700]},
        {"tip_mm": [-8.0, -7.0], "pressures_kpa": {"G": 650}},
    ]}))
    t = load_data(path)
    np.testing.assert_allclose(t.pressures[:, 0], [600e3, 0, 0])
    np.testing.assert_allclose(t.pressures[1], [0, 0, 700e3])
    np.testing.assert_allclose(t.tip[0], [10e-3, -5e-3, 40e-3])
    assert np.isnan(t.tip[2, 2]) and not t.has_z


def test_json_bad_entries(tmp_path):
    path = tmp_path / "tips.json"
    path.write_text(json.dumps([{"tip_m": [0.01, 0, 0.04], "pressures_kpa": [1, 0, 0]}]))
    with pytest.raises(InputError, match="'tip_mm' in millimetres"):
        load_data(path)
    path.write_text(json.dumps([{"tip_mm": [1, 0, 40], "pressure_psi": [1, 0, 0]}]))
    with pytest.raises(InputError, match="'pressures_kpa' in kPa"):
        load_data(path)
    path.write_text(json.dumps([{"tip_mm": [1, 0, 40], "time_s": 0.5}]))
    with pytest.raises(InputError, match="need a recording"):
        load_data(path)
    path.write_text("{not json")
    with pytest.raises(InputError, match="not valid JSON"):
        load_data(path)


def _recording(path):
    from softcath.store import Recorder

    with Recorder(path, design=PAPER_PROTOTYPE, rate_hz=50.0) as rec:
        for k in range(50):
            p = np.array([600e3 if k < 25 else 0.0, 0.0, 0.0 if k < 25 else 700e3])
            rec.record(SimpleNamespace(
                time_s=k * 0.02, stick=None, target_m=np.zeros(2), reached_m=np.zeros(2),
                clamped=False, sector=0, setpoints_pa=p, measured_pa=p + 1e3 * k,
                tip_m=np.array([0.01, 0.0, 0.04]), predicted_tip_m=None, backbone_m=None,
                estop=False, link_ok=True, flags=()))
        assert rec.flush()


def test_recording_joined_with_measured_tips(tmp_path):
    db = tmp_path / "run.sqlite"
    _recording(db)
    tips = tmp_path / "tips.json"
    tips.write_text(json.dumps([{"time_s": 0.101, "tip_mm": [9.0, -12.0, 38.0]},
                                {"time_s": 0.8, "tip_mm": [2.0, 11.0, 40.0]},
                                {"time_s": 0.95, "tip_mm": [2.5, 11.5, 40.0]}]))
    t = load_data(db, tips=tips)
    # Nearest steps: 0.101 s -> step 5 (0.10 s), 0.8 s -> step 40, 0.95 s -> step 47 or 48.
    np.testing.assert_allclose(t.pressures[0], [605e3, 5e3, 5e3])
    np.testing.assert_allclose(t.pressures[1], [40e3, 40e3, 740e3])
    np.testing.assert_allclose(t.tip[1], [2e-3, 11e-3, 40e-3])
    csv = tmp_path / "tips.csv"
    csv.write_text("time_s,tip_x_mm,tip_y_mm\n0.2,1,2\n0.4,3,4\n0.6,5,6\n")
    t2 = load_data(db, tips=csv)
    assert len(t2) == 3 and np.isnan(t2.tip[0, 2])


def test_recording_refusals(tmp_path):
    db = tmp_path / "run.sqlite"
    _recording(db)
    with pytest.raises(InputError, match="model's own forward kinematics"):
        load_data(db)
    tips = tmp_path / "tips.json"
    tips.write_text(json.dumps([{"time_s": 5.0, "tip_mm": [1, 2, 40]}]))
    with pytest.raises(InputError, match="from the nearest recorded step"):
        load_data(db, tips=tips)
    tips.write_text(json.dumps([{"tip_mm": [1, 2, 40]}]))
    with pytest.raises(InputError, match="needs a time_s"):
        load_data(db, tips=tips)
    with pytest.raises(InputError, match="joins measured tips with a recording"):
        load_data(tips, tips=tips)
