"""Stated figures as calibration data (tip figures on the rod model) and a fit with known truth."""

import math
from importlib import resources

import numpy as np
import pytest

from softcath.calibrate import calibrate, load_data
from softcath.calibrate.figures import Figure, FigureTable, load_figures, predict_figure
from softcath.design import PAPER_SCHEME
from softcath.errors import InputError
from softcath.mpam import get_model

LAW = get_model("braid-energy")
DESIGN = PAPER_SCHEME.replace(
    muscle_offset=3.2e-3,
    muscle=PAPER_SCHEME.muscle.replace(bladder_modulus=0.6e6, initial_gap=0.03e-3,
                                       braid_friction=0.0, law="braid-energy"))


def _paper_figures_path():
    return resources.files("softcath").joinpath("data", "calibration", "paper_figures.toml")


def test_paper_figures_file():
    table = load_figures(_paper_figures_path())
    assert "THE PAPER'S STATED FIGURES" in _paper_figures_path().read_text()
    kinds = [f.kind for f in table.figures]
    assert kinds == ["free_contraction", "free_contraction", "stiffness",
                     "bending_deflection", "tip_deflection"]
    # Section 4.1 (7.6 mm), section 3 (20 % of 45 mm), Fig. 8 (0.63 N/mm),
    # section 4 (0.1 N -> 15 mm), Fig. 15 (20.4 mm at R 689.4 kPa).
    assert [f.value for f in table.figures] == [7.6, 9.0, 0.63, 15.0, 20.4]
    assert all(f.source and f.sigma > 0 for f in table.figures)
    assert table.kinematic


def test_bending_figure_is_the_cantilever_closed_form():
    # Section 4: EI = F L^3 / 3 d over the 50 mm end-effector, so 0.1 N gives 15 mm back.
    fig = Figure("bending_deflection", 15.0, 1.5, "section 4", force_n=0.1)
    assert predict_figure(PAPER_SCHEME, fig, LAW) == pytest.approx(15.0, rel=1e-12)


def test_fit_recovers_known_truth(tmp_path):
    # Synthetic truth: figures made by the model at known E, a, EI, fitted from elsewhere.
    truth = DESIGN.replace(muscle_offset=3.0e-3, flexural_rigidity=250e-6,
                           muscle=DESIGN.muscle.replace(bladder_modulus=0.8e6))
    figs = [Figure("free_contraction", 0.0, 0.3, "synthetic", pressure_kpa=689.4),
            Figure("free_contraction", 0.0, 0.3, "synthetic", pressure_kpa=413.0),
            Figure("bending_deflection", 0.0, 1.0, "synthetic", force_n=0.1),
            Figure("tip_deflection", 0.0, 1.0, "synthetic", pressures_kpa=(689.4, 0.0, 0.0))]
    figs = [Figure(f.kind, predict_figure(truth, f, LAW), f.sigma, f.source, f.pressure_kpa,
                   f.force_n, f.pressures_kpa) for f in figs]
    res = calibrate(DESIGN, [FigureTable("synthetic", tuple(figs))], "E,a,EI")
    assert res.converged and res.model == "braid-energy"
    assert res.estimate("E").value == pytest.approx(0.8, rel=1e-4)
    assert res.estimate("a").value == pytest.approx(3.0, rel=1e-4)
    assert res.estimate("EI").value == pytest.approx(250.0, rel=1e-4)
    assert res.after[0].unit == "sigma" and res.after[0].rms_mm < 1e-4
    for name, true in (("E", 0.8), ("a", 3.0), ("EI", 250.0)):
        assert res.estimate(name).contains(true)


def test_figures_refused_with_tables_and_when_too_few(tmp_path):
    table = load_figures(_paper_figures_path())
    csv = tmp_path / "bench.csv"
    csv.write_text("pressure_kpa,contraction_mm\n200,1\n400,4\n600,6\n")
    with pytest.raises(InputError, match="fitted on their own"):
        calibrate(DESIGN, [table, load_data(csv)], "E")
    few = FigureTable("x", table.figures[:2])
    with pytest.raises(InputError, match="cannot fit 3 parameter"):
        calibrate(DESIGN, [few], "E,gap,phi")
    with pytest.raises(InputError, match="muscle_offset_mm is a parameter of the end-effector"):
        calibrate(DESIGN, [few], "a")


def test_bad_figure_files(tmp_path):
    bad = tmp_path / "f.toml"
    bad.write_text('[[figure]]\nkind = "speed"\nvalue = 1\nsigma = 1\nsource = "x"\n')
    with pytest.raises(InputError, match="unknown kind 'speed'"):
        load_figures(bad)
    bad.write_text('[[figure]]\nkind = "stiffness"\nvalue = 1\nsigma = 0\nsource = "x"\n'
                   'pressure_kpa = 758\n')
    with pytest.raises(InputError, match="sigma = 0 must be above 0"):
        load_figures(bad)
    bad.write_text('[[figure]]\nkind = "stiffness"\nvalue = 1\nsigma = 1\nsource = "x"\n'
                   'pressure_kpa = 758000\n')
    with pytest.raises(InputError, match="Pa or psi"):
        load_figures(bad)


def test_shipped_examples_through_the_command(capsys):
    import json

    from softcath.cli import main

    # docs/calibration.md's first command, as written: the synthetic bench set made
    # by the braid-energy law at E = 0.8 MPa, gap = 0.02 mm (its header says so).
    assert main(["calibrate", "--data", "bench-synthetic", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["model"] == "braid-energy" and data["fit"] == ["bladder_modulus_mpa",
                                                                "initial_gap_mm"]
    est = {p["name"]: p for p in data["parameters"]}
    assert est["bladder_modulus_mpa"]["ci_low"] <= 0.8 <= est["bladder_modulus_mpa"]["ci_high"]
    assert est["initial_gap_mm"]["ci_low"] <= 0.02 <= est["initial_gap_mm"]["ci_high"]
    from softcath.calibrate.data import example_path

    assert "KNOWN TRUTH" in example_path("bench-synthetic").read_text()


def test_kappa_at_its_bound_is_infinite_and_said_in_n_per_mm(tmp_path):
    # Loaded bench rows made by the section 3.1 model without frustum growth
    # (kappa = inf): the fit of 1/kappa ends at 0 and kappa is reported as inf,
    # the warning in N/mm like the table.
    law = get_model("improved")
    m = PAPER_SCHEME.muscle
    p = np.repeat([300e3, 500e3, 689.4e3, 827e3], 3)
    f = np.tile([0.0, 0.5, 1.0], 4)
    c = law.contraction(m, p, f) * 1e3
    csv = tmp_path / "loaded.csv"
    csv.write_text("pressure_kpa,force_n,contraction_mm\n" + "\n".join(
        f"{a / 1e3:g},{b:g},{x:.6f}" for a, b, x in zip(p, f, c, strict=True)) + "\n")
    res = calibrate(PAPER_SCHEME, [load_data(csv)], "gap,kappa", model="improved")
    k = res.estimate("kappa")
    assert k.value == math.inf
    assert any("frustum_growth_n_per_mm" in w and "N/mm" in w for w in res.warnings)


def test_held_out_table_rows():
    from softcath.report.heldout import held_out_table

    rows = {r.key: r for r in held_out_table()}
    fitted = [r for r in rows.values() if r.fitted]
    assert len(fitted) == 5 and len(rows) == 13
    # The paper's scheme takes EI from the bending test itself (section 4): 15 mm back.
    bend = next(r for r in fitted if r.key.endswith("bending_deflection"))
    assert bend.paper_scheme == pytest.approx(15.0, rel=1e-9)
    # Held out, with the paper's values from softcath.paper (section 5.3: 0.2 N).
    assert rows["ws.tip_force"].paper == 0.2 and not rows["ws.tip_force"].fitted
    assert rows["fig18.angle"].paper == 13.3
    # The working range's low end (abstract: 137-827 kPa). The paper's scheme (its
    # improved MPAM model, critical pressure 130 kPa without load) starts above it;
    # the rod's braid-energy law (critical pressure 53 kPa) starts far below: held out,
    # and missed (docs/reproduction.md).
    low = rows["mpam.working_low"]
    assert low.paper == 137.0 and not low.fitted
    assert 130.0 < low.paper_scheme < 200.0
    assert 53.0 < low.rod < 100.0
    for r in rows.values():
        assert math.isfinite(r.rod) and math.isfinite(r.paper_scheme) and r.source
