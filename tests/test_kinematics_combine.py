"""Two and three muscles: the resultant-moment pose (``combine="moment"``) and the paper's.

Section 4 assumes the backbone "is of constant length throughout the actuation";
the default combination keeps it by construction (eq. (14)-(15) and the
cantilever relation of step 4, docs/kinematics.md section 3), the paper's
steps 1-7 (``combine="paper"``) do not. The reference values here are the
paper's (section 4: backbone 45 mm, muscle angles 307.5, 219 and 75 deg) or
analytical properties of the construction (segment lengths, the cantilever
relation, limits). The MPAM model is the Table 1 test double of
test_kinematics.py, so that these tests check the kinematics alone.
"""

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose

from softcath import PAPER_PROTOTYPE
from softcath.cli import main
from softcath.errors import InputError
from softcath.kinematics import (
    COMBINE_METHODS,
    beam_gain,
    combine_moment,
    deflection_limit,
    equilibrium,
    planar_profile,
    resultant_direction,
    solve_pose,
    workspace,
)
from softcath.units import KPA, MM
from test_kinematics import table1_contraction

D = PAPER_PROTOTYPE
N, L0, A = D.segments, D.backbone_length, D.muscle_offset
PMAX = D.max_pressure  # 827 kPa, section 1 / design.py


def pose(p, **kw):
    return solve_pose(D, p, contraction=table1_contraction, **kw)


def segment_lengths(backbone):
    return np.linalg.norm(np.diff(backbone, axis=-2), axis=-1)


def random_pressures(seed, rows, active):
    """Rows with ``active`` (2 or 3) muscles pressurised at random in (0, 827] kPa."""
    rng = np.random.default_rng(seed)
    p = rng.uniform(1.0 * KPA, PMAX, (rows, 3))
    if active == 2:
        off = rng.integers(0, 3, rows)
        p[np.arange(rows), off] = 0.0
    return p


# --------------------------------------------------------------------------- inextensible

@pytest.mark.parametrize("active", [2, 3])
def test_backbone_keeps_its_length(active):
    # Section 4: each segment of the backbone is dl0 = l0 / n (l0 = 45 mm, n = 15).
    p = random_pressures(11 + active, 400, active)
    res = pose(p)
    assert_allclose(segment_lengths(res.backbone_m), L0 / N, rtol=1e-9)
    assert_allclose(segment_lengths(res.backbone_m).sum(axis=-1), L0, rtol=1e-9)
    # Hence the tip can never be farther from the base than l0 (triangle inequality).
    assert np.all(np.linalg.norm(res.tip_m, axis=-1) <= L0 * (1 + 1e-12))
    # The muscles stay at a from the backbone (the cross-section turns with it).
    assert_allclose(np.linalg.norm(res.muscles_m - res.backbone_m[:, None], axis=-1), A,
                    rtol=1e-12)
    assert np.all(res.converged) and not np.any(res.at_limit)


@settings(max_examples=40, deadline=None)
@given(st.lists(st.floats(0.0, 827.0), min_size=3, max_size=3))
def test_any_triple_keeps_the_length(kpa):
    res = pose([v * KPA for v in kpa])
    assert_allclose(segment_lengths(res.backbone_m), L0 / N, rtol=1e-9)
    assert float(np.linalg.norm(res.tip_m)) <= L0 * (1 + 1e-12)


def test_paper_construction_stretches_the_backbone():
    # The defect this option documents: steps 1-7 of section 4 superpose node
    # displacements, which do not keep the segment length. docs/kinematics.md
    # gives the figures with the improved MPAM model (G = B = 827 kPa: 54.1 mm).
    paper = pose([0.0, PMAX, PMAX], combine="paper")
    length = segment_lengths(paper.backbone_m).sum()
    assert length > 1.15 * L0
    assert float(np.linalg.norm(paper.tip_m)) > L0  # beyond the inextensible reach
    short = pose([PMAX, PMAX, 0.0], combine="paper")
    assert segment_lengths(short.backbone_m).sum() < 0.97 * L0
    moment = pose([0.0, PMAX, PMAX])
    assert moment.combine == "moment" and paper.combine == "paper"
    assert_allclose(segment_lengths(moment.backbone_m).sum(), L0, rtol=1e-12)


# --------------------------------------------------------------------------- eq. (14)-(15)

def test_bending_plane_follows_eq15():
    p = random_pressures(5, 200, 2)
    p[100:] = random_pressures(6, 100, 3)
    res = pose(p)
    lm = resultant_direction(D, res.forces_n)  # eq. (15)
    assert_allclose(res.bending_plane, lm, atol=0)
    normal = np.stack([lm[:, 1], -lm[:, 0], np.zeros(len(p))], axis=-1)  # step 5
    scale = np.linalg.norm(lm, axis=-1)[:, None]
    assert np.max(np.abs(np.einsum("rnk,rk->rn", res.backbone_m, normal)) / scale) < 1e-15
    # ... and the tip bends toward the hypothetical actuator a_r, not away from it.
    assert np.all(np.einsum("rk,rk->r", res.tip_m[:, :2], lm) > 0)


def test_equivalent_force_meets_the_cantilever_relation():
    # Step 4 of section 4 with eq. (14): c delta_e = |M| / a = |sum_k F_k u_k|.
    p = random_pressures(8, 300, 2)
    p[150:] = random_pressures(9, 150, 3)
    res = pose(p)
    ang = np.asarray(D.muscle_angles)
    m = res.forces_n @ np.stack([np.cos(ang), np.sin(ang)], axis=-1)
    feq = np.hypot(m[:, 0], m[:, 1])
    assert_allclose(res.equivalent_force_n, feq, rtol=1e-14)
    assert_allclose(beam_gain(D) * res.deflection_m, feq, rtol=1e-9)


def test_order_of_the_muscles_does_not_matter():
    # Renaming the muscles together with their angles must give the same pose.
    ang = D.muscle_angles
    for perm in ((1, 0, 2), (2, 1, 0), (1, 2, 0)):
        renamed = D.replace(muscle_angles=tuple(ang[k] for k in perm))
        for p in random_pressures(3, 6, 2).tolist() + random_pressures(4, 6, 3).tolist():
            a = pose(p)
            b = solve_pose(renamed, [p[k] for k in perm], contraction=table1_contraction)
            assert_allclose(b.backbone_m, a.backbone_m, atol=1e-15)
            assert_allclose(b.tip_m, a.tip_m, atol=1e-15)


# --------------------------------------------------------------------------- limits

@pytest.mark.parametrize("i, j", [(0, 1), (1, 0), (1, 2), (2, 1), (2, 0), (0, 2)])
def test_tends_to_the_single_muscle_as_the_other_goes_to_zero(i, j):
    p = [0.0, 0.0, 0.0]
    p[i] = 689.4 * KPA  # Table 1's pressure
    alone = pose(p)
    gaps = []
    for small in (10.0, 1.0, 0.1):
        q = list(p)
        q[j] = small * KPA
        gaps.append(np.max(np.abs(pose(q).backbone_m - alone.backbone_m)))
    # The test double's force grows linearly with pressure, and so does the gap.
    assert gaps[-1] < 1e-4 * MM
    assert gaps[0] > gaps[1] > gaps[2]


def test_three_muscles_tend_to_the_pair():
    two = pose([413 * KPA, 689.4 * KPA, 0.0])
    three = pose([413 * KPA, 689.4 * KPA, 0.01 * KPA])
    assert np.max(np.abs(three.backbone_m - two.backbone_m)) < 1e-4 * MM


def test_one_muscle_is_its_own_eq10_profile():
    for k in range(3):
        p = [0.0, 0.0, 0.0]
        p[k] = 689.4 * KPA
        moment, paper = pose(p), pose(p, combine="paper")
        assert_allclose(moment.backbone_m, paper.backbone_m, atol=0)
        assert_allclose(moment.muscles_m, paper.muscles_m, atol=0)
        la = moment.equilibria[k].muscle_length_m
        prof = planar_profile(N, L0, A, la).backbone
        e = np.array([math.cos(D.muscle_angles[k]), math.sin(D.muscle_angles[k])])
        assert_allclose(moment.backbone_m[:, :2], prof[:, :1] * e, atol=1e-15)
        assert_allclose(moment.backbone_m[:, 2], prof[:, 1], atol=1e-15)
        assert float(moment.equivalent_force_n) == moment.forces_n[k]


def test_equal_forces_on_a_pair_bend_along_the_bisector():
    # Equal pressures on R and G: the plane bisects their directions (eq. (15)).
    res = pose([689.4 * KPA, 689.4 * KPA, 0.0])
    mid = 0.5 * (D.muscle_angles[0] + D.muscle_angles[1])
    assert_allclose(res.tip_m[:2] / np.hypot(*res.tip_m[:2]), [math.cos(mid), math.sin(mid)],
                    atol=1e-12)
    # 88.5 deg apart: |u_R + u_G| = 2 cos(44.25 deg) = 1.43 times one muscle's force.
    one = pose([689.4 * KPA, 0.0, 0.0])
    ratio = float(res.equivalent_force_n) / float(one.equivalent_force_n)
    assert ratio == pytest.approx(2 * math.cos(math.radians((307.5 - 219.0) / 2)), rel=1e-12)


def test_deflection_limit_is_the_turning_point():
    u_c, d_c, u_e, d_e = deflection_limit(D)
    n, l0, a = N, L0, A

    def delta(u):
        tip = planar_profile(n, l0, a, u * l0).tip
        return float(np.hypot(tip[0], tip[1] - l0))

    assert 0.0 < u_c < 1.0 < u_e
    assert delta(u_c) == pytest.approx(d_c, rel=1e-12)
    # A maximum of delta_e(u): lower on both sides, and growing all the way from u = 1.
    for h in (1e-3, 1e-4):
        assert delta(u_c - h) < d_c and delta(u_c + h) < d_c
    grid = np.linspace(u_c, 1.0, 200)
    d = np.array([delta(v) for v in grid])
    assert np.all(np.diff(d) < 0)


def strong(p, f):
    """A load-independent muscle contracting 35 % of its length at 827 kPa (a test double)."""
    return 0.35 * D.muscle.length * np.asarray(p) / PMAX + 0.0 * np.asarray(f)


def test_beyond_the_limit_the_pose_says_so():
    # One such muscle alone bends the tip 49 mm (u = 0.65, still on the monotone
    # branch); R and G together need 1.43 times its force, more than eq. (10)
    # can balance (deflection_limit: 51.4 mm, 3.8 N).
    res = solve_pose(D, [PMAX, PMAX, 0.0], contraction=strong)
    u_c, d_c, _, _ = deflection_limit(D)
    assert beam_gain(D) * d_c < float(res.equivalent_force_n)
    assert bool(res.at_limit) and not bool(res.converged)
    assert float(res.deflection_m) == pytest.approx(d_c, rel=1e-9)
    assert_allclose(segment_lengths(res.backbone_m), L0 / N, rtol=1e-9)
    batch = solve_pose(D, np.array([[PMAX, PMAX, 0.0], [PMAX, 0.0, 0.0]]), contraction=strong)
    assert batch.at_limit.tolist() == [True, False]
    assert batch.converged.tolist() == [False, True]
    assert_allclose(batch.tip_m[0], res.tip_m, atol=1e-15)


# --------------------------------------------------------------------------- fast paths

@pytest.mark.parametrize("combine", COMBINE_METHODS)
def test_batch_equals_scalar(combine):
    p = np.concatenate([random_pressures(21, 12, 2), random_pressures(22, 12, 3),
                        [[0.0, 0.0, 0.0], [300 * KPA, 0.0, 0.0]]])
    batch = pose(p, combine=combine, chunk_size=5)
    lean = pose(p, combine=combine, polylines=False)
    for k in range(len(p)):
        one = pose(p[k], combine=combine)
        assert_allclose(batch.backbone_m[k], one.backbone_m, atol=1e-14)
        assert_allclose(batch.muscles_m[k], one.muscles_m, atol=1e-14)
        assert_allclose(batch.tangent[k], one.tangent, atol=1e-12)
        assert float(batch.equivalent_force_n[k]) == pytest.approx(float(one.equivalent_force_n),
                                                                  rel=1e-14)
    assert_allclose(lean.tip_m, batch.tip_m, atol=1e-14)


def test_scalar_inversion_matches_the_vectorised_one():
    rng = np.random.default_rng(3)
    u_c = deflection_limit(D)[0]
    forces = rng.uniform(1e-4, beam_gain(D) * deflection_limit(D)[1], 50)
    vec = combine_moment.invert_force(D, "fast", forces, np.full(50, u_c))
    one = [combine_moment.invert_force_scalar(D, "fast", float(f), u_c) for f in forces]
    assert_allclose(one, vec, atol=1e-13)
    fn = equilibrium.deflection_fn(D, "fast")
    assert_allclose(beam_gain(D) * fn(vec), forces, rtol=1e-11)


def test_reference_method_agrees_with_the_closed_form():
    p = [413 * KPA, 689.4 * KPA, 0.0]
    fast = pose(p)
    ref = solve_pose(D, p, "optimization", contraction=table1_contraction)
    # SLSQP and the closed form agree to 1e-6 mm per profile (docs/kinematics.md);
    # the equilibria are the same iteration on either.
    assert_allclose(ref.tip_m, fast.tip_m, atol=1e-5 * MM)


def test_workspace_corners_follow_the_combination():
    for combine in COMBINE_METHODS:
        ws = workspace(D, samples=4, contraction=table1_contraction, combine=combine)
        assert ws.combine == combine and ws.at_limit == 0 and ws.converged
        for k, (i, j) in enumerate(((0, 1), (1, 2), (2, 0))):
            p = [0.0, 0.0, 0.0]
            p[i] = p[j] = PMAX
            tip = pose(p, combine=combine).tip_m
            assert_allclose(ws.pair_corners_m[k], tip[:2], atol=1e-13)
    moment = workspace(D, samples=4, contraction=table1_contraction)
    assert np.max(np.linalg.norm(moment.tips_m, axis=1)) <= L0 * (1 + 1e-12)


def test_bad_combine():
    with pytest.raises(InputError, match="combine"):
        pose([100 * KPA, 100 * KPA, 0.0], combine="sum")
    with pytest.raises(InputError, match="combine"):
        workspace(D, samples=2, contraction=table1_contraction, combine="sum")


# --------------------------------------------------------------------------- command line

def test_fk_combine_flag(capsys, monkeypatch):
    monkeypatch.setattr(equilibrium, "default_contraction",
                        lambda design, method="fast", model="improved": table1_contraction)
    args = ["fk", "--model", "paper", "--pressure-kpa", "G=827", "--pressure-kpa", "B=827",
            "--json"]
    assert main(args) == 0
    moment = json.loads(capsys.readouterr().out)
    assert main([*args, "--combine", "paper"]) == 0
    paper = json.loads(capsys.readouterr().out)
    assert moment["combine"] == "moment" and paper["combine"] == "paper"
    assert moment["backbone_length_mm"] == pytest.approx(45.0, rel=1e-9)  # section 4
    assert paper["backbone_length_mm"] > 50.0
    assert moment["at_geometric_limit"] is False
    assert moment["equivalent_force_n"] == pytest.approx(paper["equivalent_force_n"])
    with pytest.raises(SystemExit) as stop:  # argparse's choices
        main(["fk", "--pressure-kpa", "R=100", "--combine", "sum"])
    assert stop.value.code == 2 and "combine" in capsys.readouterr().err
    assert main(["workspace", "--model", "paper", "--samples", "3", "--combine", "paper"]) == 0
    assert "paper" in capsys.readouterr().out
