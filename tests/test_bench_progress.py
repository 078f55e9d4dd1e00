"""``softcath bench`` says up front how long it will take and reports each group."""

from __future__ import annotations

import json

from softcath import bench
from softcath.cli import main


def fake_group() -> dict:
    return {"fake_figure_us": 1.0}


def test_estimate_up_front_then_one_line_per_group(monkeypatch, tmp_path, capsys):
    monkeypatch.setenv("SOFTCATH_CACHE_DIR", str(tmp_path))
    monkeypatch.setattr(bench, "BENCHMARKS", {"one": f"{__name__}:fake_group",
                                              "two": f"{__name__}:fake_group"})
    import softcath.cli.bench_cmd as bc

    monkeypatch.setattr(bc, "BENCHMARKS", bench.BENCHMARKS)
    monkeypatch.setattr(bench, "TYPICAL_S", {"one": 30.0, "two": 150.0})
    assert main(["bench", "--json"]) == 0
    out, err = capsys.readouterr()
    lines = err.splitlines()
    # 30 s + 150 s: the estimate before any work, and the hint to run fewer
    assert lines[0] == ("bench: 2 groups (one, two), about 3.0 min on this machine; "
                        "--only GROUP,... runs fewer")
    assert lines[1] == "bench: [1/2] one (about 30 s)..."
    assert lines[2].startswith("bench:       one took ")
    assert lines[3] == "bench: [2/2] two (about 2.5 min)..."
    assert json.loads(out)["fake_figure_us"] == 1.0
    # the next estimate is this run's time
    times = json.loads((tmp_path / "bench-times.json").read_text())
    assert set(times) == {"one", "two"} and bench.group_estimates()["two"] == times["two"]


def test_a_group_without_an_estimate_runs_and_says_so(monkeypatch, tmp_path, capsys):
    # A group added to BENCHMARKS without a typical time once ended in a KeyError.
    monkeypatch.setenv("SOFTCATH_CACHE_DIR", str(tmp_path))
    monkeypatch.setattr(bench, "BENCHMARKS", {"one": f"{__name__}:fake_group",
                                              "new": f"{__name__}:fake_group"})
    import softcath.cli.bench_cmd as bc

    monkeypatch.setattr(bc, "BENCHMARKS", bench.BENCHMARKS)
    monkeypatch.setattr(bench, "TYPICAL_S", {"one": 30.0})
    assert main(["bench", "--json", "--only", "new,one"]) == 0
    out, err = capsys.readouterr()
    lines = err.splitlines()
    assert lines[0] == ("bench: 2 groups (one, new), about 30 s plus new (no estimate yet) "
                        "on this machine")
    assert "bench: [2/2] new (no estimate yet)..." in lines
    assert json.loads(out)["fake_figure_us"] == 1.0


def test_every_shipped_group_has_a_typical_time():
    assert set(bench.TYPICAL_S) == set(bench.BENCHMARKS)
