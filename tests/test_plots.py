"""What the figures show: boxes that fit the pose, legends that hide nothing, labelled
axes, a transient that fills its axis. Each figure is caught before it is written."""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("matplotlib")

from softcath import PAPER_PROTOTYPE  # noqa: E402
from softcath.cli import main  # noqa: E402


@pytest.fixture
def caught(monkeypatch):
    """Figures handed to save_figure by the named modules, drawn but not written."""
    figs = []

    def grab(module):
        def save(fig, path, dpi=110):
            fig.canvas.draw()
            figs.append(fig)
            return path
        monkeypatch.setattr(module, "save_figure", save)
    return figs, grab


def _below(legend, ax) -> bool:
    r = legend.get_window_extent()
    return r.y1 <= ax.get_window_extent().y0


def test_pose_box_fits_the_bend(caught, tmp_path):
    import softcath.kinematics.plot as kp

    figs, grab = caught
    grab(kp)
    assert main(["fk", "--pressure-kpa", "R=689.4", "--plot", str(tmp_path / "p.png")]) == 0
    ax3 = figs[0].axes[0]
    # The tip bends ~20 mm (Fig. 15: 689.4 kPa on R); a box of +-45 mm would make it a twitch.
    for lo, hi in (ax3.get_xlim(), ax3.get_ylim()):
        assert 20 <= hi - lo < 45
    assert figs[0].legends and not ax3.get_legend()  # one legend, under both views


def test_workspace_colour_bar_and_legend_outside(caught, tmp_path):
    import softcath.kinematics.plot as kp

    figs, grab = caught
    grab(kp)
    assert main(["workspace", "--samples", "12", "--plot", str(tmp_path / "w.png")]) == 0
    fig = figs[0]
    labels = [a.get_ylabel() for a in fig.axes]
    assert "tip deflection (mm)" in labels  # the colour bar
    front = fig.axes[1]
    assert _below(front.get_legend(), front)


def test_trace_legend_leaves_the_hexagon_free(caught, tmp_path):
    import softcath.inverse.trajectory as tj

    figs, grab = caught
    grab(tj)
    assert main(["trace", "circle", "--points", "12", "--plot", str(tmp_path / "c.png")]) == 0
    ax = figs[0].axes[0]
    assert _below(ax.get_legend(), ax)


def test_step_transient_fills_its_axis(caught, tmp_path, capsys):
    import softcath.cli.hil_cmd as hc

    figs, grab = caught
    grab(hc)
    assert main(["hil", "step", "--backend", "sim", "--duration-ms", "3000", "--json",
                 "--plot", str(tmp_path / "s.png")]) == 0
    settle_ms = json.loads(capsys.readouterr().out)["settling_time_ms"]
    zoom, whole = figs[0].axes[:2]
    # the left panel spans three settling times; the right one the whole 3 s record
    assert zoom.get_xlim()[1] == pytest.approx(3 * settle_ms)
    assert whole.get_xlim()[1] > 2500 > 3 * settle_ms


def test_vision_side_views_have_axis_labels(caught, tmp_path):
    pytest.importorskip("cv2")
    import softcath.vision.compare as vc
    from softcath.vision import example_data_dir

    figs, grab = caught
    grab(vc)
    d = example_data_dir()
    assert main(["vision", "compare", "--cameras", str(d / "cameras.json"),
                 "--left", str(d / "fig15_R689" / "left.png"),
                 "--right", str(d / "fig15_R689" / "right.png"),
                 "--pressure-kpa", "R=689.4", "--plot", str(tmp_path / "f.png")]) == 0
    views = figs[0].axes[1:4]
    assert [(a.get_xlabel(), a.get_ylabel()) for a in views] == [
        ("x (mm)", "y (mm)"), ("x (mm)", "z (mm)"), ("y (mm)", "z (mm)")]
    span = np.diff(figs[0].axes[0].get_xlim())[0]
    assert span < 2 * PAPER_PROTOTYPE.backbone_length * 1e3
