"""Both IK methods against a closed-form forward model (support.inverse.FakeForward).

The fake's answers are exact, so these tests check the inverse alone: the
paper's method against its step-by-step reference, the model-based method's
round trips, clamping, sector edges and the pressure limits. The same
properties against softcath.kinematics are in test_inverse_fk.py.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from softcath import PAPER_PROTOTYPE
from softcath.errors import InputError
from softcath.inverse import SECTOR_PAIRS
from softcath.inverse.trajectory import default_circle, default_line, trace
from support.inverse import fake_solver

PMIN, PMAX = PAPER_PROTOTYPE.min_working_pressure, PAPER_PROTOTYPE.max_pressure
SOLVER = fake_solver()
FAKE = SOLVER.forward

coord = st.floats(-0.04, 0.04, allow_nan=False, allow_subnormal=False)
pressure = st.one_of(st.just(0.0), st.floats(PMIN, PMAX))


def within_limits(p):
    p = np.asarray(p)
    return bool(np.all((p == 0) | ((p >= PMIN - 1e-6) & (p <= PMAX + 1e-6))))


@settings(max_examples=150, deadline=None)
@given(coord, coord)
def test_paper_fast_matches_reference(x, y):
    v = np.array([x, y])
    res = SOLVER.solve(v, "paper", predict="none")
    k, reached, p, clamped = SOLVER.paper_reference(v)
    np.testing.assert_allclose(res.reached_m, reached, atol=1e-15)
    np.testing.assert_allclose(res.pressures_pa, p, atol=1e-6)
    if res.sector != k:  # only on a boundary ray, where the other muscle is off
        assert np.count_nonzero(p) <= 1
    assert within_limits(res.pressures_pa)


def test_paper_error_at_the_vertex_is_the_fakes_rotation():
    # Closed form: at the vertex A_i e_i + A_j e_j the paper's method sends the
    # maximum to both muscles; the fake turns their sum by kappa A_i A_j, so the
    # angular error is exactly that (8.2 deg for R-G, near the paper's 9 deg).
    for k, (i, j) in enumerate(SECTOR_PAIRS):
        vertex = SOLVER.workspace.vertices_m[2 * k + 1]
        res = SOLVER.solve(vertex, "paper")
        np.testing.assert_allclose(res.pressures_pa[[i, j]], PMAX, rtol=1e-12)
        tip = res.predicted_tip_m[:2]
        ang = math.atan2(vertex[0] * tip[1] - vertex[1] * tip[0], vertex @ tip)
        expected = FAKE.kappa * FAKE.reach[i] * FAKE.reach[j]
        assert ang == pytest.approx(expected, rel=1e-9)


@settings(max_examples=150, deadline=None)
@given(st.integers(0, 2), pressure, pressure)
def test_model_round_trip(sector, p_i, p_j):
    # A reachable target: the fake's tip for allowed pressures of one pair.
    i, j = SECTOR_PAIRS[sector]
    p = np.zeros(3)
    p[i], p[j] = p_i, p_j
    target = FAKE.tips(p)[0, :2]
    res = SOLVER.solve(target, "model")
    assert res.converged and not res.clamped
    assert within_limits(res.pressures_pa)
    # Newton runs on the pair tables; forward kinematics at its answer lands
    # within the task's 0.1 mm, and within the tables' own measured error.
    tip = FAKE.tips(res.pressures_pa)[0, :2]
    err = np.linalg.norm(tip - target)
    assert err < 1e-4
    assert err <= SOLVER.surface_check["max_error_m"] * 2 + 1e-7


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2), pressure, pressure)
def test_model_round_trip_polished(sector, p_i, p_j):
    # Polished on the model itself: Newton's tolerance, 1e-7 m.
    i, j = SECTOR_PAIRS[sector]
    p = np.zeros(3)
    p[i], p[j] = p_i, p_j
    target = FAKE.tips(p)[0, :2]
    res = SOLVER.solve(target, "model", polish=True)
    assert res.converged and res.predicted_with == "model"
    assert within_limits(res.pressures_pa)
    assert np.linalg.norm(FAKE.tips(res.pressures_pa)[0, :2] - target) < 2e-7


def test_pair_tables_follow_the_model():
    # Measured when built; for the smooth fake, far below the 0.1 mm budget.
    assert SOLVER.surface_check["nodes_not_converged"] == 0
    assert SOLVER.surface_check["max_error_m"] < 1e-5
    err = SOLVER.surface.max_error_m(FAKE.tips, points=500, seed=11)
    assert err < 1e-5


@settings(max_examples=100, deadline=None)
@given(coord, coord)
def test_model_any_target_is_safe_and_consistent(x, y):
    v = np.array([x, y])
    res = SOLVER.solve(v, "model", polish=True)
    assert within_limits(res.pressures_pa)
    # Whatever it reports as reached, forward kinematics agrees with it.
    tip = FAKE.tips(res.pressures_pa)[0]
    np.testing.assert_allclose(tip, res.predicted_tip_m, atol=1e-15)
    assert res.converged
    assert np.linalg.norm(tip[:2] - res.reached_m) < 1e-6
    if not res.clamped:
        np.testing.assert_array_equal(res.reached_m, v)


@pytest.mark.parametrize("angle_deg", [0, 40, 100, 160, 250, 300])
def test_model_clamps_along_the_ray(angle_deg):
    # Fig. 25 on the model's workspace: 60 mm is beyond every reach.
    a = math.radians(angle_deg)
    v = 0.06 * np.array([math.cos(a), math.sin(a)])
    res = SOLVER.solve(v, "model")
    assert res.clamped and res.converged
    r = res.reached_m
    assert abs(r[0] * v[1] - r[1] * v[0]) < 1e-12 and r @ v > 0  # same direction
    assert np.linalg.norm(r) < np.linalg.norm(v)
    assert np.isclose(res.pressures_pa.max(), PMAX)  # on the boundary: one muscle saturated
    # Slightly inside the reached point is reachable without clamping.
    inside = SOLVER.solve(0.99 * r, "model")
    assert not inside.clamped and inside.converged


def test_on_a_muscle_ray_only_that_muscle_is_used():
    # Least total pressure: on e_G the G muscle alone does it.
    e = SOLVER.workspace.units[1]
    res = SOLVER.solve(0.012 * e, "model")
    assert res.pressures_pa[0] == 0 and res.pressures_pa[2] == 0
    assert res.pressures_pa[1] > PMIN
    assert np.linalg.norm(res.predicted_tip_m[:2] - 0.012 * e) < 1e-5


def test_origin_vents_everything():
    for method in ("paper", "model"):
        res = SOLVER.solve([0.0, 0.0], method)
        np.testing.assert_array_equal(res.pressures_pa, np.zeros(3))


def test_batch_equals_one_by_one():
    rng = np.random.default_rng(7)
    v = rng.uniform(-0.03, 0.03, (40, 2))
    for method in ("paper", "model"):
        batch = SOLVER.solve(v, method)
        for n in range(0, 40, 7):
            one = SOLVER.solve(v[n], method)
            # Both meet Newton's 1e-7 m; 10 Pa of pressure moves the tip by ~0.4 um.
            np.testing.assert_allclose(batch.pressures_pa[n], one.pressures_pa, atol=10.0)
            assert batch.sector_name[n] == one.sector_name


def test_model_beats_paper_across_the_workspace():
    rng = np.random.default_rng(3)
    pts = rng.uniform(-0.03, 0.03, (400, 2))
    pts = pts[SOLVER.workspace.contains(pts)]
    paper = SOLVER.solve(pts, "paper")
    model = SOLVER.solve(pts, "model")
    err_paper = np.linalg.norm(paper.predicted_tip_m[:, :2] - paper.reached_m, axis=1)
    err_model = np.linalg.norm(model.predicted_tip_m[:, :2] - model.reached_m, axis=1)
    # The fake turns the paper's sum by up to ~8 deg (about 3 mm at 20 mm).
    assert err_paper.max() > 1e-3
    assert err_model.max() < 1e-5  # the pair tables' accuracy (Newton on them: 1e-7 m)


def test_circle_pressures_are_continuous_within_sectors():
    # Fig. 27: the pressures change smoothly along the circle; a step only
    # where a muscle switches on or off. With 360 points (0.2 mm apart) no
    # step without switching exceeds 20 kPa.
    ws = SOLVER.workspace
    for method in ("paper", "model"):
        tr = trace(SOLVER, default_circle(ws, 360), method, "circle")
        assert tr.smooth_step_pa < 20e3
        # Halving the spacing roughly halves the smooth steps (continuity, not a jump).
        tr2 = trace(SOLVER, default_circle(ws, 720), method, "circle")
        assert tr2.smooth_step_pa < 0.6 * tr.smooth_step_pa


def test_line_trace():
    tr = trace(SOLVER, default_line(SOLVER.workspace, 41), "model", "line")
    assert tr.result.converged.all()
    assert tr.error_m.max() < 1e-4  # the 0.1 mm of the task; the line passes the origin


@pytest.mark.parametrize("target, method, match", [
    ([math.nan, 0.0], "model", "finite"),
    ([0.0, 0.0, 0.0], "paper", "shape"),
    ([0.0, 0.0], "magic", "method"),
])
def test_bad_input(target, method, match):
    with pytest.raises(InputError, match=match):
        SOLVER.solve(target, method)


def test_pair_table_one_point_paths_match_the_batch_path():
    # The plain-Python evaluation (Newton's path) against the vectorized one,
    # and its Jacobian against central differences of the vectorized one.
    surf = SOLVER.surface
    rng = np.random.default_rng(5)
    for _ in range(50):
        s = int(rng.integers(0, 3))
        i, j = SECTOR_PAIRS[s]
        q = rng.uniform([SOLVER._lo[i], SOLVER._lo[j]], PMAX)
        (x, y), jac = surf.pair_xy_jacobian(s, q[0], q[1])
        np.testing.assert_allclose([x, y], surf.pair_tips([s], q[None])[0, :2], atol=1e-15)
        h = 1.0
        for col in range(2):
            dq = np.zeros(2)
            dq[col] = h
            fd = (surf.pair_tips([s], (q + dq)[None])[0, :2]
                  - surf.pair_tips([s], (q - dq)[None])[0, :2]) / (2 * h)
            np.testing.assert_allclose([jac[0][col], jac[1][col]], fd, rtol=1e-5, atol=1e-14)
        p = np.zeros(3)
        p[i], p[j] = q
        np.testing.assert_allclose(surf.tip_one(p), surf.tips(p[None])[0], atol=1e-15)
    for m in range(3):
        p = np.zeros(3)
        p[m] = 500e3
        np.testing.assert_allclose(surf.tip_one(p), surf.tips(p[None])[0], atol=1e-15)
        xy, d = surf.single_xy_slope(m, 500e3)
        np.testing.assert_allclose(xy, surf.single_tips(m, 500e3)[:2], atol=1e-15)


@pytest.mark.parametrize("method", ["paper", "model"])
def test_predictions(method):
    v = np.array([0.006, 0.004])
    for predict, source in (("model", "model"), ("tables", "tables"), ("none", "none")):
        one = SOLVER.solve(v, method, predict=predict)
        batch = SOLVER.solve(v[None], method, predict=predict)
        assert one.predicted_with == source and batch.predicted_with == source
        if predict == "none":
            assert one.predicted_tip_m is None and batch.predicted_tip_m is None
        else:
            np.testing.assert_allclose(one.predicted_tip_m, batch.predicted_tip_m[0],
                                       atol=1e-7)
    exact = SOLVER.solve(v, method, predict="model").predicted_tip_m
    np.testing.assert_allclose(exact, FAKE.tips(SOLVER.solve(v, method).pressures_pa)[0],
                               atol=1e-15)
    with pytest.raises(InputError, match="predict"):
        SOLVER.solve(v, method, predict="maybe")


def test_one_by_one_and_batch_agree_across_the_workspace():
    # The plain-Python path (one target) and the vectorized one (a batch) are
    # two implementations of the same method: on a polar grid out to 1.3 x the
    # hexagon they land on the same points and agree on clamping.
    ang = np.linspace(0, 2 * math.pi, 48, endpoint=False)
    edge = SOLVER.workspace.boundary_point(ang)
    v = np.concatenate([f * edge for f in (0.05, 0.3, 0.6, 0.9, 1.0, 1.3)])
    batch = SOLVER.solve(v, "model", predict="tables")
    assert batch.converged.all()
    for n in range(len(v)):
        one = SOLVER.solve(v[n], "model", predict="tables")
        assert one.converged
        assert one.clamped == batch.clamped[n]
        np.testing.assert_allclose(one.predicted_tip_m[:2], batch.predicted_tip_m[n, :2],
                                   atol=2e-7)
