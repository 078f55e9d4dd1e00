"""The command's shared behaviour: --json, --design, exit statuses."""

import json
import subprocess
import sys

import pytest

from softcath.cli import main


def run(*args):
    proc = subprocess.run([sys.executable, "-m", "softcath.cli", *args],
                          capture_output=True, text=True, timeout=120)
    return proc.returncode, proc.stdout, proc.stderr


def test_design_json(capsys):
    assert main(["design", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["end_effector"]["segments"] == 15
    assert data["muscle"]["length_mm"] == 45.0


def test_design_save_and_load(tmp_path, capsys):
    path = tmp_path / "mine.toml"
    assert main(["design-save", str(path)]) == 0
    assert main(["design", "--design", str(path), "--json"]) == 0
    capsys.readouterr()


def test_missing_design_file_exit_2():
    code, out, err = run("design", "--design", "/nonexistent/d.toml")
    assert code == 2
    assert out == ""
    assert err.count("\n") == 1 and "cannot read design file" in err
    assert "Traceback" not in err


def test_unknown_command_exit_2():
    code, _, err = run("no-such-command")
    assert code == 2
    assert err.count("\n") == 1


def test_bench_unknown_group(capsys):
    assert main(["bench", "--only", "nothing"]) == 2
    assert "unknown benchmark group" in capsys.readouterr().err


@pytest.mark.parametrize("flag", ["--help"])
def test_help(flag):
    code, out, _ = run(flag)
    assert code == 0 and "softcath" in out


def test_bare_command_prints_help():
    code, out, err = run()
    assert code == 2 and out == ""
    assert "usage: softcath" in err and "workspace" in err and "reproduce" in err


@pytest.mark.parametrize("argv,suggestion", [
    (["fkk"], "did you mean 'fk'?"),
    (["wrokspace"], "did you mean 'workspace'?"),
    (["fk", "--method", "fsat"], "did you mean 'fast'?"),
])
def test_typo_suggests_the_closest_choice(capsys, argv, suggestion):
    with pytest.raises(SystemExit) as info:
        main(argv)
    err = capsys.readouterr().err
    assert info.value.code == 2 and err.count("\n") == 1 and suggestion in err


def test_no_suggestion_for_a_far_miss(capsys):
    with pytest.raises(SystemExit):
        main(["xyz"])
    assert "did you mean" not in capsys.readouterr().err


def test_pressure_in_pa_gets_a_hint(capsys):
    assert main(["fk", "--pressure-kpa", "R=100000"]) == 2
    err = capsys.readouterr().err
    assert "--pressure-kpa R = 100000 kPa" in err and "[0, 827] kPa" in err
    assert "did you give Pa? 100000 Pa is 100 kPa" in err
    # Just above the limit is not a unit slip.
    assert main(["fk", "--pressure-kpa", "R=900"]) == 2
    assert "did you give" not in capsys.readouterr().err


def test_repeated_muscle_refused(capsys):
    assert main(["fk", "--pressure-kpa", "R=100", "--pressure-kpa", "r=200"]) == 2
    err = capsys.readouterr().err
    assert "gives R twice (100 and 200 kPa)" in err


def test_a_missing_command_module_fails_loudly(monkeypatch):
    # A command group that cannot be imported is a broken install: softcath says so
    # instead of quietly offering fewer commands.
    import softcath.cli as cli

    monkeypatch.setattr(cli, "COMMAND_MODULES", [*cli.COMMAND_MODULES, "softcath.cli.nope_cmd"])
    with pytest.raises(ModuleNotFoundError, match="softcath.cli.nope_cmd"):
        cli.build_parser()
