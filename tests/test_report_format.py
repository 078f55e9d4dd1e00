"""How the report reads: long per-point tables folded, figures two a row, the paper's
stated tip deflection on Fig. 15, and the terminal table's wrapped labels and units."""

from __future__ import annotations

import re

import pytest

from softcath import PAPER_PROTOTYPE
from softcath.cli._common import format_columns
from softcath.report import PAPER, Settings, build_report
from support.extras import need

TINY = Settings(curve_points=12, workspace_samples=6, line_points=5, circle_points=9,
                survey_directions=6, survey_rings=2, timing_min_s=0.005)


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    need("plot")
    import softcath.kinematics.plot as kp

    calls = []
    real = kp.plot_pose

    def spy(design, pose, path, *args, **kw):
        calls.append((path.name, args, kw))
        return real(design, pose, path, *args, **kw)

    mp = pytest.MonkeyPatch()
    mp.setattr(kp, "plot_pose", spy)
    try:
        rep = build_report(PAPER_PROTOTYPE, tmp_path_factory.mktemp("report"), settings=TINY)
    finally:
        mp.undo()
    return rep, calls


def test_long_tables_are_folded(built):
    from softcath.report.html import FOLD_ROWS

    rep, _ = built
    page = rep.html_path.read_text()
    # every plain table outside a <details> is short; the long ones are folded
    unfolded = re.sub(r"<details>.*?</details>", "", page, flags=re.S)
    for table in re.findall(r"<table><caption>.*?</table>", unfolded, flags=re.S):
        assert table.count("<tr>") - 1 <= FOLD_ROWS, table[:80]
    assert page.count("<details>") >= 2  # the design's tables at least
    assert "<div class='figs'>" in page


def test_fig15_shows_the_papers_tip_deflection(built):
    rep, calls = built
    by_name = {name: args for name, args, _ in calls}
    # Table 1's converged row: 20.4 mm (section 4.1, Fig. 15)
    assert by_name["fig15_pose.png"][0] == PAPER["table1.final.deflection"].value == 20.4
    assert by_name["fig16_pose.png"][0] is None  # the paper states none for Fig. 16-18
    page = rep.html_path.read_text()
    assert "the paper states no tip deflection for it" in page


def test_terminal_table_wraps_words_and_has_units():
    label = "steps to converge (|F* - F| below the 1e-6 mm tolerance in deflection)"
    text = format_columns(("what", "unit", "paper", "softcath"),
                          [(label, "-", "-", "4"), ("tip deflection", "mm", "20.4", "20.01")],
                          right=(2, 3), wrap={0: 30})
    lines = text.splitlines()
    assert lines[0].split() == ["what", "unit", "paper", "softcath"]
    words = " ".join(line[:30] for line in lines[1:]).split()
    for w in label.split():
        assert w in words  # no word cut in two
    assert max(len(line[:31].rstrip()) for line in lines) <= 30
    assert "mm" in lines[-1] and lines[-1].rstrip().endswith("20.01")
