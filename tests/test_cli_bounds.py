"""Inputs that once exhausted memory or ended in a traceback: each is one line, exit 2."""

import os
import stat

import pytest

from softcath.cli import main
from softcath.design import MAX_SEGMENTS, PAPER_PROTOTYPE
from softcath.errors import InputError
from softcath.kinematics.workspace import MAX_SAMPLES


def _one_line_error(capsys, argv, *words):
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse refuses a flag while reading the command line
        code = exc.code
    assert code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1, err
    assert "Traceback" not in err
    for w in words:
        assert w in err, err
    return err


def test_fk_segments_bounded(capsys):
    # 10^8 segments once allocated until the process died.
    _one_line_error(capsys, ["fk", "--pressure-kpa", "R=600", "--segments", "100000000"],
                    "segments", str(MAX_SEGMENTS))


def test_design_segments_bounded(tmp_path, capsys):
    path = tmp_path / "big.toml"
    assert main(["design-save", str(path)]) == 0
    text = path.read_text(encoding="utf-8")
    path.write_text(text.replace("segments = 15", "segments = 100000000"), encoding="utf-8")
    assert "segments = 100000000" in path.read_text(encoding="utf-8")
    _one_line_error(capsys, ["fk", "--design", str(path), "--pressure-kpa", "R=600"],
                    "segments", str(MAX_SEGMENTS))
    with pytest.raises(InputError, match="segments"):
        PAPER_PROTOTYPE.replace(segments=MAX_SEGMENTS + 1)


def test_workspace_samples_bounded(capsys):
    _one_line_error(capsys, ["workspace", "--samples", "1000000000"], "samples",
                    str(MAX_SAMPLES))


def test_design_not_utf8(tmp_path, capsys):
    path = tmp_path / "latin1.toml"
    path.write_bytes(b'name = "\xff\xfe"\n')
    _one_line_error(capsys, ["design", "--design", str(path)], "UTF-8", str(path))


@pytest.mark.parametrize("kind", ["folder", "missing-folder"])
def test_design_save_bad_path(tmp_path, capsys, kind):
    target = tmp_path if kind == "folder" else tmp_path / "nope" / "d.toml"
    _one_line_error(capsys, ["design-save", str(target)], str(target))


def test_design_save_unwritable(tmp_path, capsys):
    if os.geteuid() == 0:
        # root writes through a 0500 folder; a file inside /proc cannot be created by anyone.
        target = "/proc/softcath-design.toml"
    else:
        locked = tmp_path / "locked"
        locked.mkdir(mode=0o500)
        target = str(locked / "d.toml")
    _one_line_error(capsys, ["design-save", target], "cannot write")


def test_design_save_is_not_world_readable(tmp_path, capsys):
    path = tmp_path / "mine.toml"
    old = os.umask(0o022)
    try:
        assert main(["design-save", str(path)]) == 0
    finally:
        os.umask(old)
    capsys.readouterr()
    assert stat.S_IMODE(path.stat().st_mode) == 0o640


def test_plot_folder_refused_before_work(tmp_path, capsys):
    _one_line_error(capsys, ["fk", "--pressure-kpa", "R=600", "--plot", str(tmp_path)],
                    "folder")
    assert list(tmp_path.iterdir()) == []


def test_plot_without_suffix_reports_the_file_written(tmp_path, capsys):
    pytest.importorskip("matplotlib")
    stem = tmp_path / "pose"
    assert main(["fk", "--pressure-kpa", "R=600", "--plot", str(stem), "--json"]) == 0
    import json

    data = json.loads(capsys.readouterr().out)
    assert data["plot"] == str(stem) + ".png"
    assert (tmp_path / "pose.png").is_file()
    assert not stem.exists()


def test_plot_unknown_format(tmp_path, capsys):
    _one_line_error(capsys, ["fk", "--pressure-kpa", "R=600", "--plot",
                             str(tmp_path / "pose.jpeg")], ".jpeg")
