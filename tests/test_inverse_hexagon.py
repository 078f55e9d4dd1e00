"""The projected hexagon, its sectors, eq. (18) and the clamp of Fig. 25 (no forward model)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from softcath.errors import InputError
from softcath.inverse.hexagon import (
    SECTOR_NAMES,
    SECTOR_PAIRS,
    ProjectedWorkspace,
    clamp_reference,
    decompose_reference,
    sector_of_reference,
)

# Section 4: R, G, B at 307.5, 219 and 75 degrees from +i.
PAPER_ALPHA = np.radians([307.5, 219.0, 75.0])
REACH = np.array([25e-3, 23e-3, 24e-3])  # about 25 mm (section 5.1, Fig. 20)
WS = ProjectedWorkspace(REACH, PAPER_ALPHA)

coord = st.floats(-0.06, 0.06, allow_nan=False, allow_subnormal=False)


def test_sector_names_follow_the_paper():
    # Section 5.1: S_i spanned by e_i, e_j with j = 2, 3, 1.
    assert SECTOR_PAIRS == ((0, 1), (1, 2), (2, 0))
    assert SECTOR_NAMES == ("R-G", "G-B", "B-R")


def test_vertices():
    # Section 5.1: vertices A_i e_i and A_i e_i + A_j e_j, counter-clockwise from A_R e_R,
    # evaluated by hand for 25, 23, 24 mm at 307.5, 219, 75 deg (mm, 4 decimals):
    # 25 (cos 307.5, sin 307.5) = (15.2190, -19.8338), etc.
    expected_mm = [(15.2190, -19.8338), (-2.6553, -34.3082), (-17.8744, -14.4744),
                   (-11.6627, 8.7079), (6.2117, 23.1822), (21.4307, 3.3484)]
    np.testing.assert_allclose(WS.vertices_m * 1e3, expected_mm, atol=1e-4)


def test_symmetric_hexagon_is_regular():
    # Analytical: equal reaches A at 120 degree spacing: |A e_i + A e_j| = 2 A cos(60 deg) = A,
    # so all six vertices lie on the circle of radius A and the inradius is A cos(30 deg).
    ws = ProjectedWorkspace([0.02] * 3, np.radians([90, 210, 330]))
    np.testing.assert_allclose(np.linalg.norm(ws.vertices_m, axis=1), 0.02, rtol=1e-12)
    assert ws.radius_m == pytest.approx(0.02, rel=1e-12)
    assert ws.inradius_m == pytest.approx(0.02 * math.cos(math.radians(30)), rel=1e-12)


def test_stick_scale_section_5_2():
    # max{A_i, ||A_i e_i + A_j e_j||} / 512. For the paper's angles, the R-G
    # sector spans 88.5 degrees: |A_R e_R + A_G e_G|^2 = A_R^2 + A_G^2 + 2 A_R A_G cos(88.5 deg).
    rg = math.sqrt(25**2 + 23**2 + 2 * 25 * 23 * math.cos(math.radians(88.5)))
    gb = math.sqrt(23**2 + 24**2 + 2 * 23 * 24 * math.cos(math.radians(144.0)))
    br = math.sqrt(24**2 + 25**2 + 2 * 24 * 25 * math.cos(math.radians(127.5)))
    expected = max(25, 23, 24, rg, gb, br) * 1e-3
    assert WS.radius_m == pytest.approx(expected, rel=1e-12)
    assert WS.stick_scale_m() == pytest.approx(expected / 512, rel=1e-12)


def test_sector_spans():
    np.testing.assert_allclose([math.degrees(WS.sector_span_rad(k)) for k in range(3)],
                               [88.5, 144.0, 127.5], rtol=1e-12)


def test_eq18_decomposition_reconstructs():
    # Eq. (18) is exact: a_i e_i + a_j e_j = v.
    v = np.array([0.004, -0.011])
    for i, j in SECTOR_PAIRS:
        a_i, a_j = decompose_reference(v, PAPER_ALPHA[i], PAPER_ALPHA[j])
        back = a_i * np.array([math.cos(PAPER_ALPHA[i]), math.sin(PAPER_ALPHA[i])]) + \
            a_j * np.array([math.cos(PAPER_ALPHA[j]), math.sin(PAPER_ALPHA[j])])
        np.testing.assert_allclose(back, v, atol=1e-17)


@settings(max_examples=300, deadline=None)
@given(coord, coord)
def test_fast_matches_reference(x, y):
    v = np.array([x, y])
    dec = WS.decompose(v)
    k = int(dec.sector)
    # Same sector as the paper's angle test, except exactly on a boundary ray,
    # where both neighbours are right; then the coefficients agree anyway.
    k_ref = sector_of_reference(v, PAPER_ALPHA, tol=1e-9)
    i, j = SECTOR_PAIRS[k]
    a_ref = decompose_reference(dec.reached_m, PAPER_ALPHA[i], PAPER_ALPHA[j])
    if k != k_ref:
        assert min(a_ref) == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose([dec.deflections_m[i], dec.deflections_m[j]], a_ref,
                               atol=1e-15)
    assert dec.deflections_m[3 - i - j] == 0.0
    reached, clamped = clamp_reference(v, REACH, PAPER_ALPHA)
    assert bool(dec.clamped) == clamped or abs(float(dec.scale) - 1) < 1e-12
    np.testing.assert_allclose(dec.reached_m, reached, atol=1e-15)


@settings(max_examples=200, deadline=None)
@given(coord, coord)
def test_clamp_keeps_direction_and_lands_on_boundary(x, y):
    v = np.array([x, y])
    dec = WS.decompose(v)
    if not dec.clamped:
        np.testing.assert_array_equal(dec.reached_m, v)
        assert dec.scale <= 1.0
        return  # inside: nothing moved; the rest is about clamped points
    r = dec.reached_m
    # Same direction (Fig. 25: along the line to the origin), shorter.
    assert r[0] * v[1] - r[1] * v[0] == pytest.approx(0.0, abs=1e-18)
    assert r @ v > 0 and np.linalg.norm(r) < np.linalg.norm(v)
    # On the boundary: one coefficient at its maximum, the other within it.
    i, j = SECTOR_PAIRS[int(dec.sector)]
    ratios = dec.deflections_m[[i, j]] / REACH[[i, j]]
    assert max(ratios) == pytest.approx(1.0, rel=1e-12)
    assert min(ratios) >= -1e-15
    # And clamping again changes nothing.
    np.testing.assert_allclose(WS.clamp(r), r, atol=1e-18)


def test_sector_edges():
    # On each muscle's ray the target uses that muscle alone; the boundary ray
    # of two sectors goes to the first of them.
    for m in range(3):
        v = 0.01 * np.array([math.cos(PAPER_ALPHA[m]), math.sin(PAPER_ALPHA[m])])
        dec = WS.decompose(v)
        expected = np.zeros(3)
        expected[m] = 0.01
        np.testing.assert_allclose(dec.deflections_m, expected, atol=1e-15)
        assert m in SECTOR_PAIRS[int(dec.sector)]
    # Just either side of the G ray: sectors R-G and G-B.
    for off, sector in ((+1e-6, 0), (-1e-6, 1)):
        a = PAPER_ALPHA[1] + off
        assert int(WS.decompose([math.cos(a) * 0.01, math.sin(a) * 0.01]).sector) == sector
    # The origin: no deflection, sector 0.
    dec = WS.decompose([0.0, 0.0])
    assert int(dec.sector) == 0 and not dec.clamped
    np.testing.assert_array_equal(dec.deflections_m, np.zeros(3))


def test_vertex_is_reached_with_both_at_max():
    # The vertex A_i e_i + A_j e_j needs a_i = A_i and a_j = A_j (Fig. 21).
    for k, (i, j) in enumerate(SECTOR_PAIRS):
        dec = WS.decompose(WS.vertices_m[2 * k + 1])
        np.testing.assert_allclose(dec.deflections_m[[i, j]], REACH[[i, j]], rtol=1e-12)
        assert not dec.clamped


def test_batch_equals_one_by_one():
    rng = np.random.default_rng(1)
    v = rng.uniform(-0.05, 0.05, (64, 2))
    batch = WS.decompose(v)
    for n in range(64):
        one = WS.decompose(v[n])
        np.testing.assert_array_equal(batch.reached_m[n], one.reached_m)
        np.testing.assert_array_equal(batch.deflections_m[n], one.deflections_m)
        assert batch.sector[n] == one.sector


def test_boundary_point_and_contains():
    angles = np.linspace(0, 2 * math.pi, 37)
    b = WS.boundary_point(angles)
    assert np.all(WS.contains(b))
    assert not np.any(WS.contains(b * 1.001))
    assert np.all(WS.contains(b * 0.999))


@pytest.mark.parametrize("reach, alpha, match", [
    ([0.02, 0.0, 0.02], PAPER_ALPHA, "reach A_G"),
    ([0.02, 0.02, math.nan], PAPER_ALPHA, "finite"),
    ([0.02, 0.02, 0.02], np.radians([0, 10, 20]), "surround"),
    ([0.02, 0.02, 0.02], np.radians([0, 180, 270]), "surround"),
    ([0.02, 0.02], PAPER_ALPHA, "3 reaches"),
])
def test_bad_workspace(reach, alpha, match):
    with pytest.raises(InputError, match=match):
        ProjectedWorkspace(reach, alpha)


@pytest.mark.parametrize("target", [[math.nan, 0.0], [0.0, math.inf], [1.0, 2.0, 3.0]])
def test_bad_target(target):
    with pytest.raises(InputError):
        WS.decompose(target)
