"""Forward kinematics with the paper's MPAM model (softcath.mpam "improved"): Table 1 and
the other figures sections 4 and 5 state.
"""

import json

import numpy as np
import pytest
from numpy.testing import assert_allclose

from softcath import PAPER_SCHEME, mpam
from softcath.cli import main
from softcath.kinematics import (
    beam_gain,
    deflection_limit,
    single_muscle_curve,
    solve_equilibrium,
    solve_pose,
    workspace,
)
from softcath.kinematics.equilibrium import default_contraction
from softcath.units import KPA, MM

D = PAPER_SCHEME


@pytest.fixture(scope="module")
def table1():
    return solve_equilibrium(D, 689.4 * KPA)


def test_table1_first_pass(table1):
    first = table1.iterations[0]
    # Table 1, row 1: Delta = 7.6 mm at no load, delta_e = 22.8 mm, F* = 1.69 N.
    assert first.contraction_m == pytest.approx(7.6 * MM, rel=0.10)
    assert first.deflection_m == pytest.approx(22.8 * MM, rel=0.10)
    assert first.force_star_n == pytest.approx(1.69, rel=0.10)


def test_table1_converged(table1):
    # Table 1, rows 2-3: Delta = 6.9 mm, delta_e = 20.4 mm, F* = 1.51 N.
    assert table1.converged
    assert table1.contraction_m == pytest.approx(6.9 * MM, rel=0.10)
    assert table1.deflection_m == pytest.approx(20.4 * MM, rel=0.10)
    assert table1.force_n == pytest.approx(1.51, rel=0.10)


@pytest.mark.xfail(strict=True, reason=(
    "the improved MPAM model contracts 5.15 mm free at 413 kPa; the equilibrium is then "
    "delta_e = 10.8 mm, F = 0.80 N against the paper's 15.8 mm, 1.17 N "
    "(docs/kinematics.md, 'With the paper's MPAM model')"))
def test_section41_413kpa():
    # Section 4.1: "the deformation and axial force for a 413 kPa pressure input are
    # 15.8 mm and 1.17 N".
    e = solve_equilibrium(D, 413 * KPA)
    assert e.converged
    assert e.deflection_m == pytest.approx(15.8 * MM, rel=0.10)
    assert e.force_n == pytest.approx(1.17, rel=0.10)


@pytest.mark.xfail(strict=True, reason=(
    "one muscle at 827 kPa gives 20.5 mm from the axis (22.3 mm from the initial tip) with "
    "the improved MPAM model and the 45 mm backbone; the paper's 25 mm is measured at the "
    "tip of a catheter that extends past the end-effector (Fig. 19-20)"))
def test_largest_deflection_at_827kpa():
    # Section 5.1: "a maximum deflection of about 25 mm from the axis at 827 kPa".
    curve = single_muscle_curve(D, 0, [827 * KPA])
    assert curve.radial_m[0] == pytest.approx(25 * MM, rel=0.10)


def test_deflection_monotonic_above_critical_pressure():
    pc = float(mpam.get_model("improved").critical_pressure(D.muscle, 0.0))
    p = np.linspace(max(pc, 1.0) * 1.05, 827 * KPA, 40)
    curve = single_muscle_curve(D, 2, p)
    assert curve.converged.all()
    assert np.all(np.diff(curve.deflection_m) > 0)


def test_reference_method_matches_fast_with_the_same_mpam():
    # Same MPAM function for both, so the difference is the segment solver's alone.
    direct = default_contraction(D, "optimization")
    fast = solve_pose(D, [689.4 * KPA, 0, 0], contraction=direct)
    ref = solve_pose(D, [689.4 * KPA, 0, 0], "optimization", contraction=direct)
    assert np.max(np.abs(fast.backbone_m - ref.backbone_m)) < 1e-6 * MM
    # The default fast path reads the MPAM's bicubic table (about 1 um from the direct
    # solve, softcath.mpam.fast): the pose moves by a few um at most.
    table = solve_pose(D, [689.4 * KPA, 0, 0])
    assert np.max(np.abs(table.backbone_m - fast.backbone_m)) < 0.02 * MM


def test_batch_equals_scalar_with_mpam():
    rng = np.random.default_rng(3)
    p = rng.uniform(0, 827 * KPA, (6, 3))
    p[0, 1:] = 0
    p[1, 2] = 0
    batch = solve_pose(D, p)
    for k in range(p.shape[0]):
        assert_allclose(batch.backbone_m[k], solve_pose(D, p[k]).backbone_m, atol=1e-12)


def test_workspace_with_mpam():
    ws = workspace(D, samples=20)
    assert ws.converged
    alone = single_muscle_curve(D, 0, [D.max_pressure])
    assert_allclose(ws.A_m, alone.radial_m[0], rtol=1e-12)
    assert ws.max_deflection_m >= float(alone.deflection_m[0]) - 1e-15


def test_fk_command_table1(capsys):
    assert main(["fk", "--model", "paper", "--pressure-kpa", "R=689.4", "--design",
                 "paper_scheme", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    rows = data["muscles"]["R"]["iterations"]
    assert rows[0]["deflection_mm"] == pytest.approx(22.8, rel=0.10)
    assert data["deflection_mm"] == pytest.approx(20.4, rel=0.10)


def _length_mm(pose):
    return float(np.sum(np.linalg.norm(np.diff(pose.backbone_m, axis=0), axis=1))) / MM


def test_two_muscles_with_mpam_keep_the_backbone():
    # Section 4: the backbone (45 mm, section 4.1) keeps its length. The paper's
    # steps 1-7 do not: docs/kinematics.md records 54.06 mm (G = B = 827 kPa) and
    # 42.28 mm (R = G = 827 kPa) with this model; checked to 0.1 % so that a change
    # to the documented figures shows up here.
    pmax = D.max_pressure
    for p, paper_mm in (([0.0, pmax, pmax], 54.06), ([pmax, pmax, 0.0], 42.28)):
        moment = solve_pose(D, p)
        assert _length_mm(moment) == pytest.approx(45.0, rel=1e-9)
        assert float(np.linalg.norm(moment.tip_m)) <= 45.0 * MM * (1 + 1e-12)
        assert moment.converged and not moment.at_limit
        paper = solve_pose(D, p, combine="paper")
        assert _length_mm(paper) == pytest.approx(paper_mm, rel=1e-3)
    # The prototype's largest equivalent force (R + G at 827 kPa, 2.37 N in the docs)
    # stays below what eq. (10)'s geometry can balance (deflection_limit).
    rg = solve_pose(D, [pmax, pmax, 0.0])
    assert float(rg.equivalent_force_n) < beam_gain(D) * deflection_limit(D)[1]
