"""The four MPAM models against the paper's figures, closed forms and each other."""

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from softcath.design import PAPER_SCHEME
from softcath.errors import ConvergenceError, InputError
from softcath.mpam import ImprovedModel, get_model, stiffness_curve
from softcath.mpam._base import bracket_solve, newton_solve
from softcath.mpam.thick_cylinder import rod_load, stuck_stiffness
from softcath.mpam.thick_cylinder.equations import _const

MUSCLE = PAPER_SCHEME.muscle
IMPROVED = get_model("improved")
P100PSI = 689.4e3   # section 4.1: 100 psi
P120PSI = 827e3     # section 2: the reservoir's 120 psi, the maximum of Figs. 6-7
P110PSI = 758e3     # Fig. 8


# --------------------------------------------------------------------------- the paper

def test_free_contraction_at_100_psi():
    # Section 4.1 / Table 1 row 1: "For zero applied axial force, we get Delta = 7.6 mm".
    assert float(IMPROVED.contraction(MUSCLE, P100PSI)) * 1e3 == pytest.approx(7.6, abs=0.4)


def test_contraction_under_table1_load():
    # Table 1 row 2: recomputed with F = F* = 1.69 N, Delta = 6.9 mm.
    c = float(IMPROVED.contraction(MUSCLE, P100PSI, 1.69)) * 1e3
    assert c == pytest.approx(6.9, abs=0.4)
    # Row 3: F* = 1.51 N also gives 6.9 mm (to the table's 0.1 mm).
    assert float(IMPROVED.contraction(MUSCLE, P100PSI, 1.51)) * 1e3 == pytest.approx(6.9,
                                                                                   abs=0.4)


def test_maximum_contraction_about_20_percent():
    # Section 3.2: "the maximum contraction was about 20% of the length" (827 kPa).
    ratio = float(IMPROVED.contraction(MUSCLE, P120PSI)) / MUSCLE.length
    assert 0.17 <= ratio <= 0.23


@pytest.mark.parametrize("length_mm", [40.0, 60.0])
def test_other_lengths_without_retuning(length_mm):
    # Figs. 6-7: the same parameter set serves 40 and 60 mm muscles; the contraction
    # ratio then stays near the 45 mm muscle's (about 20 % at 827 kPa, section 3.2).
    m = MUSCLE.replace(length=length_mm * 1e-3)
    p = np.array([P100PSI, P120PSI])
    ratio = IMPROVED.contraction(m, p) / m.length
    ratio45 = IMPROVED.contraction(MUSCLE, p) / MUSCLE.length
    assert 0.17 <= ratio[1] <= 0.23
    np.testing.assert_allclose(ratio, ratio45, atol=0.01)
    assert IMPROVED.state(m, p).converged


def test_elongation_below_critical_pressure():
    # Fig. 3: "the tube initially elongates instead of contracting"; section 3.1 eq. (4).
    pc = float(IMPROVED.critical_pressure(MUSCLE))
    assert 50e3 < pc < 200e3
    p = np.linspace(0.05, 0.999, 9) * pc
    st_ = IMPROVED.state(MUSCLE, p)
    assert np.all(st_.contraction_m < 0.0)
    assert np.all(st_.phase == "elongation")
    assert np.all(st_.contact_pressure_pa == 0.0)
    above = IMPROVED.state(MUSCLE, np.array([1.01 * pc, 2 * pc, P100PSI]))
    assert np.all(above.phase == "contraction")
    assert np.all(above.contact_pressure_pa > 0.0)


def test_stiffness_at_110_psi_reported():
    # Fig. 8 gives 0.94 N/mm (model) and 0.63 N/mm (measured) at 758 kPa; Table 1's step
    # (0.7 mm for 1.69 N) implies ~2.4 N/mm. The preset follows Table 1 (docs/mpam-model.md):
    # a load at fixed pressure stretches strands and tube at the held braid angle.
    curve = stiffness_curve(IMPROVED, MUSCLE, P110PSI, 2.0)
    st_ = IMPROVED.state(MUSCLE, P110PSI)
    ks = float(stuck_stiffness(MUSCLE, st_.braid_angle_rad, st_.length_m))
    assert curve.tangent_n_per_m == pytest.approx(ks, rel=1e-6)
    assert curve.tangent_n_per_m / 1e3 == pytest.approx(1.69 / 0.7, rel=0.1)
    # Without friction the braid is as compliant as the ideal braid: far below both figures.
    free = stiffness_curve(IMPROVED, MUSCLE.replace(braid_friction=0.0), P110PSI, 0.2)
    assert free.tangent_n_per_m / 1e3 < 0.63


def test_frictionless_braid_collapses_under_table1_load():
    # Physics check (docs/design-gaps.md, "Physical bounds"):
    # virtual work bounds a conservative muscle's force by the
    # ideal braid's P dV/dl, ~0.9 N at 6.9 mm here, so 1.69 N leaves almost no contraction.
    m = MUSCLE.replace(braid_friction=0.0)
    free = float(IMPROVED.contraction(m, P100PSI))
    assert free == pytest.approx(float(IMPROVED.contraction(MUSCLE, P100PSI)), abs=1e-12)
    assert float(IMPROVED.contraction(m, P100PSI, 1.69)) < 1e-3
    length = MUSCLE.length - free + np.array([0.5e-3, 2e-3, 5e-3])
    assert np.all(IMPROVED.force(m, P100PSI, length)
                  <= get_model("ideal").force(m, P100PSI, length))


def test_crossover_contact_law_contracts_less():
    # Eq. (7) as printed (cross-over share of the cylinder) applied as the tube's boundary
    # pressure over-counts the braid's radial force by 2 pi r l / S; it gives ~4.2 mm.
    c = float(ImprovedModel("crossover").contraction(MUSCLE, P100PSI))
    assert 3.0e-3 < c < float(IMPROVED.contraction(MUSCLE, P100PSI))


# --------------------------------------------------------------------------- hocking

def test_hocking_physics_check():
    # Physics check (docs/design-gaps.md, "Physical bounds"):
    # neo-Hookean bladder, E = 0.35 MPa: ~11.7 mm free at 689.4 kPa,
    # ~9.1 mm with two 5 mm non-contracting frustums, ~7.5 mm with E = 1 MPa, and almost
    # nothing left under 1.69 N.
    h = get_model("hocking")
    assert float(h.contraction(MUSCLE.replace(frustum_length=0.0), P100PSI)) * 1e3 == \
        pytest.approx(11.7, abs=0.1)
    assert float(h.contraction(MUSCLE, P100PSI)) * 1e3 == pytest.approx(9.1, abs=0.1)
    assert float(h.contraction(MUSCLE.replace(bladder_modulus=1e6), P100PSI)) * 1e3 == \
        pytest.approx(7.5, abs=0.1)
    assert float(h.contraction(MUSCLE, P100PSI, 1.69)) * 1e3 < 1.0


def test_hocking_energy_matches_quadrature():
    # The closed-form strain energy against numerical integration of W over the wall.
    from scipy.integrate import quad

    from softcath.mpam.hocking import _energy, _geo

    g = _geo(MUSCLE)
    c10 = MUSCLE.bladder_modulus / 6.0
    for length in (0.8 * g.la0, 0.95 * g.la0, 1.02 * g.la0):
        lz = length / g.la0
        r_out2 = g.ro**2 * (1 - (length / g.b) ** 2) / g.sin0**2
        cc = lz * r_out2 - g.ro**2

        def w(radius, lz=lz, cc=cc):
            lt2 = (radius**2 + cc) / lz / radius**2
            return c10 * (lt2 + lz**2 + 1 / (lt2 * lz**2) - 3) * 2 * math.pi * radius * g.la0

        expected = quad(w, g.ri, g.ro, epsabs=0, epsrel=1e-12)[0]
        assert float(_energy(g, length, c10, 0.0)) == pytest.approx(expected, rel=1e-9)


def test_hocking_mooney_rivlin_option():
    h_mr = type(get_model("hocking"))(mooney_fraction=0.5)
    c = float(h_mr.contraction(MUSCLE, P100PSI))
    assert 5e-3 < c < 12e-3
    with pytest.raises(InputError, match="Mooney-Rivlin fraction"):
        type(get_model("hocking"))(mooney_fraction=2.0)


# --------------------------------------------------------------------------- ideal limit

def _limit_muscle():
    # Extra terms off: tissue-soft thin tube, no gap, no frustums, rigid braid, no friction.
    return MUSCLE.replace(bladder_modulus=1.0, initial_gap=0.0, frustum_length=0.0,
                          braid_modulus=1e15, braid_friction=0.0, inner_radius=0.545e-3)


@settings(max_examples=25, deadline=None)
@given(p=st.floats(50e3, 1034e3), f=st.floats(0.0, 2.0))
def test_models_agree_in_the_ideal_limit(p, f):
    m = _limit_muscle()
    ideal = float(get_model("ideal").contraction(m, p, f))
    if m.length - ideal > 0.99 * m.strand_length:
        return  # the ideal braid is straight there (capped); the others keep a wall
    for name, tol in (("hocking", 1e-6), ("improved", 1e-6), ("tondu", 1e-12)):
        model = get_model(name) if name != "tondu" else type(get_model("tondu"))(k=1.0)
        assert float(model.contraction(m, p, f)) == pytest.approx(ideal, abs=tol), name


# --------------------------------------------------------------------------- invariants

@settings(max_examples=20, deadline=None)
@given(f=st.floats(0.0, 3.0), a=st.floats(0.0, 1.0), b=st.floats(0.0, 1.0))
def test_contraction_grows_with_pressure_above_critical(f, a, b):
    pc = float(IMPROVED.critical_pressure(MUSCLE, f))
    lo, hi = sorted((a, b))
    assume(hi - lo >= 1e-3)
    p = pc + 1.0 + np.array([lo, hi]) * (1034e3 - pc - 1.0)
    st_ = IMPROVED.state(MUSCLE, p, f)
    if np.any(np.abs(st_.braid_angle_rad - _const(MUSCLE).theta_lo) < 1e-9):
        # Rod limit (bore squeezed shut by a large load at low pressure): there the
        # small-strain tube lets the strands stretch a little with pressure, about 20 um
        # per newton of load before pressure lifts the rod (docs/mpam-model.md).
        assert st_.contraction_m[1] >= st_.contraction_m[0] - 25e-6 * f - 1e-9
        return
    assert st_.contraction_m[1] >= st_.contraction_m[0] - 1e-12


@settings(max_examples=20, deadline=None)
@given(p=st.floats(0.0, 1034e3), f1=st.floats(0.0, 4.0), f2=st.floats(0.0, 4.0))
def test_contraction_falls_with_load(p, f1, f2):
    lo, hi = sorted((f1, f2))
    for model in (IMPROVED, get_model("hocking"), get_model("tondu")):
        c = model.contraction(MUSCLE, np.array([p, p]), np.array([lo, hi]))
        assert c[1] <= c[0] + 1e-12, model.name


def test_reference_and_vectorized_paths_agree():
    rng = np.random.default_rng(7)
    p = np.concatenate([rng.uniform(0.0, 1034e3, 40), [0.0, 129e3, 131e3, P100PSI]])
    f = np.concatenate([rng.uniform(0.0, 4.0, 40), [0.0, 0.01, 0.5, 1.69]])
    for m in (MUSCLE, MUSCLE.replace(braid_friction=0.0),
              MUSCLE.replace(frustum_growth=5e3, length=60e-3)):
        batch = IMPROVED.contraction(m, p, f)
        ref = [IMPROVED.reference_contraction(m, pi, fi) for pi, fi in zip(p, f, strict=True)]
        np.testing.assert_allclose(batch, ref, rtol=0, atol=1e-9)


def test_state_fields_and_shapes():
    p = np.linspace(0.0, P120PSI, 6)[:, None]
    f = np.array([0.0, 1.0])[None, :]
    st_ = IMPROVED.state(MUSCLE, p, f)
    assert st_.contraction_m.shape == (6, 2) and st_.phase.shape == (6, 2)
    assert st_.converged and st_.iterations > 0 and st_.residual < 1.0
    np.testing.assert_allclose(st_.length_m, MUSCLE.length - st_.contraction_m)
    scalar = IMPROVED.state(MUSCLE, P100PSI)
    assert scalar.contraction_m.shape == ()
    assert float(scalar.contraction_m) == pytest.approx(float(IMPROVED.contraction(MUSCLE,
                                                                                 P100PSI)))


def test_force_inverts_contraction():
    lengths = MUSCLE.length - float(IMPROVED.contraction(MUSCLE, P100PSI)) + \
        np.array([0.0, 0.2e-3, 0.7e-3, 2e-3])
    forces = IMPROVED.force(MUSCLE, P100PSI, lengths)
    assert forces[0] == pytest.approx(0.0, abs=1e-9)
    np.testing.assert_allclose(MUSCLE.length - IMPROVED.contraction(MUSCLE, P100PSI, forces),
                               lengths, atol=1e-10)
    with pytest.raises(InputError, match="shorter than the free length"):
        IMPROVED.force(MUSCLE, P100PSI, 30e-3)


def test_rod_limit_holds_large_loads_at_low_pressure():
    # Above rod_load the braid has squeezed the wall solid (bore closed, theta_lo): the
    # angle stays there and only the strands stretch, by F l / (m A_nyl E_nyl cos theta).
    f_rod = float(rod_load(MUSCLE.replace(braid_friction=0.0), 0.0))
    assert 0.1 < f_rod < 2.0
    loads = np.array([f_rod * 1.1, 2.0, 4.0])
    st_ = IMPROVED.state(MUSCLE, np.zeros(3), loads)
    theta_lo = _const(MUSCLE).theta_lo
    np.testing.assert_allclose(st_.braid_angle_rad, theta_lo, atol=1e-9)
    c = _const(MUSCLE)
    stretch = 1.0 + loads / (c.kb * math.cos(theta_lo))  # F_b ~ F at zero pressure
    expected = MUSCLE.length * math.cos(theta_lo) / c.cos0 * np.diff(stretch)
    np.testing.assert_allclose(np.diff(st_.length_m), expected, rtol=0.02)


def test_bracket_solver_matches_brentq():
    from scipy.optimize import brentq

    c = np.linspace(0.5, 20.0, 50)
    res = bracket_solve(lambda x, i: x**3 - 2 * x - c[i], np.zeros(50), np.full(50, 5.0))
    assert np.all(res.converged)
    expected = [brentq(lambda x, ci=ci: x**3 - 2 * x - ci, 0.0, 5.0, xtol=1e-15) for ci in c]
    np.testing.assert_allclose(res.x, expected, rtol=1e-13)
    bad = bracket_solve(lambda x, i: x * 0 + 1.0, np.zeros(2), np.ones(2))
    assert not np.any(bad.converged)


def test_newton_solver_matches_brentq_and_survives_bad_slopes():
    from scipy.optimize import brentq

    c = np.linspace(0.5, 20.0, 50)
    expected = [brentq(lambda x, ci=ci: x**3 - 2 * x - ci, 0.0, 5.0, xtol=1e-15) for ci in c]
    # From x = 0 the slope -2 points out of the bracket, and near x = 0.82 it is 0:
    # those steps must bisect, not leave [0, 5].
    res = newton_solve(lambda x, i: (x**3 - 2 * x - c[i], 3 * x * x - 2), np.zeros(50),
                       np.full(50, 5.0), np.zeros(50), xtol=1e-15)
    assert np.all(res.converged)
    np.testing.assert_allclose(res.x, expected, rtol=1e-13)
    # A kink (the slope jumps tenfold, as at the braid-energy law's contact boundary),
    # with the roots below, at and above it.
    kink = newton_solve(lambda x, i: (np.where(x < 1, x - 1, 10 * (x - 1)) + 0.3 - 0.3 * i,
                                      np.where(x < 1, 1.0, 10.0)),
                        np.zeros(3), np.full(3, 3.0), np.full(3, 2.5), xtol=1e-15)
    assert np.all(kink.converged)
    np.testing.assert_allclose(kink.x, [0.7, 1.0, 1.03], atol=1e-14)


@pytest.mark.parametrize("name", ["improved", "hocking"])
def test_bad_inputs_raise(name):
    model = get_model(name)
    with pytest.raises(InputError, match="pressure = -1 kPa"):
        model.contraction(MUSCLE, -1e3)
    with pytest.raises(InputError, match="axial force must be a finite number"):
        model.contraction(MUSCLE, P100PSI, float("nan"))
    with pytest.raises(InputError, match="contact law"):
        ImprovedModel("partial")


def test_solver_failure_is_reported(monkeypatch):
    # A contact equation without a bracketed root must raise, not return a guess.
    from softcath.mpam.thick_cylinder import model

    monkeypatch.setattr(model, "_THETA_HI", _const(MUSCLE).theta_lo + 1e-6)
    with pytest.raises(ConvergenceError, match="no contact equilibrium at 689.4 kPa"):
        IMPROVED.contraction(MUSCLE, np.array([P100PSI, P120PSI]))
