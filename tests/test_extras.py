"""Missing extras are named before work starts; the packaged firmware says what it needs.

The full check of a core-only install from the wheel is scripts/check-wheel.sh
(run by .ci/run); these tests hold the same messages on the development install
by making an extra look absent.
"""

from __future__ import annotations

import importlib.util

import pytest

from softcath import extras
from softcath.cli import main
from softcath.cli._common import missing_extra_message
from softcath.errors import BackendError
from softcath.hardware import firmware


@pytest.fixture
def without(monkeypatch):
    """Make the named top-level imports look uninstalled to softcath.extras."""
    hidden: set[str] = set()
    real = importlib.util.find_spec

    def find_spec(name, *a, **k):
        return None if name in hidden else real(name, *a, **k)

    monkeypatch.setattr(extras.importlib.util, "find_spec", find_spec)
    return hidden.update


def test_require_names_the_extra(without):
    without({"pyarrow"})
    with pytest.raises(ModuleNotFoundError) as info:
        extras.require("sweep", "pyarrow", what="writing a .parquet sweep")
    assert str(info.value) == ("writing a .parquet sweep needs the optional package 'pyarrow'; "
                               "install it with pip install 'softcath[sweep]'")
    extras.require("sweep", "numpy")  # present: no error


def test_plain_module_error_maps_to_its_extra():
    assert "softcath[sweep]" in missing_extra_message(ModuleNotFoundError(name="pyarrow.parquet"))
    assert "softcath[hardware]" in missing_extra_message(ModuleNotFoundError(name="serial"))
    assert "softcath[all]" in missing_extra_message(ModuleNotFoundError(name="unknown_pkg"))


def test_plot_without_matplotlib_refused_before_work(without, tmp_path, capsys, monkeypatch):
    without({"matplotlib"})
    import softcath.cli.kinematics_cmd as kc

    def must_not_run(*a, **k):
        raise AssertionError("the forward kinematics ran before the extra was checked")

    monkeypatch.setattr(kc, "_fk", must_not_run)
    code = main(["fk", "--pressure-kpa", "R=689.4", "--plot", str(tmp_path / "p.png")])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1
    assert "--plot needs the optional package 'matplotlib'" in err and "softcath[plot]" in err


def test_sweep_parquet_without_pyarrow_refused_before_work(without, tmp_path, capsys):
    without({"pyarrow"})
    out = tmp_path / "s.parquet"
    code = main(["sweep", "--grid", "braid_angle_deg=25:45:3", "--out", str(out),
                 "--no-progress"])
    err = capsys.readouterr().err
    assert code == 2 and "softcath[sweep]" in err and "designs" not in err
    assert not out.exists()


def test_installed_firmware_without_toolchain_says_what_to_install(tmp_path, monkeypatch):
    packaged = tmp_path / "_firmware" / "firmware"
    packaged.mkdir(parents=True)
    (packaged / "Makefile").write_text("all:\n")
    monkeypatch.setattr(firmware, "is_checkout", lambda: False)
    monkeypatch.setattr(firmware, "_PACKAGED_FIRMWARE", packaged)
    monkeypatch.setattr(firmware, "_BUILT", False)
    monkeypatch.delenv("SOFTCATH_FIRMWARE_DIR", raising=False)
    monkeypatch.setenv("SOFTCATH_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setattr(firmware.shutil, "which", lambda tool: None)
    assert firmware.firmware_dir() == packaged
    assert firmware.build_dir().parent == tmp_path / "cache"
    with pytest.raises(BackendError) as info:
        firmware.ensure_built()
    msg = str(info.value)
    assert str(packaged) in msg and "gcc-avr" in msg and "make -C firmware" not in msg


def test_reproduce_without_matplotlib_refused_before_work(without, tmp_path, capsys):
    without({"matplotlib"})
    code = main(["reproduce", "--quick", "--out", str(tmp_path / "r")])
    err = capsys.readouterr().err
    assert code == 2 and "softcath reproduce needs" in err and "softcath[plot]" in err
    assert "reproduce: " not in err  # no section was started
    assert not (tmp_path / "r").exists()
