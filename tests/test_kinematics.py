"""Forward kinematics (paper, section 4): segment solver, equilibrium, poses, workspace.

Most tests inject the MPAM contraction so that they test the kinematics alone:
``table1_contraction`` is a test double (not an MPAM model) that passes
through Table 1's two stated points at 689.4 kPa, 7.6 mm at no load and 6.9 mm
under 1.69 N, linear in the load, and scales linearly with pressure elsewhere.
test_kinematics_mpam.py runs the same checks with the real MPAM model.
"""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose

from softcath import PAPER_SCHEME
from softcath.errors import InputError
from softcath.kinematics import (
    beam_gain,
    constant_curvature_profile,
    fourbar_angles,
    planar_profile,
    resultant_direction,
    single_muscle_curve,
    solve_equilibrium,
    solve_equilibrium_batch,
    solve_pose,
    workspace,
)
from softcath.kinematics import segments as seg
from softcath.kinematics.equilibrium import DeflectionTable
from softcath.units import KPA, MM

D = PAPER_SCHEME
N, L0, A = D.segments, D.backbone_length, D.muscle_offset

# Table 1 (section 4.1): 7.6 mm free, 6.9 mm under 1.69 N, at 689.4 kPa.
_SLOPE = (7.6 - 6.9) / 1.69  # mm per N


def table1_contraction(p, f):
    """Test double through Table 1's two points (see the module docstring)."""
    return (7.6 - _SLOPE * np.asarray(f)) * MM * np.asarray(p) / (689.4 * KPA)


def deflection_of(profile) -> float:
    tip = profile.tip
    return float(np.hypot(tip[..., 0], tip[..., 1] - L0))


# --------------------------------------------------------------------------- segment solver

def test_table1_geometry_first_pass():
    # Table 1, row 1: l_a = 45 - 7.6 = 37.4 mm gives delta_e = 22.8 mm (15 segments).
    prof = planar_profile(N, L0, A, 37.4 * MM)
    assert deflection_of(prof) == pytest.approx(22.8 * MM, rel=0.10)
    # docs/design-gaps.md (forward kinematics): eq. (10)'s closed form with a = 4.5 mm and
    # the 45 mm backbone gives 22.7 mm.
    assert deflection_of(prof) == pytest.approx(22.7 * MM, abs=0.05 * MM)
    assert prof.tip[0] > 0  # toward the muscle
    assert prof.clamped == 0


def test_constraints_of_eq10_hold():
    # Eq. (10): every backbone segment dl0, every muscle segment dla, every link a.
    la = 37.4 * MM
    prof = planar_profile(N, L0, A, la)
    assert_allclose(np.linalg.norm(np.diff(prof.backbone, axis=0), axis=1), L0 / N, atol=1e-15)
    assert_allclose(np.linalg.norm(np.diff(prof.muscle, axis=0), axis=1), la / N, atol=1e-15)
    assert_allclose(np.linalg.norm(prof.backbone - prof.muscle, axis=1), A, atol=1e-15)
    assert prof.residual < 1e-14


def test_unactuated_is_straight():
    prof = planar_profile(N, L0, A, L0)
    assert_allclose(prof.tip, [0.0, L0], atol=1e-15)


@settings(max_examples=6, deadline=None)
@given(ratio=st.floats(0.8, 0.99) | st.floats(1.01, 1.04), n=st.sampled_from([10, 15, 30]))
def test_fast_matches_slsqp_reference(ratio, n):
    # The closed form must agree with the paper's SLSQP solve to 1e-6 mm. Within 1 % of
    # the straight length SLSQP itself stops short (its start violates the constraints by
    # only ~(dl0 - dla)^2): see test_near_straight_fast_is_the_more_exact.
    fast = planar_profile(n, L0, A, ratio * L0)
    ref = planar_profile(n, L0, A, ratio * L0, "optimization")
    assert fast.clamped == 0
    assert np.max(np.abs(fast.backbone - ref.backbone)) < 1e-6 * MM
    assert np.max(np.abs(fast.muscle - ref.muscle)) < 1e-6 * MM


def test_near_straight_fast_is_the_more_exact():
    la = 0.999 * L0
    fast = planar_profile(10, L0, A, la)
    ref = planar_profile(10, L0, A, la, "optimization")
    assert np.max(np.abs(fast.backbone - ref.backbone)) < 1e-4 * MM
    assert fast.residual < 1e-15 and fast.residual <= ref.residual


def test_clamped_segment_matches_slsqp():
    # One segment of 45 mm with a = 4.5 mm cannot close the triangle (|dl0 - a| > d):
    # the degenerate branch of the closed form must still be eq. (10)'s minimum.
    fast = planar_profile(1, L0, A, 37.4 * MM)
    ref = planar_profile(1, L0, A, 37.4 * MM, "optimization")
    assert fast.clamped == 1
    assert np.max(np.abs(fast.backbone - ref.backbone)) < 1e-6 * MM


def test_clamped_segments_reach_the_lower_minimum():
    # Three segments and 25 % contraction fold the backbone (segments clamp); eq. (10) then
    # has several local minima and SLSQP may stop in another one: the closed form's
    # objective |X_a^{i+1} - x_a^{i+1}| must be no larger than the reference's.
    la = 0.75 * L0
    fast = planar_profile(3, L0, A, la)
    ref = planar_profile(3, L0, A, la, "optimization")
    assert fast.clamped > 0

    def objective(p):
        b, m = p.backbone, p.muscle
        v = (b[-2] - b[-3]) / np.linalg.norm(b[-2] - b[-3])
        return np.linalg.norm(m[-2] + la / 3 * v - m[-1])

    assert np.max(np.abs(fast.backbone[:-1] - ref.backbone[:-1])) < 1e-6 * MM
    assert objective(fast) <= objective(ref) + 1e-12


def test_scalar_math_path_equals_numpy_batch():
    la = np.linspace(0.6, 1.05, 23) * L0
    back, musc, _ = seg.profile_numpy(N, L0, A, la)
    for k, v in enumerate(la):
        b, m, _ = seg.profile_math(N, L0, A, float(v))
        assert_allclose(np.reshape(b, (-1, 2)), back[k], atol=1e-16)
        assert_allclose(np.reshape(m, (-1, 2)), musc[k], atol=1e-16)


def test_fourbar_form_as_printed():
    la = 37.4 * MM
    alpha, beta = fourbar_angles(N, L0, A, la)
    dl0, dla = L0 / N, la / N
    # Eq. (11), both equations.
    assert dl0 * np.sin(alpha) + A * np.cos(beta) == pytest.approx(A, abs=1e-15)
    assert dl0 * np.cos(alpha) - A * np.sin(beta) == pytest.approx(dla, abs=1e-15)
    prof = planar_profile(N, L0, A, la, "four-bar")
    # Eq. (13) in closed form: sum_{k=1..n} sin(k a) = sin(n a / 2) sin((n + 1) a / 2) / sin(a / 2).
    a = float(alpha)
    s = math.sin(N * a / 2) / math.sin(a / 2)
    assert prof.tip[0] == pytest.approx(dl0 * s * math.sin((N + 1) * a / 2), rel=1e-12)
    assert prof.tip[1] == pytest.approx(dl0 * s * math.cos((N + 1) * a / 2), rel=1e-12)
    # docs/design-gaps.md: as printed, eq. (11)-(13) give 3.4 mm for Table 1's first pass.
    assert deflection_of(prof) < 6 * MM


def test_constant_curvature_is_an_arc():
    la = 37.4 * MM
    prof = constant_curvature_profile(N, L0, A, la)
    kappa = (L0 - la) / (A * L0)
    centre = np.array([1 / kappa, 0.0])
    assert_allclose(np.linalg.norm(prof.backbone - centre, axis=1), 1 / kappa, rtol=1e-12)
    assert_allclose(np.linalg.norm(prof.muscle - centre, axis=1), 1 / kappa - A, rtol=1e-12)
    # The muscle fibre of that arc has length l_a (angle kappa l0 at radius 1/kappa - a).
    assert (1 / kappa - A) * kappa * L0 == pytest.approx(la, rel=1e-12)


def test_deflection_table_matches_closed_form():
    table = DeflectionTable(N, L0, A)
    assert table.max_error < 1e-11
    u = np.random.default_rng(1).uniform(table.u_lo, table.u_hi, 500)
    assert np.max(np.abs(table(u) - table.exact(u))) < 1e-11
    assert all(abs(table.scalar(float(v)) - w) < 1e-11 for v, w in zip(u[:50], table(u[:50]),
                                                                      strict=True))


def test_segment_bad_input():
    with pytest.raises(InputError, match="segments"):
        planar_profile(0, L0, A, L0)
    with pytest.raises(InputError, match="muscle length"):
        planar_profile(N, L0, A, -1 * MM)
    with pytest.raises(InputError, match="segment method"):
        planar_profile(N, L0, A, L0, "magic")


# --------------------------------------------------------------------------- equilibrium

def test_beam_gain_from_the_stated_stiffness():
    # Section 4: 0.1 N at the tip gives 15 mm over L = 50 mm, F = M / a with a = 4.5 mm:
    # F*/delta_e = 3 EI / (L^2 a) = 0.1 N L / (15 mm a) = 0.0741 N/mm.
    assert beam_gain(D) * MM == pytest.approx(0.1 * 50 / (15 * 4.5), rel=1e-9)


def test_table1_iterations_with_table1_contraction():
    e = solve_equilibrium(D, 689.4 * KPA, table1_contraction)
    first, second = e.iterations[0], e.iterations[1]
    # Table 1 row 1: F = 0, Delta = 7.6 mm, delta_e = 22.8 mm, F* = 1.69 N.
    assert first.force_n == 0.0
    assert first.contraction_m == pytest.approx(7.6 * MM, rel=1e-12)
    assert first.deflection_m == pytest.approx(22.8 * MM, rel=0.10)
    assert first.force_star_n == pytest.approx(1.69, rel=0.10)
    # Row 2 is the load of row 1.
    assert second.force_n == first.force_star_n
    # Converged (rows 2-3): Delta = 6.9 mm, delta_e = 20.4 mm, F* = 1.51 N.
    assert e.converged
    assert e.contraction_m == pytest.approx(6.9 * MM, rel=0.10)
    assert e.deflection_m == pytest.approx(20.4 * MM, rel=0.10)
    assert e.force_n == pytest.approx(1.51, rel=0.10)
    assert e.residual < 1e-6
    # F* = c delta_e in every row (section 4, step 4).
    for step in e.iterations:
        assert step.force_star_n == pytest.approx(beam_gain(D) * step.deflection_m, rel=1e-12)


def test_accelerated_and_plain_iterations_agree():
    fast = solve_equilibrium(D, 689.4 * KPA, table1_contraction)
    plain = solve_equilibrium(D, 689.4 * KPA, table1_contraction, accelerate=False)
    assert plain.converged and fast.converged
    assert len(fast.iterations) < len(plain.iterations)
    assert fast.deflection_m == pytest.approx(plain.deflection_m, abs=1e-8 * MM * 1e3)


def test_reference_equilibrium_matches_fast():
    fast = solve_equilibrium(D, 689.4 * KPA, table1_contraction)
    ref = solve_equilibrium(D, 689.4 * KPA, table1_contraction, method="optimization")
    assert ref.converged
    assert abs(fast.deflection_m - ref.deflection_m) < 1e-6 * MM
    assert abs(fast.contraction_m - ref.contraction_m) < 1e-6 * MM


def test_batch_equilibrium_equals_scalar():
    p = np.array([150.0, 300.0, 551.6, 689.4, 827.0]) * KPA
    batch = solve_equilibrium_batch(D, p, table1_contraction)
    for k, v in enumerate(p):
        e = solve_equilibrium(D, float(v), table1_contraction)
        assert batch.deflection_m[k] == pytest.approx(e.deflection_m, rel=1e-12)
        assert batch.force_n[k] == pytest.approx(e.force_n, rel=1e-12)
        assert batch.iterations[k] == len(e.iterations)


def test_equilibrium_refuses_unsafe_pressure():
    with pytest.raises(InputError, match="kPa"):
        solve_equilibrium(D, 900 * KPA, table1_contraction)
    with pytest.raises(InputError, match="finite"):
        solve_equilibrium(D, float("nan"), table1_contraction)


# --------------------------------------------------------------------------- poses

def _triple(**kpa):
    return [kpa.get(n, 0.0) * KPA for n in "RGB"]


@pytest.mark.parametrize("k", [0, 1, 2])
def test_single_muscle_bends_toward_itself_in_its_plane(k):
    p = [0.0, 0.0, 0.0]
    p[k] = 689.4 * KPA
    pose = solve_pose(D, p, contraction=table1_contraction)
    phi = D.muscle_angles[k]
    e = np.array([math.cos(phi), math.sin(phi)])
    tip = pose.tip_m[:2]
    assert tip @ e > 10 * MM  # toward its own side
    assert abs(tip[0] * e[1] - tip[1] * e[0]) < 1e-12  # in the plane of its angle
    assert np.max(np.abs(pose.backbone_m[:, :2] @ np.array([-e[1], e[0]]))) < 1e-12
    assert_allclose(pose.bending_plane, e, atol=1e-15)
    assert pose.converged
    # All three muscles stay at a from the backbone.
    assert_allclose(np.linalg.norm(pose.muscles_m - pose.backbone_m, axis=-1), A, rtol=1e-12)
    assert pose.equilibria[k] is not None
    assert [e_ is None for e_ in pose.equilibria].count(True) == 2


def test_rotating_the_muscle_angles_rotates_the_pose():
    turn = math.radians(40.0)
    rotated = D.replace(muscle_angles=tuple(a + turn for a in D.muscle_angles))
    c, s = math.cos(turn), math.sin(turn)
    rot = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    for kpa in (dict(R=689.4), dict(R=413, G=689.4), dict(R=300, G=500, B=700)):
        a = solve_pose(D, _triple(**kpa), contraction=table1_contraction)
        b = solve_pose(rotated, _triple(**kpa), contraction=table1_contraction)
        assert_allclose(b.backbone_m, a.backbone_m @ rot.T, atol=1e-12)
        assert_allclose(b.muscles_m, a.muscles_m @ rot.T, atol=1e-12)


def test_deflection_grows_with_pressure():
    p = np.linspace(50, 827, 30) * KPA
    curve = single_muscle_curve(D, 0, p, contraction=table1_contraction)
    assert np.all(np.diff(curve.deflection_m) > 0)
    assert np.all(np.diff(curve.radial_m) > 0)


def test_paper_bending_plane_eq15():
    # Section 4.1: F_1 = 1.51 N (689 kPa) and F_2 = 1.17 N (413 kPa) give l_r = -0.17,
    # m_r = -0.7 and a plane at 13.3 deg to j. Those numbers follow with 1.51 N on G and
    # 1.17 N on R (the case of Fig. 18: G at 689.4 kPa, R at 413 kPa).
    lm = resultant_direction(D, [1.17, 1.51, 0.0])
    assert lm[0] == pytest.approx(-0.17, abs=0.005)
    assert lm[1] == pytest.approx(-0.70, abs=0.005)
    angle = math.degrees(math.acos(abs(lm[1]) / math.hypot(*lm)))
    assert angle == pytest.approx(13.3, rel=0.10)  # we get 13.8 deg (docs/kinematics.md)


def test_two_muscles_tip_in_bending_plane_and_order_free():
    pose = solve_pose(D, _triple(R=413, G=689.4), contraction=table1_contraction)
    lr, mr = pose.bending_plane
    normal = np.array([mr, -lr, 0.0])  # step 5 of section 4
    assert abs(pose.backbone_m @ normal).max() < 1e-12
    # Renaming the muscles (swap R and G with their angles) gives the same pose.
    ang = D.muscle_angles
    swapped = D.replace(muscle_angles=(ang[1], ang[0], ang[2]))
    other = solve_pose(swapped, _triple(R=689.4, G=413), contraction=table1_contraction)
    assert_allclose(other.backbone_m, pose.backbone_m, atol=1e-12)


def test_two_muscles_continuous_at_zero():
    alone = solve_pose(D, _triple(R=689.4), contraction=table1_contraction)
    for small in (1e-3, 1e-1, 1.0):
        near = solve_pose(D, _triple(R=689.4, G=small), contraction=table1_contraction)
        assert np.max(np.abs(near.backbone_m - alone.backbone_m)) < 0.05 * MM * small + 1e-9
    near = solve_pose(D, _triple(R=1e-3, G=689.4), contraction=table1_contraction)
    g = solve_pose(D, _triple(G=689.4), contraction=table1_contraction)
    assert np.max(np.abs(near.backbone_m - g.backbone_m)) < 1e-6


def test_three_muscles_extend_two_and_cancel():
    two = solve_pose(D, _triple(R=413, G=689.4), contraction=table1_contraction)
    three = solve_pose(D, _triple(R=413, G=689.4, B=0.01), contraction=table1_contraction)
    assert np.max(np.abs(three.backbone_m - two.backbone_m)) < 1e-3 * MM
    # Equal pressures: the moments nearly cancel (the angles are not 120 deg apart).
    equal = solve_pose(D, _triple(R=689.4, G=689.4, B=689.4), contraction=table1_contraction)
    single = solve_pose(D, _triple(R=689.4), contraction=table1_contraction)
    assert equal.deflection_m < 0.6 * single.deflection_m
    lm = equal.bending_plane
    # Equal forces: eq. (15) extended is the mean of the three directions.
    assert_allclose(lm, [sum(math.cos(a) for a in D.muscle_angles) / 3,
                         sum(math.sin(a) for a in D.muscle_angles) / 3], rtol=1e-12)


def test_batch_equals_scalar():
    rng = np.random.default_rng(7)
    p = rng.uniform(0, 827 * KPA, (24, 3))
    p[::3, 1] = 0.0
    p[::4, 2] = 0.0
    p[::5, :2] = 0.0
    batch = solve_pose(D, p, contraction=table1_contraction, chunk_size=7)
    for k in range(p.shape[0]):
        one = solve_pose(D, p[k], contraction=table1_contraction)
        assert_allclose(batch.backbone_m[k], one.backbone_m, atol=1e-13)
        assert_allclose(batch.muscles_m[k], one.muscles_m, atol=1e-13)
        assert batch.deflection_m[k] == pytest.approx(float(one.deflection_m), abs=1e-13)
    lean = solve_pose(D, p, contraction=table1_contraction, polylines=False)
    assert lean.backbone_m is None and lean.muscles_m is None
    assert_allclose(lean.tip_m, batch.tip_m, atol=0)
    spine = solve_pose(D, p, contraction=table1_contraction, muscles=False)
    assert spine.muscles_m is None
    assert_allclose(spine.backbone_m, batch.backbone_m, atol=0)


def test_methods_share_the_pose_pipeline():
    fast = solve_pose(D, _triple(R=689.4), contraction=table1_contraction)
    four = solve_pose(D, _triple(R=689.4), "four-bar", contraction=table1_contraction)
    assert four.deflection_m < 0.3 * fast.deflection_m  # docs/kinematics.md: the printed form
    assert solve_pose(D, _triple(), contraction=table1_contraction).deflection_m == 0.0


@pytest.mark.parametrize("bad, match", [
    (_triple(R=900), "out of range"),
    (_triple(R=-1), "out of range"),
    ([float("nan"), 0, 0], "finite"),
    ([1.0, 2.0], "shape"),
])
def test_pose_bad_input(bad, match):
    with pytest.raises(InputError, match=match):
        solve_pose(D, bad, contraction=table1_contraction)


def test_pose_bad_segments_and_method():
    with pytest.raises(InputError, match="segments"):
        solve_pose(D, _triple(R=100), segments=0, contraction=table1_contraction)
    with pytest.raises(InputError, match="method"):
        solve_pose(D, _triple(R=100), "spline", contraction=table1_contraction)


# --------------------------------------------------------------------------- workspace

def test_workspace_hexagon():
    ws = workspace(D, samples=12, contraction=table1_contraction)
    assert ws.pressures_pa.shape == (3 * 144, 3)
    # e_i along the muscle angles (one muscle bends toward itself), A_i from one muscle alone.
    assert_allclose(np.cos(ws.directions_rad), np.cos(D.muscle_angles), atol=1e-12)
    assert_allclose(np.sin(ws.directions_rad), np.sin(D.muscle_angles), atol=1e-12)
    alone = single_muscle_curve(D, 1, [D.max_pressure], contraction=table1_contraction)
    assert_allclose(ws.A_m, alone.radial_m[0], rtol=1e-12)
    # Six vertices, counter-clockwise (positive area), A_i e_i at even positions.
    x, y = ws.hexagon_m[:, 0], ws.hexagon_m[:, 1]
    assert 0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y) > 0
    assert_allclose(np.hypot(x[::2], y[::2]), ws.A_m, rtol=1e-12)
    assert ws.max_deflection_m >= float(alone.deflection_m[0]) - 1e-15
    assert ws.converged


def test_workspace_corners_are_poses():
    ws = workspace(D, samples=5, contraction=table1_contraction)
    pmax = D.max_pressure
    for k, (i, j) in enumerate(((0, 1), (1, 2), (2, 0))):
        p = [0.0, 0.0, 0.0]
        p[i] = p[j] = pmax
        tip = solve_pose(D, p, contraction=table1_contraction).tip_m
        assert_allclose(ws.pair_corners_m[k], tip[:2], atol=1e-13)
