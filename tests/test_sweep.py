"""softcath.sweep: designs, per-design figures, local vs Dask runs, files, the command.

The MPAM model in most tests is the closed-form Tondu-Lopez one, so that these
tests check the sweep rather than the model's speed; one test runs the
default (improved) model.
"""

from __future__ import annotations

import json
import math
import sqlite3

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from softcath import PAPER_PROTOTYPE
from softcath.calibrate.params import PARAMETERS, with_display_values
from softcath.cli import main
from softcath.errors import InputError
from softcath.sweep import (
    FIGURES,
    ProgressBar,
    build_designs,
    evaluate_design,
    evaluate_design_reference,
    parse_grid,
    parse_random,
    polygon_area,
    read_sweep,
    run_sweep,
    write_sweep,
)

MODEL = "tondu"

#: The same computation in another process may differ in the last bits: numpy and BLAS SIMD
#: loops sum in an order that depends on the arrays' memory alignment. 1e-12 is ten
#: thousand times the double precision and a billion times below any figure's meaning.
SAME = 1e-12


def paper_sweep(space, **kw):
    """:func:`run_sweep` on the paper's scheme (section 4), the backbone these tests'
    figures and :func:`evaluate_design_reference` are of (the library's default is the rod)."""
    return run_sweep(space, backbone="paper", **kw)


def small_space():
    return build_designs(PAPER_PROTOTYPE, [parse_grid("muscle_offset_mm=3.5:5.5:3")],
                         [parse_random("braid_angle_deg=30:40")], samples=2, seed=4)


# --------------------------------------------------------------------------- designs

def test_grid_and_random_designs():
    space = small_space()
    assert space.names == ("muscle_offset_mm", "braid_angle_deg")
    assert space.values.shape == (6, 2)
    np.testing.assert_allclose(space.values[:, 0], [3.5, 3.5, 4.5, 4.5, 5.5, 5.5])
    assert np.all((space.values[:, 1] >= 30) & (space.values[:, 1] <= 40))
    for row, d in zip(space.values, space.designs, strict=True):
        assert d.muscle_offset == pytest.approx(row[0] * 1e-3)
        assert math.degrees(d.muscle.braid_angle) == pytest.approx(row[1])
    # Latin hypercube: two samples fall in the two halves of the range.
    assert sorted(space.values[:2, 1] < 35) == [False, True]


def test_muscle_length_moves_the_backbone_and_keeps_the_holder():
    (d,) = build_designs(PAPER_PROTOTYPE, [parse_grid("muscle_length_mm=60")]).designs
    assert d.muscle.length == pytest.approx(0.060) and d.backbone_length == pytest.approx(0.060)
    # section 2: 50 mm end-effector over the 45 mm muscle, the 5 mm holder kept.
    assert d.beam_length == pytest.approx(0.065)


def test_integer_parameters_and_value_lists():
    space = build_designs(PAPER_PROTOTYPE, [parse_grid("segments=10,15,20")],
                          [parse_random("strand_count=20:40")], samples=3)
    assert [d.segments for d in space.designs[::3]] == [10, 15, 20]
    assert all(float(d.muscle.strand_count).is_integer() for d in space.designs)


@pytest.mark.parametrize("spec, message", [
    ("bogus_mm=1:2:3", "unknown parameter 'bogus_mm'"),
    ("muscle_offset_mm", "expects NAME=SPEC"),
    ("muscle_offset_mm=1:2", "LO:HI:COUNT"),
    ("muscle_offset_mm=1:2:x", "not a whole number"),
    ("muscle_offset_mm=1:2:0", "COUNT = 0 is out of range"),
    ("segments=10.5,12", "takes whole numbers"),
    ("muscle_offset_mm=a,b", "is not a number of mm"),
    ("muscle_offset_mm=nan,1", "must be finite"),
])
def test_bad_grid_specs(spec, message):
    with pytest.raises(InputError, match=message):
        parse_grid(spec)


def test_bad_random_and_impossible_designs():
    with pytest.raises(InputError, match="must be below"):
        parse_random("braid_angle_deg=40:30")
    with pytest.raises(InputError, match="samples"):
        build_designs(PAPER_PROTOTYPE, [], [parse_random("braid_angle_deg=30:40")])
    # A frustum of 30 mm cannot fit twice into a 45 mm muscle (design check).
    with pytest.raises(InputError, match="frustum_length_mm=30 is not valid"):
        build_designs(PAPER_PROTOTYPE, [parse_grid("frustum_length_mm=5,30")])
    with pytest.raises(InputError, match="given twice"):
        build_designs(PAPER_PROTOTYPE, [parse_grid("segments=10"), parse_grid("segments=12")])


# --------------------------------------------------------------------------- figures

def test_polygon_area_of_a_square_and_hexagon():
    assert polygon_area(np.array([[0, 0], [2, 0], [2, 2], [0, 2]])) == pytest.approx(4.0)
    ang = np.linspace(0, 2 * np.pi, 6, endpoint=False)
    hexagon = np.stack([np.cos(ang), np.sin(ang)], axis=1)[::-1]  # clockwise
    assert polygon_area(hexagon) == pytest.approx(3 * math.sqrt(3) / 2)  # regular, side 1


@pytest.mark.parametrize("model", [MODEL, "improved"])
def test_vectorised_figures_equal_reference(model):
    space = small_space()
    p = np.linspace(0.0, PAPER_PROTOTYPE.max_pressure, 25)
    for d in (space.designs[0], space.designs[-1]):
        fast = evaluate_design(d, p, model, backbone="paper")
        ref = evaluate_design_reference(d, p, model)
        assert fast["error"] == ""
        for k in FIGURES:
            # Equilibria meet 1e-9 m (kinematics DEFAULT_TOLERANCE), i.e. 1e-6 mm; the
            # batch and scalar solvers may stop on either side of it.
            assert fast[k] == pytest.approx(ref[k], rel=1e-6, abs=1e-5), k


class LinearMuscle:
    """A test double MPAM through Table 1's two points (7.6 mm free, 6.9 mm under 1.69 N at
    689.4 kPa, section 4.1): a power law in pressure, linear in load."""

    name = "linear-double"
    slope = 0.7e-3 / 1.69  # m/N

    def contraction(self, muscle, pressure_pa, force_n=0.0):
        p = np.asarray(pressure_pa, dtype=float)
        return 7.6e-3 * (p / 689.4e3) ** 0.8 - self.slope * np.asarray(force_n, dtype=float)

    def force(self, muscle, pressure_pa, length_m):
        # The load that holds it at length_m: the inverse of the line above.
        shortening = muscle.length - np.asarray(length_m, dtype=float)
        return (self.contraction(muscle, pressure_pa) - shortening) / self.slope


def test_figures_follow_the_design():
    # A larger offset a: less bending for the same shortening (curvature ~ Delta / (a l0),
    # section 4) and so a smaller workspace, but a larger blocked tip force F_b a / L.
    space = build_designs(PAPER_PROTOTYPE, [parse_grid("muscle_offset_mm=3,6")])
    model = LinearMuscle()
    res = paper_sweep(space, pressures=20, model=model, workers=1)
    t = res.table
    assert res.model == "linear-double"
    assert t["max_deflection_mm"][0] > t["max_deflection_mm"][1]
    assert t["workspace_area_mm2"][0] > t["workspace_area_mm2"][1]
    # F_b = free contraction / slope at 827 kPa, the same muscle in both designs.
    f_b = model.contraction(PAPER_PROTOTYPE.muscle, 827e3) / model.slope
    np.testing.assert_allclose(t["tip_force_n"], f_b * np.array([3e-3, 6e-3]) / 0.050,
                               rtol=1e-12)
    np.testing.assert_allclose(t["free_contraction_mm"],
                               model.contraction(PAPER_PROTOTYPE.muscle, 827e3) * 1e3)
    assert np.all(t["converged"])


# --------------------------------------------------------------------------- runners

def test_local_pool_equals_in_process():
    space = small_space()
    one = paper_sweep(space, pressures=15, model=MODEL, workers=1)
    two = paper_sweep(space, pressures=15, model=MODEL, workers=2, chunk_size=2)
    assert two.workers == 2 and two.chunks == 3
    for k in FIGURES:
        np.testing.assert_allclose(two.table[k], one.table[k], rtol=SAME, atol=0)


def test_dask_cluster_equals_local():
    distributed = pytest.importorskip("dask.distributed")
    space = small_space()
    local = paper_sweep(space, pressures=15, model=MODEL, workers=1, curves=True)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                                  protocol="tcp", host="127.0.0.1",
                                  dashboard_address=None) as cluster:
        address = cluster.scheduler_address
        assert address.startswith("tcp://127.0.0.1:")
        dist = paper_sweep(space, pressures=15, model=MODEL, scheduler=address, curves=True,
                           chunk_size=2)
    assert dist.runner == f"dask {address}" and dist.workers == 2 and dist.chunks == 3
    for k in ("converged", "design_id", *space.names):
        np.testing.assert_array_equal(dist.table[k], local.table[k])
    for k in FIGURES:
        np.testing.assert_allclose(dist.table[k], local.table[k], rtol=SAME, atol=0)
    for k, v in local.curves.items():
        np.testing.assert_allclose(dist.curves[k], v, rtol=SAME, atol=0)


def test_unreachable_scheduler_and_bad_address():
    pytest.importorskip("dask.distributed")
    from softcath.errors import BackendError

    space = build_designs(PAPER_PROTOTYPE)
    with pytest.raises(InputError, match="tcp://HOST:PORT"):
        paper_sweep(space, pressures=5, model=MODEL, scheduler="localhost:1")
    with pytest.raises(BackendError, match="cannot reach the Dask scheduler"):
        paper_sweep(space, pressures=5, model=MODEL, scheduler="tcp://127.0.0.1:9",
                    connect_timeout_s=1.0)


def test_progress_bar_lines():
    import io

    buf = io.StringIO()
    bar = ProgressBar(4, buf)
    for _ in range(4):
        bar.update(1)
    lines = buf.getvalue().splitlines()
    assert lines[-1].startswith("sweep [") and "4/4 designs" in lines[-1]
    assert len(lines) == 4  # not a terminal: one line per 10 % step reached


# --------------------------------------------------------------------------- files

@pytest.mark.parametrize("suffix", [".parquet", ".sqlite"])
def test_files_round_trip(tmp_path, suffix):
    if suffix == ".parquet":
        pytest.importorskip("pyarrow")
    res = paper_sweep(small_space(), pressures=10, model=MODEL, workers=1, curves=True)
    path = tmp_path / f"s{suffix}"
    files = write_sweep(res, path)
    table, meta = read_sweep(path)
    for k in ("design_id", *res.space.names, *FIGURES):
        np.testing.assert_allclose(np.asarray(table[k], float), res.table[k])
    assert meta["model"] == MODEL and json.loads(meta["parameters"]) == list(res.space.names)
    assert len(json.loads(meta["pressures_kpa"])) == 10
    if suffix == ".sqlite":
        con = sqlite3.connect(path)
        (n,) = con.execute("SELECT COUNT(*) FROM curves").fetchone()
        con.close()
        assert n == 6 * 10
    else:
        import pyarrow.parquet as pq

        assert len(files) == 2 and pq.read_table(files[1]).num_rows == 6 * 10


def test_bad_outputs_and_pressures(tmp_path):
    res = paper_sweep(build_designs(PAPER_PROTOTYPE), pressures=5, model=MODEL, workers=1)
    with pytest.raises(InputError, match="unknown format '.xlsx'"):
        write_sweep(res, tmp_path / "s.xlsx")
    with pytest.raises(InputError, match="does not exist"):
        write_sweep(res, tmp_path / "none" / "s.sqlite")
    with pytest.raises(InputError, match="pressures = 1 is out of range"):
        paper_sweep(build_designs(PAPER_PROTOTYPE), pressures=1, model=MODEL, workers=1)
    with pytest.raises(InputError, match="workers"):
        paper_sweep(build_designs(PAPER_PROTOTYPE), pressures=5, model=MODEL, workers=0)
    with pytest.raises(InputError, match=r"\[0, 827\] kPa"):
        paper_sweep(build_designs(PAPER_PROTOTYPE), pressures=np.array([0.0, 900e3]),
                    model=MODEL, workers=1)


# --------------------------------------------------------------------------- command

def test_command_json_and_file(tmp_path, capsys):
    out = tmp_path / "s.sqlite"
    code = main(["sweep", "--grid", "muscle_offset_mm=4:5:2", "--random",
                 "braid_angle_deg=30:40", "--samples", "2", "--pressures", "12", "--mpam-model",
                 MODEL, "--model", "paper", "--workers", "1", "--out", str(out), "--json"])
    captured = capsys.readouterr()
    assert code == 0
    d = json.loads(captured.out)
    assert d["designs"] == 4 and d["pressures"] == 12 and d["runner"] == "local"
    assert d["parameters"] == ["muscle_offset_mm", "braid_angle_deg"]
    assert set(d["best"]) == {"workspace_area_mm2", "max_deflection_mm", "tip_force_n"}
    assert "4/4 designs" in captured.err  # the progress bar is on stderr
    table, _ = read_sweep(out)
    assert len(table["design_id"]) == 4


def test_command_text_and_parameter_list(capsys):
    assert main(["sweep", "--grid", "segments=10,20", "--pressures", "8", "--mpam-model", MODEL,
                 "--model", "paper", "--workers", "1", "--no-progress"]) == 0
    captured = capsys.readouterr()
    assert "largest workspace_area_mm2" in captured.out and captured.err == ""
    assert main(["sweep", "--list-parameters"]) == 0
    text = capsys.readouterr().out
    assert "muscle_length_mm" in text and "braid_angle_deg" in text and "angle_r_deg" in text


@pytest.mark.parametrize("args, message", [
    (["--random", "braid_angle_deg=30:40"], "--random needs --samples"),
    (["--samples", "3"], "--samples goes with --random"),
    (["--grid", "nope=1:2:2"], "unknown parameter 'nope'"),
    (["--out", "/nonexistent-dir/x.parquet"], "does not exist"),
    (["--mpam-model", "nope"], "unknown MPAM model 'nope'"),
])
def test_command_bad_input(capsys, args, message):
    code = main(["sweep", "--model", "paper", "--pressures", "5", "--workers", "1", *args])
    captured = capsys.readouterr()
    assert code == 2 and captured.out == ""
    assert message in captured.err and captured.err.count("\n") == 1


# --------------------------------------------------------------------------- the registry

# Ranges inside every design check of the paper's prototype (design.py), display units.
_SAFE = {"braid_angle_deg": (10.0, 54.0), "muscle_offset_mm": (1.0, 10.0),
         "initial_gap_mm": (0.0, 0.3), "bladder_modulus_mpa": (0.05, 5.0),
         "angle_g_deg": (150.0, 290.0), "muscle_length_mm": (20.0, 80.0),
         "flexural_rigidity_n_mm2": (10.0, 5000.0), "frustum_length_mm": (0.0, 9.0)}


@settings(max_examples=40, deadline=None)
@given(st.sampled_from(sorted(_SAFE)), st.floats(0.0, 1.0))
def test_parameters_read_back_what_was_set(name, frac):
    lo, hi = _SAFE[name]
    value = lo + frac * (hi - lo)
    p = PARAMETERS[name]
    d = with_display_values(PAPER_PROTOTYPE, [p], [value])
    assert p.get_display(d) == pytest.approx(value, rel=1e-9, abs=1e-9)
    # Everything else is the prototype's (muscle_length_mm also moves backbone and beam).
    for other in ("segments", "max_pressure_kpa", "poisson_ratio"):
        assert PARAMETERS[other].get_display(d) == PARAMETERS[other].get_display(
            PAPER_PROTOTYPE)


# --------------------------------------------------------------------------- the rod

def test_sweep_takes_the_rod_on_a_tiny_grid(tmp_path, capsys):
    """The rod's figures are its own exact solves: the arc of each muscle alone, and the
    blocked tip force of section 5.3 (rod solves under a tip force)."""
    from softcath.design import save_design
    from softcath.kinematics import blocked_tip_force, solve_uniform
    from softcath.kinematics.rod import uniform_result

    base = PAPER_PROTOTYPE.replace(muscle_offset=3.2e-3,
                                   muscle=PAPER_PROTOTYPE.muscle.replace(law="ideal"))
    space = build_designs(base, [parse_grid("muscle_offset_mm=3.0,3.4")])
    res = run_sweep(space, pressures=4, workers=1, backbone="rod", curves=True)
    assert res.backbone == "rod" and res.model == "ideal"
    assert bool(np.all(res.table["converged"])) and res.table["error"] == ["", ""]
    pmax = base.max_pressure
    for i, d in enumerate(space.designs):
        alone = uniform_result(d, solve_uniform(d, np.diag(np.full(3, pmax))))
        reach = np.hypot(alone.tip_m[:, 0], alone.tip_m[:, 1])
        assert res.table["max_radial_mm"][i] == pytest.approx(reach[0] * 1e3, rel=1e-12)
        assert res.table["muscle_force_n"][i] == pytest.approx(alone.forces_n[0, 0], rel=1e-12)
        assert res.table["hexagon_radius_mm"][i] >= reach.max() * 1e3 * (1 - 1e-12)
        tf = blocked_tip_force(d, [pmax, 0.0, 0.0], mpam_model="ideal").blocked_force_n
        assert res.table["tip_force_n"][i] == pytest.approx(tf, rel=1e-9)
        # the curve starts straight and ends at the muscle's reach
        assert res.curves["deflection_mm"][i, 0] == 0.0
        assert res.curves["radial_mm"][i, -1] == pytest.approx(reach[0] * 1e3, rel=1e-12)
    # a larger offset: a larger moment for the same muscle, a longer reach
    assert res.table["max_radial_mm"][1] > res.table["max_radial_mm"][0]
    # the rod and the paper's scheme are different models of the same design
    paper = run_sweep(space, pressures=4, workers=1, model="ideal", backbone="paper")
    assert paper.backbone == "paper"
    # the library's default is the command line's (--model rod)
    default = run_sweep(space, pressures=4, workers=1)
    assert default.backbone == "rod"
    assert np.array_equal(default.table["max_radial_mm"], res.table["max_radial_mm"])
    assert not np.allclose(paper.table["max_radial_mm"], res.table["max_radial_mm"])
    # the command: --model rod, --mpam-model for the law
    path = tmp_path / "d.toml"
    save_design(base, path)
    out = tmp_path / "s.sqlite"
    assert main(["sweep", "--model", "rod", "--design", str(path), "--grid",
                 "muscle_offset_mm=3.0,3.4", "--pressures", "4", "--workers", "1",
                 "--no-progress", "--out", str(out), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["model"] == "rod" and d["mpam_model"] == "ideal" and d["not_converged"] == 0
    table, meta = read_sweep(out)
    assert meta["backbone"] == "rod"
    np.testing.assert_allclose(table["tip_force_n"], res.table["tip_force_n"], rtol=1e-12)
    with pytest.raises(InputError, match="by name"):
        from softcath.mpam import get_model

        run_sweep(space, pressures=4, workers=1, backbone="rod", model=get_model("ideal"))
