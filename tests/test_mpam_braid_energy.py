"""The braid-energy MPAM law: inside the virtual-work bound, its limits, reference and fast path."""

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from softcath.design import PAPER_SCHEME
from softcath.mpam import fast_contraction, get_model
from softcath.mpam.braid_energy import (
    _c_braid,
    _du_dla,
    _energy,
    _forces,
    _free_c,
    _geo,
    _inflation_pressure,
    gap_closing_load,
    strand_strain,
    virtual_work_bound,
)

LAW = get_model("braid-energy")
# The paper's muscle (Fig. 6-8 captions) with a rubber modulus and a gap inside the
# stated 1.2 mm outer diameter (section 2); no friction.
MUSCLE = PAPER_SCHEME.muscle.replace(bladder_modulus=0.55e6, initial_gap=0.04e-3,
                                     braid_friction=0.0, law="braid-energy")
P100PSI = 689.4e3  # section 4.1


@settings(max_examples=200, deadline=None)
@given(p=st.floats(0.0, 1034e3), u=st.floats(0.0, 1.0))
def test_force_inside_the_virtual_work_bound(p, u):
    # Section 3 / Chou & Hannaford: F <= P (3 l^2 - b^2) / (4 pi N^2) for l <= l0.
    g = _geo(MUSCLE)
    lo = 2 * g.phi + g.la_lock
    length = lo + u * (MUSCLE.length - lo)
    f = float(LAW.force(MUSCLE, p, length))
    bound = float(virtual_work_bound(MUSCLE, p, length))
    assert f <= bound + 1e-12


def test_bound_figure_of_the_physics_check():
    # docs/design-gaps.md: at 689.4 kPa and 38.1 mm the ideal braid of this muscle
    # (braid radius 0.55 + 0.08 mm) is about 1.0 N; the law stays below it.
    m = PAPER_SCHEME.muscle
    assert float(virtual_work_bound(m, P100PSI, 38.1e-3)) == pytest.approx(1.01, abs=0.02)
    assert float(LAW.force(MUSCLE, P100PSI, 38.1e-3)) < 1.0


def test_rest_state_and_continuity_at_zero_pressure():
    # No pressure, no load: the muscle keeps its length and carries nothing.
    assert float(LAW.contraction(MUSCLE, 0.0, 0.0)) == pytest.approx(0.0, abs=1e-12)
    assert float(LAW.force(MUSCLE, 0.0, MUSCLE.length)) == pytest.approx(0.0, abs=1e-12)
    c = LAW.contraction(MUSCLE, np.array([0.0, 1.0, 10.0]), 0.0)
    assert abs(c[1]) < 1e-6 and abs(c[2]) < 1e-4


def test_elongation_then_contraction():
    # Fig. 3: the tube first lengthens (it inflates into the gap), then contracts
    # once it meets the braid, above the critical pressure of eq. (3)-(4).
    crit = float(LAW.critical_pressure(MUSCLE))
    assert 20e3 < crit < 200e3
    c = LAW.contraction(MUSCLE, np.array([0.5 * crit, 0.99 * crit, 689.4e3]), 0.0)
    assert c[0] < 0 and c[1] < 0 and c[2] > 5e-3
    state = LAW.state(MUSCLE, np.array([0.5 * crit, 689.4e3]))
    assert state.contact_pressure_pa[0] == 0.0 and state.contact_pressure_pa[1] > 0.0


def test_critical_pressure_matches_the_bisection_reference():
    for f in (0.0, 0.005, 0.015):
        fast = float(LAW.critical_pressure(MUSCLE, f))
        ref = LAW._critical_pressure_reference(MUSCLE, f)
        assert fast == pytest.approx(ref, rel=1e-6, abs=1e-3)
    # A load above the gap-closing load closes the gap without pressure.
    f_close = gap_closing_load(LAW, MUSCLE)
    assert 0.0 < f_close < 0.1
    assert float(LAW.critical_pressure(MUSCLE, 2 * f_close)) == 0.0


def test_ideal_limit():
    # E -> 0, no gap, no frustums: the law is the ideal braid (Chou & Hannaford).
    m = MUSCLE.replace(bladder_modulus=1.0, initial_gap=0.0, frustum_length=0.0)
    lengths = np.linspace(0.8, 1.0, 7) * m.length
    np.testing.assert_allclose(LAW.force(m, P100PSI, lengths),
                               get_model("ideal").force(m, P100PSI, lengths),
                               rtol=1e-5, atol=1e-6)


def _force_by_energy(muscle, p, length, h=2e-7):
    """Reference: F = dPi*/dl by central differences, Pi*(l) = min over c <= c_b of U - P V.

    The minimum is found by bounded scalar minimisation (no use of the law's
    branch logic or its derivatives); the envelope theorem makes dPi*/dl the force.
    """
    from scipy.optimize import minimize_scalar

    g = _geo(muscle)

    def pi_star(la):
        cb = float(_c_braid(g, la))
        lo = -g.ri * g.ri * (1 - 1e-6)

        def pot(c):
            return float(_energy(g, la, c)) - p * math.pi * g.la0 * (g.ri ** 2 + c)

        res = minimize_scalar(pot, bounds=(lo, cb), method="bounded",
                              options={"xatol": 1e-20, "maxiter": 500})
        return min(res.fun, pot(cb))

    la = length - 2 * g.phi
    return (pi_star(la + h) - pi_star(la - h)) / (2 * h)


@pytest.mark.parametrize("p, u", [(0.0, 1.05), (30e3, 1.0), (137e3, 0.95), (P100PSI, 0.86),
                                  (827e3, 0.82), (400e3, 1.02)])
def test_force_agrees_with_the_energy_reference(p, u):
    length = u * MUSCLE.length
    f = float(LAW.force(MUSCLE, p, length))
    assert f == pytest.approx(_force_by_energy(MUSCLE, p, length), rel=2e-3, abs=2e-4)


@settings(max_examples=40, deadline=None)
@given(p=st.floats(0.0, 1034e3), f=st.floats(0.0, 4.0))
def test_contraction_inverts_force(p, f):
    c = float(LAW.contraction(MUSCLE, p, f))
    assume(MUSCLE.length - c < 2 * _geo(MUSCLE).phi + _geo(MUSCLE).la_max * (1 - 1e-6))
    assert float(LAW.force(MUSCLE, p, MUSCLE.length - c)) == pytest.approx(f, abs=1e-8)


def test_unpressurised_free_tube_is_the_root_find_it_skips():
    # Without pressure the free tube's c = 0 (homogeneous stretch) is taken without the
    # root-find; it must be the root the bracket finds, and the forces equal to 1e-9.
    from softcath.mpam._base import bracket_solve

    g = _geo(MUSCLE)
    la = np.linspace(g.la_lock * 1.0001, g.la_max * (1 - 1e-6), 41)
    cb = _c_braid(g, la)
    free = _inflation_pressure(g, la, cb) > 0.0  # the tube short of the braid at 0 Pa
    la, cb = la[free], cb[free]
    assert la.size > 10
    lo = np.full(la.shape, -g.ri * g.ri * (1.0 - 1e-9))
    found = bracket_solve(lambda x, idx: _inflation_pressure(g, la[idx], x), lo, cb,
                          xtol=1e-24, rtol=1e-14).x
    np.testing.assert_allclose(_free_c(g, np.zeros(la.shape), la, cb), 0.0, atol=0.0)
    assert np.max(np.abs(found)) < 1e-9 * g.ri ** 2
    h = 1e-30 * g.la0
    by_root = np.imag(_energy(g, la + 1j * h, found)) / h
    by_zero = np.imag(_energy(g, la + 1j * h, np.zeros(la.shape))) / h
    np.testing.assert_allclose(by_zero, by_root, rtol=1e-9, atol=0.0)
    np.testing.assert_allclose(LAW.force(MUSCLE, 0.0, la + 2 * g.phi), by_root, rtol=1e-9,
                               atol=0.0)


def _complex_step(fun, x, h):
    return np.imag(fun(x + 1j * h)) / h


def test_closed_form_derivatives_equal_complex_steps_of_the_wall_energy():
    # The solves use dU/dc and dU/dla in closed form; the reference is the complex-step
    # derivative (exact to rounding) of the energy itself, hocking.wall_energy.
    g = _geo(MUSCLE)
    rng = np.random.default_rng(4)
    la = g.la_lock + rng.uniform(0.0, 1.0, 200) * (g.la_max * 0.999 - g.la_lock)
    c = -g.ri**2 * 0.9 + rng.uniform(0.0, 1.0, 200) * (_c_braid(g, la) + g.ri**2 * 0.9)
    du_dc = _complex_step(lambda z: _energy(g, la, z), c, 1e-30 * g.ro**2)
    du_dla = _complex_step(lambda z: _energy(g, z, c), la, 1e-30 * g.la0)
    np.testing.assert_allclose(_inflation_pressure(g, la, c) * math.pi * g.la0, du_dc,
                               rtol=1e-10, atol=1e-14)
    np.testing.assert_allclose(_du_dla(g, la, c), du_dla, rtol=1e-10, atol=1e-14)


@settings(max_examples=60, deadline=None)
@given(p=st.floats(0.0, 1034e3), u=st.floats(0.001, 0.999))
def test_force_slope_is_the_derivative_of_the_force(p, u):
    # dF/dla in closed form against a central difference of the force (both branches:
    # the free tube and the tube on the braid).
    g = _geo(MUSCLE)
    la = g.la_lock + u * (g.la_max - g.la_lock)
    h = 1e-7 * g.la0
    pa = np.full(3, p)
    f, contact, _, slope = _forces(g, pa, np.array([la - h, la, la + h]), slope=True)
    assume(contact[0] == contact[2])   # not across the contact corner (a kink)
    fd = (f[2] - f[0]) / (2 * h)
    assert slope[1] == pytest.approx(fd, rel=2e-5, abs=1e-4)
    force, rate = LAW.force_and_slope(MUSCLE, p, la + 2 * g.phi)
    assert float(force) == pytest.approx(float(f[1]), rel=1e-12, abs=1e-15)
    assert float(rate) == pytest.approx(float(slope[1]), rel=1e-12, abs=1e-12)


def test_free_tube_wall_solves_its_inflation_balance():
    # c of the free tube: the inflation pressure dU/dc / (pi la0) equals the pressure.
    g = _geo(MUSCLE)
    la = np.linspace(g.la_lock * 1.001, g.la0 * 1.03, 30)
    cb = _c_braid(g, la)
    p = 0.9 * _inflation_pressure(g, la, cb)      # below contact at every length
    assert np.all(p > 0)
    c = _free_c(g, p, la, cb)
    assert np.all(c < cb)
    np.testing.assert_allclose(_inflation_pressure(g, la, c), p, rtol=1e-12)
    # down to a pascal (c near the rounding of its own balance)
    low = np.array([1.0, 100.0, 1e3, 1e4])
    c = _free_c(g, low, np.full(4, g.la0), _c_braid(g, np.full(4, g.la0)))
    np.testing.assert_allclose(_inflation_pressure(g, np.full(4, g.la0), c), low, rtol=1e-6)


@pytest.mark.parametrize("law", ["braid-energy", "ideal"])
def test_force_marks_slack_at_the_free_length(law):
    # force_marks_slack: F <= 0 exactly at and below the free length, so the rod
    # tells slack by the force without solving for free lengths.
    model = get_model(law)
    assert model.force_marks_slack
    p = np.array([0.0, 40e3, 137e3, 300e3, P100PSI, 1034e3])
    free = MUSCLE.length - model.contraction(MUSCLE, p, 0.0)
    for dl, sign in ((-1e-6, -1), (1e-6, 1)):
        f = model.force(MUSCLE, p, free + dl)
        live = p > 0 if law == "ideal" else np.ones(p.shape, bool)  # ideal at 0 Pa: F = 0
        assert np.all(np.sign(f[live]) == sign)
    # and the tendon law gives the same tensions with and without the free lengths
    from softcath.kinematics.tendons import tendon_law

    tendon = tendon_law(MUSCLE, law)
    rng = np.random.default_rng(8)
    pp = rng.uniform(0.0, 1034e3, 300)
    pp[:30] = 0.0
    length = MUSCLE.length * rng.uniform(0.8, 1.04, 300)
    with_free = tendon.tension(pp, length, tendon.free_length(pp))
    np.testing.assert_allclose(tendon.tension(pp, length), with_free, rtol=1e-12, atol=1e-12)
    t, slope = tendon.tension_and_slope(pp, length)
    np.testing.assert_allclose(t, with_free, rtol=1e-12, atol=1e-12)
    assert np.all(slope[t == 0.0] == 0.0) and np.all(slope >= 0.0)


def test_vectorized_equals_scalar_calls():
    p = np.array([0.0, 50e3, 137e3, 413e3, P100PSI, 827e3])
    f = np.array([0.0, 0.01, 0.5, 1.0, 1.2, 2.0])
    batch = LAW.contraction(MUSCLE, p, f)
    one = [float(LAW.contraction(MUSCLE, float(a), float(b))) for a, b in zip(p, f, strict=True)]
    np.testing.assert_allclose(batch, one, atol=1e-13)


def test_fast_table_agrees_with_the_direct_solve():
    fast = fast_contraction(MUSCLE, "braid-energy")
    assert fast.kind == "table"
    assert fast.max_error < 1e-6
    rng = np.random.default_rng(7)
    p = rng.uniform(0.0, 1034e3, 800)
    f = rng.uniform(0.0, 5.0, 800)
    err = np.abs(fast(p, f) - LAW.contraction(MUSCLE, p, f))
    assert float(np.max(err)) < 2e-6
    assert float(fast(P100PSI, 0.7)) == pytest.approx(float(LAW.contraction(MUSCLE, P100PSI,
                                                                             0.7)), abs=1e-6)


def test_no_friction_switch():
    # The paper-scheme's braid_friction is not part of this law: any mu gives the same.
    a = LAW.contraction(MUSCLE, P100PSI, 1.0)
    b = LAW.contraction(MUSCLE.replace(braid_friction=0.2), P100PSI, 1.0)
    assert float(a) == float(b)


def test_strands_stretch_under_one_percent():
    # Module doc: nylon 2-4 GPa, 30 strands of r_n = 0.04 mm, 2-3 N: strain below 1 %.
    eps = strand_strain(MUSCLE, 1.5, 827e3, braid_modulus_pa=2e9)
    assert 0.0 < float(eps) < 0.01
