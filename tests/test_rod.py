"""The rod backbone model: Cosserat rod statics with three guided, length-dependent tendons.

Reference values and where they come from:

* the uniform-strain solution (no external load): curvature
  ``|u| = a |sum tau_i e_i| / EI`` and axial strain ``eps = -sum tau_i / EA``,
  the circular arc of the tendon-robot statics of Rucker & Webster (IEEE
  Trans. Robotics 27(6), 2011) for tendons parallel to the backbone (with the
  tendons in the bending plane's cross-section ``u x r`` is axial, so both are
  exact); the discretised rod, which does not assume it, must find it;
* a small tip force on the unpressurised rod: Euler-Bernoulli cantilever of
  length L with a rigid link l, ``delta = F (L^3/3 + L^2 l + L l^2) / EI`` at
  the link's end; a large one: the planar elastica (Euler's equation of the
  bent rod) with that link, solved by shooting in the test;
* the muscles' law: the ideal braid ``F = P (3 L^2 - b^2) / (4 pi N^2)``
  (Chou & Hannaford 1996, :mod:`softcath.mpam.ideal`), an energy-consistent
  law, so that tension and fibre length can be checked against it exactly.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose

from softcath import PAPER_PROTOTYPE, PAPER_SCHEME
from softcath.cli import main
from softcath.errors import InputError
from softcath.kinematics import (
    BackboneModel,
    blocked_tip_force,
    forward_pose,
    get_backbone_model,
    solve_rod,
    solve_uniform,
)
from softcath.kinematics.rod import rod_law, uniform_result
from softcath.kinematics.rod_fast import RodTable
from softcath.mpam import get_model
from softcath.units import KPA

# The physically possible offset (the 8 mm body: an MPAM of 0.55 mm radius has
# its centre at most 3.45 mm from the axis) and the ideal braid as the law.
D = PAPER_PROTOTYPE.replace(muscle_offset=3.2e-3,
                            muscle=PAPER_PROTOTYPE.muscle.replace(law="ideal"))
# Muscles exactly 120 degrees apart (the prototype's are only "approximately").
D120 = D.replace(muscle_angles=(0.0, 2 * math.pi / 3, 4 * math.pi / 3))

L0 = D.backbone_length


def arc_tip(design, tau):
    """Tip of the closed-form arc for tensions ``tau`` (3,) (module docstring)."""
    ang = np.asarray(design.muscle_angles)
    e = np.stack([np.cos(ang), np.sin(ang)], axis=-1)
    m = tau @ e                                   # the muscles pull toward e_i
    kappa = design.muscle_offset * np.linalg.norm(m) / design.flexural_rigidity
    s = L0 * (1.0 - tau.sum() / design.axial_rigidity)
    if kappa == 0:
        return np.array([0.0, 0.0, s])
    th = kappa * L0
    lat = s * (1 - math.cos(th)) / th
    d = m / np.linalg.norm(m)
    return np.array([lat * d[0], lat * d[1], s * math.sin(th) / th])


@pytest.mark.parametrize("start", ["straight", "arc"])
@pytest.mark.parametrize("kpa", [(689.4, 0, 0), (413, 689.4, 0), (827, 300, 600)])
def test_discretised_rod_finds_the_closed_form_arc(kpa, start):
    # From the straight rod the iteration assumes nothing about the answer; from
    # the arc (the default start) it must accept it as the discretised solution.
    p = np.array(kpa) * KPA
    rod = solve_rod(D, p, elements=40, start=start)
    assert rod.converged and rod.residual < 1e-8
    assert_allclose(rod.tip_m, arc_tip(D, rod.forces_n), atol=1e-9)
    uni = uniform_result(D, solve_uniform(D, [p]), single=True)
    assert_allclose(uni.tip_m, rod.tip_m, atol=1e-9)
    assert_allclose(uni.forces_n, rod.forces_n, rtol=1e-8, atol=1e-10)


def test_tension_is_the_mpam_law_at_the_fibre_length():
    law = get_model("ideal")
    p = np.array([689.4, 250.0, 0.0]) * KPA
    rod = solve_rod(D, p)
    for k in range(3):
        # the fibre over the guided part is the MPAM (both 45 mm at rest)
        assert rod.mpam_lengths_m[k] == pytest.approx(rod.fibre_lengths_m[k], rel=1e-14)
        if p[k] > 0:
            f = float(law.force(D.muscle, p[k], rod.mpam_lengths_m[k]))
            assert rod.forces_n[k] == pytest.approx(f, rel=1e-8)
            # and the law, read the other way, gives that length at that force
            c = float(law.contraction(D.muscle, p[k], rod.forces_n[k]))
            assert D.muscle.length - c == pytest.approx(rod.mpam_lengths_m[k], abs=1e-10)
        else:
            assert rod.forces_n[k] == 0.0     # the ideal braid at 0 kPa pulls with nothing


def test_small_tip_force_is_the_euler_bernoulli_cantilever():
    f = 1e-4
    rod = solve_rod(D, [0.0, 0.0, 0.0], tip_force_n=[f, 0.0, 0.0])
    ln = D.tip_link_length
    expected = f * (L0**3 / 3 + L0**2 * ln + L0 * ln**2) / D.flexural_rigidity
    assert rod.catheter_tip_m[0] == pytest.approx(expected, rel=2e-3)
    assert rod.tip_m[0] == pytest.approx(f * (L0**3 / 3 + L0**2 * ln / 2)
                                       / D.flexural_rigidity, rel=2e-3)


@pytest.mark.parametrize("force", [0.05, 0.1, 0.2])
def test_large_tip_force_is_the_planar_elastica(force):
    """A lateral force on the catheter tip of the unpressurised rod, against the planar
    elastica with a rigid link solved here by shooting (scipy): EI theta' = m,
    m' = -F cos(theta), x' = sin(theta), z' = cos(theta), m(L) = F l cos(theta(L))."""
    from scipy.integrate import solve_ivp
    from scipy.optimize import brentq

    ei, ln = D.flexural_rigidity, D.tip_link_length
    stiff = D.replace(axial_rigidity=1e9)      # the elastica is inextensible

    def shoot(m0, tip=False):
        sol = solve_ivp(lambda s, y: [y[3] / ei, math.sin(y[0]), math.cos(y[0]),
                                      -force * math.cos(y[0])],
                        [0.0, L0], [0.0, 0.0, 0.0, m0], rtol=1e-12, atol=1e-15)
        th, x, z, m = sol.y[:, -1]
        if tip:
            return np.array([x + ln * math.sin(th), 0.0, z + ln * math.cos(th)])
        return m - force * ln * math.cos(th)

    m0 = brentq(shoot, 0.0, force * (L0 + ln))
    rod = solve_rod(stiff, [0.0, 0.0, 0.0], tip_force_n=[force, 0.0, 0.0])
    assert rod.converged
    defl = np.linalg.norm(shoot(m0, True) - [0, 0, L0 + ln])
    assert np.linalg.norm(rod.catheter_tip_m - shoot(m0, True)) < 1e-3 * defl


def test_discretisation_converges_at_second_order():
    p, force = [689.4 * KPA, 0.0, 0.0], [0.0, 0.08, 0.0]
    fine = solve_rod(D, p, tip_force_n=force, elements=320).catheter_tip_m
    err = [np.linalg.norm(solve_rod(D, p, tip_force_n=force, elements=n).catheter_tip_m - fine)
           for n in (10, 20, 40)]
    ratios = [err[0] / err[1], err[1] / err[2]]
    assert all(3.0 < r < 5.0 for r in ratios), (err, ratios)
    # the default (40 elements) is within 1e-4 of the deflection (the 1 % test below)
    defl = np.linalg.norm(fine - [0, 0, L0 + D.tip_link_length])
    assert err[2] < 1e-4 * defl


@settings(max_examples=25, deadline=None)
@given(st.lists(st.floats(0.0, 827.0), min_size=3, max_size=3))
def test_invariants_for_any_pressures(kpa):
    p = np.array(kpa) * KPA
    pose = uniform_result(D, solve_uniform(D, [p]), single=True)
    assert pose.converged
    law = rod_law(D)
    taut = pose.forces_n > 0
    expected = law.tension(p, pose.mpam_lengths_m)
    assert_allclose(pose.forces_n, expected, rtol=1e-8, atol=1e-9)
    assert np.all(pose.forces_n[~taut] == 0.0)
    assert_allclose(pose.fibre_lengths_m, pose.mpam_lengths_m, rtol=1e-14)


@settings(max_examples=15, deadline=None)
@given(st.floats(50.0, 800.0), st.floats(1.0, 27.0), st.integers(0, 2))
def test_deflection_grows_with_pressure(kpa, step, k):
    lo, hi = np.zeros(3), np.zeros(3)
    lo[k], hi[k] = kpa * KPA, (kpa + step) * KPA
    st_ = solve_uniform(D, [lo, hi])
    a, b = uniform_result(D, st_).deflection_m
    assert b > a


def test_continuous_at_zero_pressure():
    straight = uniform_result(D, solve_uniform(D, [[0.0, 0.0, 0.0]]), single=True)
    assert_allclose(straight.tip_m, [0, 0, L0], atol=0)
    tips = [uniform_result(D, solve_uniform(D, [[p, 0.0, 0.0]]), single=True).tip_m
            for p in (1e-3, 1.0, 10.0)]
    gaps = [np.linalg.norm(t - straight.tip_m) for t in tips]
    # linear in the pressure near 0 (the ideal braid's force is P times geometry)
    assert gaps[0] < 1e-9
    assert gaps[2] / gaps[1] == pytest.approx(10.0, rel=0.05)


@settings(max_examples=15, deadline=None)
@given(st.floats(0.0, 827.0))
def test_equal_pressures_120_degrees_apart_do_not_bend(kpa):
    pose = uniform_result(D120, solve_uniform(D120, [[kpa * KPA] * 3]), single=True)
    assert np.hypot(*pose.tip_m[:2]) < 1e-12
    # ... but shorten the backbone by the three tensions over EA
    assert pose.tip_m[2] == pytest.approx(L0 * (1 - pose.forces_n.sum() / D.axial_rigidity),
                                        rel=1e-12)


def test_fast_table_is_within_its_measured_error_over_the_cube():
    table = RodTable(D)
    assert table.converged and table.max_twist < 1e-12
    assert table.max_error_m <= 0.05e-3
    rng = np.random.default_rng(11)
    p = rng.uniform(0, D.max_pressure, (200, 3))
    p[:50, 1] = 0.0
    ref = uniform_result(D, solve_uniform(D, p))
    err = np.linalg.norm(table.tips(p) - ref.tip_m, axis=-1)
    assert err.max() <= 0.05e-3
    one = table.tip(list(p[7]))
    assert_allclose(one, table.tips(p[7:8])[0], atol=1e-15)
    pose = table.pose(p[7])
    assert_allclose(pose.tip_m, one, atol=1e-15)
    assert pose.model == "rod" and pose.method == "fast"


def test_blocked_tip_force_holds_the_tip_on_the_axis():
    res = blocked_tip_force(D, [827 * KPA, 0.0, 0.0])
    assert res.converged
    assert np.hypot(*res.blocked.catheter_tip_m[:2]) < 1e-6
    # the force acts against the bend, in the muscle's plane
    phi = D.muscle_angles[0]
    assert_allclose(res.blocked_force_vector_n[:2] / res.blocked_force_n,
                    [-math.cos(phi), -math.sin(phi)], atol=1e-9)
    # section 5.3 measured 0.2 N; the ideal braid at a = 3.2 mm gives about that
    assert 0.1 < res.blocked_force_n < 0.4
    # the stiffness is the free tip's response to a small force
    small = solve_rod(D, [827 * KPA, 0, 0], tip_force_n=1e-3 * res.blocked_force_vector_n
                      / res.blocked_force_n)
    moved = np.linalg.norm(small.catheter_tip_m[:2] - res.free.catheter_tip_m[:2])
    assert 1e-3 / moved == pytest.approx(res.stiffness_n_per_m, rel=0.02)


@pytest.mark.parametrize("kpa", [(827, 0, 0), (413, 689.4, 0)])
def test_blocked_tip_is_on_the_axis_with_passive_muscles_pulling_back(kpa):
    # The default design's braid-energy law: the passive muscles' bladders pull back
    # unequally (G and B sit 88.5 and 127.5 deg from R), which turns the blocked rod
    # out of the free bend's plane; both lateral components must still be held at 0
    # (before the two-component refinement: 0.16 mm off for R, 1.6 mm for R + G).
    assert PAPER_PROTOTYPE.muscle.law == "braid-energy"
    res = blocked_tip_force(PAPER_PROTOTYPE, np.array(kpa) * KPA)
    assert res.converged
    assert np.hypot(*res.blocked.catheter_tip_m[:2]) < 1e-6
    assert res.blocked_force_vector_n[2] == 0.0
    assert res.blocked_force_n == pytest.approx(np.linalg.norm(res.blocked_force_vector_n))
    # it still acts against the free bend, within a few degrees of it
    free = res.free.catheter_tip_m[:2] / np.linalg.norm(res.free.catheter_tip_m[:2])
    assert -res.blocked_force_vector_n[:2] @ free / res.blocked_force_n > math.cos(math.radians(5))


def test_models_share_one_interface():
    for name in ("rod", "paper"):
        model = get_backbone_model(name)
        assert isinstance(model, BackboneModel)
        tips, conv = model.tips(D, [[689.4 * KPA, 0, 0], [0, 0, 0]])
        assert tips.shape == (2, 3) and conv.all()
        assert_allclose(tips[1], [0, 0, L0], atol=1e-12)
    pose = forward_pose(D, [689.4 * KPA, 0, 0], model="rod", fast=False,
                        tip_force_n=[0, 0, 0.01])
    assert pose.model == "rod" and pose.catheter_tip_m.shape == (3,)
    with pytest.raises(InputError, match="tip force"):
        forward_pose(D, [0, 0, 0], model="paper", tip_force_n=[0.1, 0, 0])
    with pytest.raises(InputError):
        solve_rod(D, [0, 0, 0], tip_force_n=[math.nan, 0, 0])
    with pytest.raises(InputError, match="kPa"):
        solve_rod(D, [900 * KPA, 0, 0])


def test_fk_cli_rod_and_paper(capsys, tmp_path):
    from softcath.design import save_design

    path = tmp_path / "d.toml"
    save_design(D, path)
    assert main(["fk", "--model", "rod", "--design", str(path), "--pressure-kpa", "R=689.4",
                 "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["model"] == "rod" and d["converged"] and d["residual"] < 1e-8
    assert set(d["muscles"]) == {"R", "G", "B"}
    for m in d["muscles"].values():
        assert set(m) >= {"force_n", "fibre_length_mm", "mpam_length_mm", "pressure_kpa"}
        assert m["fibre_length_mm"] == pytest.approx(m["mpam_length_mm"], rel=1e-12)
    assert len(d["catheter_tip_mm"]) == 3 and len(d["tip_mm"]) == 3
    # --model paper without --design is the paper-scheme preset (a = 4.5 mm)
    assert main(["fk", "--model", "paper", "--pressure-kpa", "R=689.4", "--json"]) == 0
    p = json.loads(capsys.readouterr().out)
    assert p["model"] == "paper" and p["catheter_tip_mm"] is None
    assert PAPER_SCHEME.muscle_offset == pytest.approx(4.5e-3)
    assert set(p["muscles"]["R"]) >= {"force_n", "fibre_length_mm", "mpam_length_mm",
                                      "iterations"}
    assert main(["fk", "--model", "paper", "--pressure-kpa", "R=500",
                 "--tip-force-n", "0.1", "0", "0"]) == 2
    assert "needs --model rod" in capsys.readouterr().err
    # the paper scheme's own options are refused on the rod (the default), not ignored
    for cmd in (["fk", "--pressure-kpa", "R=500"], ["workspace", "--samples", "3"]):
        assert main([*cmd, "--combine", "paper"]) == 2
        err = capsys.readouterr().err
        assert "--combine belong to the paper's scheme; add --model paper" in err
        assert err.count("\n") == 1
    assert main(["fk", "--pressure-kpa", "R=500", "--method", "four-bar"]) == 2
    assert "add --model paper" in capsys.readouterr().err


class _StraightModel:
    """A third backbone model for the registry test: the backbone never bends."""

    name = "straight"
    takes_wrench = False

    def pose(self, design, pressures_pa, **kw):
        return get_backbone_model("rod").pose(design, np.zeros(3), **kw)

    def tips(self, design, pressures_pa):
        p = np.asarray(pressures_pa, dtype=float).reshape(-1, 3)
        return np.tile([0.0, 0.0, design.backbone_length], (p.shape[0], 1)), np.ones(len(p), bool)


def test_a_third_model_is_one_registration(monkeypatch):
    from softcath.kinematics import BACKBONE_MODELS, models, register_backbone_model

    monkeypatch.setattr(models, "_REGISTRY", models._REGISTRY.copy())
    assert "straight" not in BACKBONE_MODELS
    register_backbone_model("straight", _StraightModel)
    assert tuple(BACKBONE_MODELS) == ("rod", "paper", "straight")     # a live view
    tips, conv = get_backbone_model("straight").tips(D, [[827 * KPA, 0, 0]])
    assert_allclose(tips, [[0, 0, L0]]) and conv.all()
    with pytest.raises(InputError, match="already registered"):
        register_backbone_model("straight", _StraightModel)
    register_backbone_model("liar", _StraightModel)
    with pytest.raises(TypeError, match="calls itself"):
        get_backbone_model("liar")
    with pytest.raises(InputError, match="straight"):    # the choices name it
        get_backbone_model("nope")
    # the string form is imported on first use, as the built-in models are
    register_backbone_model("rod2", "softcath.kinematics.rod_model:RodModel")
    with pytest.raises(TypeError, match="calls itself 'rod'"):
        get_backbone_model("rod2")


def test_tip_force_cli(capsys, tmp_path):
    from softcath.design import save_design

    path = tmp_path / "d.toml"
    save_design(D, path)
    assert main(["tip-force", "--design", str(path), "--pressure-kpa", "R=827",
                 "--tip-force-n", "0", "0.05", "0", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["converged"] and 0.1 < d["blocked_tip_force_n"] < 0.4
    assert d["tip_stiffness_n_per_mm"] > 0
    assert len(d["under_tip_force"]["catheter_tip_mm"]) == 3


def test_model_ik_on_the_rod():
    from softcath.inverse.solve import get_solver

    solver = get_solver(D, "rod")
    assert solver.forward.model == "rod"
    table = solver.forward._table()
    for target in ([4e-3, 3e-3], [-6e-3, -5e-3], [0.0, 9e-3]):
        res = solver.solve(np.array(target), "model", predict="model")
        assert res.converged
        tip = table.tip(list(res.pressures_pa))
        # the rod's own tip at the answer is the point the IK reached (model IK <= 0.1 mm)
        assert np.hypot(tip[0] - res.reached_m[0], tip[1] - res.reached_m[1]) < 0.1e-3


def test_model_ik_on_the_rod_reaches_the_bands_beside_the_rays():
    # The default design's braid-energy muscles already bend the rod at the lowest
    # working pressure (137 kPa, abstract): one muscle alone there moves the tip
    # about 2 mm (its law's onset is near 60 kPa), so a pair's second muscle cannot
    # make a small sideways move off the first one's ray, and no pair reaches
    # a band beside every ray or a disc round the rest position (45 % of these
    # targets were clamped by more than 0.1 mm, up to 2.5 mm). With the third
    # muscle held at its lowest working pressure every one is reached.
    from softcath.inverse.solve import get_solver

    design = PAPER_PROTOTYPE
    solver = get_solver(design, "rod")
    rng = np.random.default_rng(3)
    r = np.sqrt(rng.uniform(0.0, 1.0, 600)) * 8e-3     # well inside the 17 mm reach
    th = rng.uniform(0.0, 2 * math.pi, 600)
    targets = np.stack([r * np.cos(th), r * np.sin(th)], axis=1)
    res = solver.solve(targets, "model", predict="model", polish=True)
    co = np.asarray(res.cocontracted)
    # the bands are a large part of this disc: 48 % of 4,000 such targets measured
    # (docs/inverse.md, "The bands beside the rays")
    assert 0.2 < co.mean() < 0.8
    assert not np.any(res.clamped)
    miss = np.linalg.norm(res.predicted_tip_m[:, :2] - targets, axis=1)
    assert miss.max() < 0.1e-3               # model IK <= 0.1 mm (issue's target)
    p = res.pressures_pa
    # every set-point within the design's limits: off, or 137-827 kPa
    assert np.all((p == 0) | ((p >= design.min_working_pressure - 1e-6)
                              & (p <= design.max_pressure + 1e-6)))
    assert np.all(np.count_nonzero(p[co], axis=1) == 3)
    assert np.all(np.count_nonzero(p[~co], axis=1) <= 2)
    # the single-target path gives the same answer
    k = int(np.argmax(co))
    one = solver.solve(targets[k], "model", predict="model")
    assert one.cocontracted and not one.clamped
    assert np.hypot(*(one.predicted_tip_m[:2] - targets[k])) < 0.1e-3
    # a target beyond the workspace is still moved onto its edge, not co-contracted
    far = solver.solve(np.array([0.0, 40e-3]), "model", predict="model")
    assert far.clamped and not far.cocontracted
    # the paper's scheme inverts pairs only (section 5): its bands stay clamped
    paper = get_solver(design).solve(targets[co][:20], "model", predict="none")
    assert not np.any(paper.cocontracted)
    assert np.all(np.count_nonzero(paper.pressures_pa, axis=1) <= 2)


def test_polishing_on_the_rod_never_loses_the_tables_answer():
    # Polishing continues Newton on the model from the tables' answer. On the rod it
    # could stop on a worse bound: for a design working from 60 kPa one target of
    # 4,000 at (-1.42, -1.13) mm ended on the workspace's edge, 15 mm away.
    from softcath.inverse.forward import KinematicsForward
    from softcath.inverse.solve import IKSolver

    design = PAPER_PROTOTYPE.replace(min_working_pressure=60e3)
    solver = IKSolver(design, KinematicsForward(design, model="rod"), use_cache=False)
    rng = np.random.default_rng(0)
    r = np.sqrt(rng.uniform(0.0, 1.0, 4000)) * 8e-3
    th = rng.uniform(0.0, 2 * math.pi, 4000)
    targets = np.stack([r * np.cos(th), r * np.sin(th)], axis=1)
    first = solver.solve(targets, "model", predict="model")
    polished = solver.solve(targets, "model", predict="model", polish=True)
    before = np.linalg.norm(first.predicted_tip_m[:, :2] - targets, axis=1)
    after = np.linalg.norm(polished.predicted_tip_m[:, :2] - targets, axis=1)
    assert np.all(after <= before + 1e-7)     # NEWTON_TOL_M: what polishing aims at
    assert after.max() < 0.1e-3


def test_stick_and_trace_take_the_rod(capsys, tmp_path):
    from softcath.design import save_design

    path = tmp_path / "d.toml"
    save_design(D, path)
    assert main(["stick", "--model", "rod", "--design", str(path), "--x", "200", "--y", "-100",
                 "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["converged"] and d["error_to_reached_mm"] < 0.1
    assert main(["trace", "circle", "--model", "rod", "--design", str(path), "--points", "8",
                 "--json"]) == 0
    t = json.loads(capsys.readouterr().out)
    assert t["all_converged"] and len(t["points"]) == 8
    # points inside what the muscles reach (>= 137 kPa once used) are met to 0.1 mm
    assert all(p["error_mm"] < 0.1 for p in t["points"] if not p["clamped"])


def test_workspace_cli_on_the_rod(capsys, tmp_path):
    from softcath.design import save_design

    path = tmp_path / "d.toml"
    save_design(D, path)
    assert main(["workspace", "--model", "rod", "--design", str(path), "--samples", "6",
                 "--json"]) == 0
    w = json.loads(capsys.readouterr().out)
    assert w["model"] == "rod" and w["converged"] and len(w["hexagon_mm"]) == 6
    # each muscle alone at 827 kPa reaches the same distance, along its own angle
    reach = np.array(list(w["A_mm"].values()))
    assert_allclose(reach, reach[0], rtol=1e-9)
    assert_allclose(list(w["directions_deg"].values()),
                    np.degrees(np.angle(np.exp(1j * np.asarray(D.muscle_angles)))), atol=1e-6)
    one = uniform_result(D, solve_uniform(D, [[827 * KPA, 0, 0]]), single=True)
    assert reach[0] == pytest.approx(np.hypot(*one.tip_m[:2]) * 1e3, abs=0.05)


def test_fast_table_is_cached_on_disk(tmp_path, monkeypatch):
    from softcath.kinematics import rod_fast

    monkeypatch.setenv("SOFTCATH_CACHE_DIR", str(tmp_path))
    monkeypatch.setattr(rod_fast, "_TABLES", {})
    said = []
    built = rod_fast.rod_table(D, progress=said.append)
    assert said and "fast table" in said[0]              # a build says so
    name = rod_fast.cache_name(D)
    assert (tmp_path / f"{name}.npz").exists()
    assert not [f for f in tmp_path.iterdir() if f.name.startswith(".")]   # no temp left
    # a new process (an empty memory cache) reads it back without building
    monkeypatch.setattr(rod_fast, "_TABLES", {})
    said.clear()
    again = rod_fast.rod_table(D, progress=said.append)
    assert said == [] and again is not built
    p = [500 * KPA, 120 * KPA, 0.0]
    assert again.tip(p) == built.tip(p) and again.max_error_m == built.max_error_m
    # another design or law is another file; a damaged file is rebuilt, not read
    assert rod_fast.cache_name(D.replace(muscle_offset=3.0e-3)) != name
    assert rod_fast.cache_name(D, "braid-energy") != name
    (tmp_path / f"{name}.npz").write_bytes(b"PK\x03\x04 cut short")
    monkeypatch.setattr(rod_fast, "_TABLES", {})
    rebuilt = rod_fast.rod_table(D, progress=said.append)
    assert said and rebuilt.tip(p) == built.tip(p)


def test_fast_table_on_the_physical_law_is_within_the_target():
    """The braid-energy law of the physical preset has corners in pressure (the tube
    meeting the braid, a muscle going slack) that a uniform 33^3 grid misses by
    0.24 mm; the refined nodes must bring the table within the fast path's 0.05 mm."""
    from softcath.kinematics.rod_fast import rod_table

    table = rod_table(PAPER_PROTOTYPE)
    assert PAPER_PROTOTYPE.muscle.law == "braid-energy" and table.converged
    assert table.max_error_m <= 0.025e-3                  # its own check, as built
    rng = np.random.default_rng(23)
    p = rng.uniform(0, PAPER_PROTOTYPE.max_pressure, (400, 3))
    p[:100, 0] = 0.0
    p[100:200, 1:] = 0.0
    p[200:300, 2] = rng.uniform(40e3, 100e3, 100)        # the corners' band
    ref = uniform_result(PAPER_PROTOTYPE, solve_uniform(PAPER_PROTOTYPE, p))
    assert np.linalg.norm(table.tips(p) - ref.tip_m, axis=-1).max() <= 0.05e-3
