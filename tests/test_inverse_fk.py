"""Inverse kinematics on the real forward model (softcath.kinematics.solve_pose).

The solver of the paper's prototype is built once (its tables are cached on
disk in the user's cache directory, so later runs read them); every check
below compares with fresh forward kinematics.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from softcath import PAPER_SCHEME
from softcath.inverse import SECTOR_PAIRS, get_solver
from softcath.inverse.trajectory import default_circle, trace

PMIN, PMAX = PAPER_SCHEME.min_working_pressure, PAPER_SCHEME.max_pressure


@pytest.fixture(scope="module")
def solver():
    return get_solver(PAPER_SCHEME)


def fk_tips(p):
    from softcath.kinematics import solve_pose

    return np.asarray(solve_pose(PAPER_SCHEME, np.asarray(p, float).reshape(-1, 3),
                                 polylines=False).tip_m)


def within_limits(p):
    p = np.asarray(p)
    return bool(np.all((p == 0) | ((p >= PMIN - 1e-6) & (p <= PMAX + 1e-6))))


def test_tables_match_single_muscle_curves(solver):
    # The look-up tables are forward kinematics one muscle at a time (section
    # 5.1): A_i is kinematics.single_muscle_curve at the maximum pressure.
    from softcath.kinematics import single_muscle_curve

    for m in range(3):
        c = single_muscle_curve(PAPER_SCHEME, m, [PMAX])
        assert solver.tables.reach_m[m] == pytest.approx(
            float(np.hypot(*c.projected_tip_m[0])), rel=1e-9)
        # Its direction is the muscle's (section 4: R 307.5, G 219, B 75 deg).
        d = solver.tables.directions_rad[m] - PAPER_SCHEME.muscle_angles[m]
        assert math.cos(d) == pytest.approx(1.0, abs=1e-12)


def test_pair_tables_follow_the_model(solver):
    assert solver.surface_check["nodes_not_converged"] == 0
    # The task's bound on the model-based method is 0.1 mm; the tables must sit well inside.
    assert solver.surface_check["max_error_m"] < 2e-5


pressure = st.one_of(st.just(0.0), st.floats(PMIN, PMAX))


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(0, 2), pressure, pressure)
def test_model_round_trip(solver, sector, p_i, p_j):
    # A reachable target is forward kinematics at allowed pressures of one pair;
    # the model-based method must land within 0.1 mm of it (the task's bound).
    i, j = SECTOR_PAIRS[sector]
    p = np.zeros(3)
    p[i], p[j] = p_i, p_j
    target = fk_tips(p)[0, :2]
    res = solver.solve(target, "model")
    assert res.converged and within_limits(res.pressures_pa)
    tip = fk_tips(res.pressures_pa)[0, :2]
    assert np.linalg.norm(tip - target) < 1e-4
    np.testing.assert_allclose(res.predicted_tip_m[:2], tip, atol=1e-12)


@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(0, 2), st.floats(PMIN, PMAX))
def test_paper_round_trip_on_a_muscle_ray(solver, m, p_m):
    # One muscle alone: the paper's method is its look-up table, exact up to the
    # table's interpolation (129 samples 5.4 kPa apart): within 0.01 mm.
    p = np.zeros(3)
    p[m] = p_m
    target = fk_tips(p)[0, :2]
    res = solver.solve(target, "paper")
    assert within_limits(res.pressures_pa)
    # That muscle alone (or none, at the table's foot, where the minimum-pressure
    # rule may round a deflection of a fraction of a micrometre to "off").
    assert np.count_nonzero(res.pressures_pa) <= 1
    assert res.pressures_pa[m] > 0 or np.linalg.norm(target) < 1e-6
    assert np.linalg.norm(res.predicted_tip_m[:2] - target) < 1e-5


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(0, 2), st.floats(PMIN, PMAX), st.floats(PMIN, PMAX))
def test_paper_round_trip_within_the_papers_error(solver, sector, p_i, p_j):
    # Two muscles: the paper's method adds their single deflections, which the
    # forward model does not; section 5.2 reports "a maximum error of 9 deg at
    # the farthest reach". Against the forward model it stays within that.
    i, j = SECTOR_PAIRS[sector]
    p = np.zeros(3)
    p[i], p[j] = p_i, p_j
    target = fk_tips(p)[0, :2]
    res = solver.solve(target, "paper")
    assert within_limits(res.pressures_pa)
    tip = res.predicted_tip_m[:2]
    angle = math.degrees(abs(math.atan2(target[0] * tip[1] - target[1] * tip[0], target @ tip)))
    assert angle <= 9.0


def test_paper_method_adds_single_deflections(solver):
    # Section 5.1 adds the single-muscle deflections: at the vertex A_i e_i + A_j e_j
    # it sends the maximum to both muscles, whatever forward kinematics does with them.
    for k, (i, j) in enumerate(SECTOR_PAIRS):
        res = solver.solve(solver.workspace.vertices_m[2 * k + 1], "paper")
        np.testing.assert_allclose(res.pressures_pa[[i, j]], PMAX, rtol=1e-12)


def test_model_clamps_onto_the_models_workspace(solver):
    for deg in (10, 130, 250):
        a = math.radians(deg)
        v = 0.06 * np.array([math.cos(a), math.sin(a)])
        res = solver.solve(v, "model")
        assert res.clamped and res.converged
        r = res.reached_m
        assert abs(r[0] * v[1] - r[1] * v[0]) < 1e-12 and r @ v > 0  # Fig. 25: same direction
        assert res.pressures_pa.max() == pytest.approx(PMAX)
        assert np.linalg.norm(res.predicted_tip_m[:2] - r) < 1e-4


def test_circle_pressures_change_continuously(solver):
    # Fig. 27 on the model: between points where the same muscles are on, the
    # largest set-point step halves when the spacing halves (continuity); the
    # only larger steps are a muscle switching on or off, which goes from 0 to
    # about its first working pressure (the minimum-pressure rule).
    ws = solver.workspace
    coarse = trace(solver, default_circle(ws, 90), "model", "circle")
    fine = trace(solver, default_circle(ws, 180), "model", "circle")
    assert fine.smooth_step_pa < 0.65 * coarse.smooth_step_pa
    switch_bound = 1.25 * float(np.max([t.first_pressure_pa for t in solver.tables.tables]))
    assert fine.worst_step_pa <= switch_bound + fine.smooth_step_pa
    assert np.all(fine.result.converged)
    assert np.max(fine.error_m) < 1e-4


def test_command_line_end_to_end():
    proc = subprocess.run([sys.executable, "-m", "softcath.cli", "ik", "--model", "paper",
                           "--target-mm", "6", "-4", "--design", "paper_scheme", "--json"],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    d = json.loads(proc.stdout)
    assert d["sector"] in ("R-G", "G-B", "B-R")
    tip = fk_tips([d["pressures_kpa"][n] * 1e3 for n in "RGB"])[0] * 1e3
    np.testing.assert_allclose(d["predicted_tip_mm"], tip, atol=1e-9)
    assert math.hypot(tip[0] - 6, tip[1] + 4) < 0.1
