"""``softcath reproduce``: the report builds, holds every figure, and computes every number.

The report is built once on the quick setting (coarser grids; the full
setting is the command's default and is exercised by hand, docs/reproduction.md).
"Computed, not typed in" is checked two ways: the report's numbers equal the
library's for the same case, and a design with another offset changes them
while the paper's column stays put.
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pytest

from softcath import PAPER_PROTOTYPE
from softcath.cli import main
from softcath.errors import InputError
from softcath.paper import CONDITIONS
from softcath.report import PAPER, Settings, build_report
from support.extras import need

FIGURES = ("mpam_40mm.png", "mpam_60mm.png", "mpam_45mm.png", "fig08_stiffness.png",
           "table1_iteration.png", "fig15_pose.png", "fig16_pose.png", "fig17_pose.png",
           "fig18_pose.png", "fig20_deflection.png", "fig20_21_workspace.png",
           "fig26_line.png", "fig27_circle.png")

# Coarser than QUICK for the second build: only the numbers' dependence is checked there.
TINY = Settings(curve_points=12, workspace_samples=6, line_points=5, circle_points=6,
                survey_directions=6, survey_rings=2, timing_min_s=0.005)


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    need("plot")
    return build_report(PAPER_PROTOTYPE, tmp_path_factory.mktemp("report"), quick=True)


def test_every_figure_is_written_and_on_the_page(report):
    names = {p.name for p in report.figures}
    assert set(FIGURES) <= names
    page = report.html_path.read_text()
    for name in FIGURES:
        path = report.out_dir / name
        assert path.stat().st_size > 5_000, name
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert f"src='{name}'" in page
    linked = re.findall(r"<img src='([^']+)'", page)
    assert all((report.out_dir / name).is_file() for name in linked)


def test_every_paper_number_is_compared_or_listed(report):
    compared = {c.key for c in report.comparisons}
    timed = {t.key.rsplit(".", 1)[0] for t in report.timings}
    for key, value in PAPER.items():
        if not value.reproducible:
            assert value in report.not_reproducible, key
        elif key.startswith("time."):
            assert key in timed, key
        else:
            assert key in compared, key
    page = report.html_path.read_text()
    for c in report.comparisons:
        assert c.label.replace("'", "&#x27;") in page
        if c.paper is not None:
            assert c.paper == PAPER[c.key].value  # the paper column is the table's
    for v in report.not_reproducible:
        assert v.label in page


def test_numbers_equal_the_library_for_the_same_case(report):
    from softcath.kinematics import planar_profile, solve_equilibrium, solve_pose
    from softcath.kinematics.equilibrium import default_contraction

    contraction = default_contraction(PAPER_PROTOTYPE, "fast", report.model)
    p100 = CONDITIONS["p_100psi"].value * 1e3
    e = solve_equilibrium(PAPER_PROTOTYPE, p100, contraction)
    assert report.comparison("table1.1.deflection").softcath == pytest.approx(
        e.iterations[0].deflection_m * 1e3, rel=1e-12)
    assert report.comparison("table1.final.force").softcath == pytest.approx(e.force_n,
                                                                             rel=1e-12)
    prof = planar_profile(15, 0.045, PAPER_PROTOTYPE.muscle_offset, 37.4e-3)
    assert report.comparison("fk.geometry_first").softcath == pytest.approx(
        math.hypot(prof.tip[0], prof.tip[1] - 0.045) * 1e3, rel=1e-12)
    pose = solve_pose(PAPER_PROTOTYPE, [413e3, p100, 0.0], contraction=contraction)
    assert report.comparison("fig18.angle").softcath == pytest.approx(
        math.degrees(float(pose.bending_plane_angle_to_j_rad)), rel=1e-12)


def test_timings_against_the_paper(report):
    by_key = {t.key: t for t in report.timings}
    assert by_key["time.mpam.point"].paper_s == PAPER["time.mpam"].value
    assert by_key["time.fk.fast"].paper_s == PAPER["time.fk"].value
    for t in report.timings:
        assert 0 < t.softcath_s < 10 and t.speedup == pytest.approx(t.paper_s / t.softcath_s)
    # The paper's own method (SLSQP per segment) is slower than softcath's closed form.
    assert by_key["time.fk.slsqp"].softcath_s > by_key["time.fk.fast"].softcath_s


def test_another_design_changes_softcath_numbers_not_the_papers(report, tmp_path):
    other = PAPER_PROTOTYPE.replace(muscle_offset=4.0e-3)
    rep2 = build_report(other, tmp_path, settings=TINY)
    for key in ("table1.1.deflection", "fk.geometry_first", "fig18.angle", "ws.tip_force",
                "table1.final.contraction"):
        a, b = report.comparison(key), rep2.comparison(key)
        assert a.paper == b.paper
        assert a.softcath != pytest.approx(b.softcath, rel=1e-6), key
    # The MPAM bench figures do not depend on the offset: same numbers.
    for key in ("mpam.free_contraction", "mpam.stiffness_model"):
        assert report.comparison(key).softcath == rep2.comparison(key).softcath


def test_command_json_and_bad_out(tmp_path, capsys):
    need("plot")
    out = tmp_path / "r"
    code = main(["reproduce", "--out", str(out), "--quick", "--json"])
    captured = capsys.readouterr()
    assert code == 0
    d = json.loads(captured.out)
    assert Path(d["html"]).is_file() and len(d["figures"]) == len(FIGURES)
    assert d["quick"] is True and d["elapsed_s"] > 0
    keys = {c["key"] for c in d["comparisons"]}
    assert {"table1.1.deflection", "ws.max_radial", "ik.far_angle"} <= keys
    assert all(c["difference"] is None or np.isfinite(c["difference"])
               for c in d["comparisons"])
    assert "reproduce: Table 1" in captured.err  # progress on stderr
    a_file = tmp_path / "file.txt"
    a_file.write_text("x")
    code = main(["reproduce", "--out", str(a_file), "--quick"])
    captured = capsys.readouterr()
    assert code == 2 and "is a file" in captured.err and captured.err.count("\n") == 1
    with pytest.raises(InputError, match="unknown MPAM model"):
        build_report(PAPER_PROTOTYPE, tmp_path / "x", model="nope", settings=TINY)
