"""Every script in examples/ runs headless as a newcomer would run it, and prints what it says.

Each example is run as a subprocess with this interpreter, its output folder
in a temporary directory. The subprocess timeout only guards against a hang;
it is not a speed check.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from softcath.design import load_design
from support.extras import need

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
HANG_GUARD_S = 120


@pytest.fixture(scope="module")
def cache_dir(tmp_path_factory) -> Path:
    # One table cache for the module: the IK tables are built once (about a
    # second) and not read from or written to the user's own cache.
    return tmp_path_factory.mktemp("softcath-cache")


def run_example(name: str, tmp_path: Path, cache: Path, *args: str,
                env: dict[str, str] | None = None) -> str:
    full_env = {**os.environ, "SOFTCATH_CACHE_DIR": str(cache), "MPLBACKEND": "Agg",
                **(env or {})}
    proc = subprocess.run([sys.executable, str(EXAMPLES / name), *args], cwd=tmp_path,
                          env=full_env, capture_output=True, text=True, timeout=HANG_GUARD_S)
    assert proc.returncode == 0, f"{name} failed:\n{proc.stdout}\n{proc.stderr}"
    return proc.stdout


def test_every_example_is_tested():
    scripts = sorted(p.name for p in EXAMPLES.glob("*.py"))
    tested = sorted(n for n in globals() if n.startswith("test_0"))
    assert len(scripts) == len(tested) == 5, (scripts, tested)
    for script in scripts:
        assert script in (EXAMPLES / "README.md").read_text(), f"{script} not in the README"


def _row(out: str, label: str) -> list[str]:
    lines = [ln.split() for ln in out.splitlines() if ln.split()[:1] == [label]]
    assert lines, f"no row {label!r} in:\n{out}"
    return lines[0]


def test_01_mpam_curves(tmp_path, cache_dir):
    need("plot")
    out_dir = tmp_path / "figs"
    out = run_example("01_mpam_curves.py", tmp_path, cache_dir,
                      env={"SOFTCATH_EXAMPLES_OUT": str(out_dir)})
    free_mm, loaded_mm = (float(v) for v in _row(out, "improved")[1:3])
    # Table 1 (section 4.1): the 45 mm MPAM at 689.4 kPa contracts 7.6 mm free
    # and 6.9 mm under 1.69 N.
    assert free_mm == pytest.approx(7.6, rel=0.10)
    assert loaded_mm == pytest.approx(6.9, rel=0.10)
    for name in ("ideal", "tondu", "hocking"):
        _row(out, name)
    png = out_dir / "01_mpam_curves.png"
    assert png.stat().st_size > 10_000
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_02_forward_kinematics(tmp_path, cache_dir):
    out = run_example("02_forward_kinematics.py", tmp_path, cache_dir)
    table1, _, rest = out.partition("converged=True")
    assert rest, f"the equilibrium did not converge:\n{out}"
    rows = [ln.split() for ln in table1.splitlines() if re.fullmatch(r"\s*\d+(\s+-?[\d.]+){4}", ln)]
    assert len(rows) >= 2, out
    first, last = rows[0], rows[-1]
    # Table 1: first pass delta_e = 22.8 mm (F = 0), converged 20.4 mm with F* = 1.51 N.
    assert float(first[1]) == 0.0
    assert float(first[3]) == pytest.approx(22.8, rel=0.10)
    assert float(last[3]) == pytest.approx(20.4, rel=0.10)
    assert float(last[4]) == pytest.approx(1.51, rel=0.10)
    assert "all converged: True" in out
    # The batch table: 16 rows, the first the un-actuated tip on the axis at the
    # backbone's 45 mm (section 4.1).
    batch = [ln.split() for ln in out.partition("z_mm")[2].splitlines() if ln.strip()]
    assert len(batch) == 16, out
    assert [float(v) for v in batch[0]] == [0.0, 0.0, 0.0, 0.0, 45.0]


def test_03_inverse_kinematics(tmp_path, cache_dir):
    out = run_example("03_inverse_kinematics.py", tmp_path, cache_dir)
    model_rows = [ln.split() for ln in out.splitlines() if " model " in ln]
    assert len(model_rows) == 3, out
    for row in model_rows:
        miss_mm = float(row[-2])
        # The model-based method inverts forward kinematics itself: an
        # independent solve_pose at its pressures lands within 0.1 mm of the
        # point aimed at (docs/inverse.md gives 1e-7 m on its tables).
        assert miss_mm < 0.1, row
    x_mm, y_mm = (float(v) for v in model_rows[0][-4:-2])
    assert (x_mm, y_mm) == (pytest.approx(6.0, abs=0.1), pytest.approx(-4.0, abs=0.1))
    assert any(" paper " in ln for ln in out.splitlines())
    # The stick's square corner is outside the hexagon (section 5.2): it is clamped.
    assert "stick (512, 512)" in out and out.count("clamped=True") == 1


def test_04_your_own_design(tmp_path, cache_dir):
    need("plot")
    out_dir = tmp_path / "mine"
    out = run_example("04_your_own_design.py", tmp_path, cache_dir, str(out_dir))
    assert "read back the same: True" in out
    saved = load_design(out_dir / "04_my_design.toml")
    # The changes the script makes: 40 mm muscle, 30 degree braid, 5 mm offset.
    assert saved.muscle.length == pytest.approx(40e-3, rel=1e-12)
    assert saved.muscle.braid_angle == pytest.approx(0.5235987755982988, rel=1e-12)
    assert saved.muscle_offset == pytest.approx(5e-3, rel=1e-12)
    for label in ("paper", "mine"):
        assert _row(out, label)[-1] == "True"
    assert (out_dir / "04_workspaces.png").stat().st_size > 10_000
    assert not (tmp_path / "out").exists()   # the argument wins over the default folder


def test_05_control_loop(tmp_path, cache_dir):
    out = run_example("05_control_loop.py", tmp_path, cache_dir)
    sets = [float(v) for v in re.search(r"final set-points kPa: (.*)", out).group(1).split()]
    meas = [float(v) for v in re.search(r"final measured kPa: +(.*)", out).group(1).split()]
    assert max(sets) <= 827.0 and max(sets) > 100.0          # design max 827 kPa (section 2)
    # The simulated back-end is a first-order lag, tau = 50 ms; after 0.5 s the
    # error is at most exp(-10) * 827 kPa = 0.04 kPa.
    assert meas == pytest.approx(sets, abs=0.5)
    assert "after E-stop, set-points kPa: [0. 0. 0.]" in out
    # Each printed tip is the forward kinematics at the measured pressures printed
    # beside it (not a pose left over from the previous stick position): 2 kPa of
    # lag allowed, about 0.1 mm of tip (Fig. 20's steepest slope, ~0.05 mm/kPa).
    from softcath import PAPER_PROTOTYPE
    from softcath.kinematics import solve_pose

    rows = [line.split() for line in out.splitlines()
            if re.match(r"\s*\d+\.\d+ +\(", line)]
    assert len(rows) == 5
    for row in rows:
        measured_kpa = [float(v) for v in row[-5:-2]]
        tip_mm = [float(v) for v in row[-2:]]
        want = solve_pose(PAPER_PROTOTYPE, [p * 1e3 for p in measured_kpa]).tip_m[:2] * 1e3
        assert tip_mm == pytest.approx(want, abs=0.15), row
    steps = int(re.search(r"loop: (\d+) ticks run", out).group(1))
    assert steps > 0
