"""The MPAM interface: get_model, the protocol, the closed-form models and fast_contraction."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from softcath.design import LOCKING_ANGLE, PAPER_PROTOTYPE
from softcath.errors import InputError
from softcath.mpam import MODELS, MuscleModel, MuscleState, fast_contraction, get_model

MUSCLE = PAPER_PROTOTYPE.muscle
P100PSI = 689.4e3  # paper, section 4.1: 100 psi


def test_models_listed_and_protocol():
    assert "ideal" in MODELS and "tondu" in MODELS
    for name in MODELS:
        model = get_model(name)
        assert isinstance(model, MuscleModel)
        assert model.name == name


def test_unknown_model_is_input_error():
    with pytest.raises(InputError, match="unknown MPAM model 'schulte'"):
        get_model("schulte")


def test_ideal_reaches_locking_angle():
    # Chou & Hannaford: F = 0 at cos(theta) = 1/sqrt(3), theta = 54.7356 deg, for any P > 0.
    st_ = get_model("ideal").state(MUSCLE, np.array([1e3, 137e3, P100PSI, 827e3]))
    np.testing.assert_allclose(st_.braid_angle_rad, LOCKING_ANGLE, rtol=1e-12)
    b = MUSCLE.strand_length
    np.testing.assert_allclose(st_.length_m, b / math.sqrt(3.0), rtol=1e-12)
    assert isinstance(st_, MuscleState) and st_.converged


def test_ideal_blocked_force_physics_check():
    # Physics check (docs/design-gaps.md, "Physical bounds"):
    # a 1.1 mm tube (r = 0.55 mm, no gap) with a 36 deg braid
    # holds about 1.8 N at 689.4 kPa at its rest length. Closed form:
    # F = P pi r^2 (3 cos^2 - 1) / sin^2 = 689.4e3 * pi * 0.55e-3^2 * 2.788 = 1.827 N.
    m = MUSCLE.replace(initial_gap=0.0)
    f = get_model("ideal").force(m, P100PSI, m.length)
    th = math.radians(36.0)
    expected = P100PSI * math.pi * 0.55e-3**2 * (3 * math.cos(th) ** 2 - 1) / math.sin(th) ** 2
    assert float(f) == pytest.approx(expected, rel=1e-12)
    assert float(f) == pytest.approx(1.8, abs=0.05)


@settings(max_examples=60, deadline=None)
@given(p=st.floats(1e3, 1034e3), f=st.floats(0.0, 3.0))
def test_ideal_contraction_inverts_force(p, f):
    model = get_model("ideal")
    c = float(model.contraction(MUSCLE, p, f))
    length = MUSCLE.length - c
    if length < MUSCLE.strand_length * (1 - 1e-12):  # not capped at the stretched braid
        assert float(model.force(MUSCLE, p, length)) == pytest.approx(f, abs=1e-9)


def test_tondu_with_k_one_is_ideal():
    # Tondu & Lopez eq. (3) with k = 1 is the ideal braid model written in eps.
    from softcath.mpam import TonduModel

    p = np.linspace(0.0, 1034e3, 23)[:, None]
    f = np.array([0.0, 0.3, 1.69])[None, :]
    np.testing.assert_allclose(TonduModel(k=1.0).contraction(MUSCLE, p, f),
                               get_model("ideal").contraction(MUSCLE, p, f), atol=1e-15)
    lengths = np.linspace(0.6, 1.0, 9) * MUSCLE.length
    np.testing.assert_allclose(TonduModel(k=1.0).force(MUSCLE, P100PSI, lengths),
                               get_model("ideal").force(MUSCLE, P100PSI, lengths),
                               rtol=1e-12, atol=1e-12)


def test_tondu_default_k_from_frustums():
    # k = l0 / (l0 - 2 phi): 45 / 35 for the paper's muscle (phi = 5 mm, Figs. 6-8).
    assert get_model("tondu").end_factor(MUSCLE) == pytest.approx(45.0 / 35.0)
    # eps_max = (1 - sqrt(b/a)) / k with a = 3/tan^2, b = 1/sin^2 (Tondu & Lopez).
    th = MUSCLE.braid_angle
    eps_max = (1 - math.sqrt((1 / math.sin(th) ** 2) / (3 / math.tan(th) ** 2))) / (45 / 35)
    assert float(get_model("tondu").contraction(MUSCLE, P100PSI)) == pytest.approx(
        eps_max * MUSCLE.length, rel=1e-12)


@pytest.mark.parametrize("name", ["ideal", "tondu"])
def test_fast_closed_form_matches_model(name):
    fc = fast_contraction(MUSCLE, name)
    assert fast_contraction(MUSCLE, name) is fc  # cached per muscle
    model = get_model(name)
    p = np.linspace(0.0, 1034e3, 41)
    f = np.linspace(0.0, 4.0, 41)
    np.testing.assert_allclose(fc(p, f), model.contraction(MUSCLE, p, f), atol=1e-15)
    for pi, fi in [(0.0, 0.0), (0.0, 1.0), (137e3, 0.2), (P100PSI, 1.69)]:
        assert fc(pi, fi) == pytest.approx(float(model.contraction(MUSCLE, pi, fi)), abs=1e-15)
        assert isinstance(fc(pi, fi), float)


@pytest.mark.parametrize("bad, match", [
    ({"pressure_pa": -1.0}, "pressure = -0.001 kPa is out of range"),
    ({"pressure_pa": float("nan")}, "pressure must be a finite number of kPa"),
    ({"force_n": -0.5}, "axial force = -0.5 N is out of range"),
    ({"force_n": float("inf")}, "axial force must be a finite number of N"),
])
@pytest.mark.parametrize("name", ["ideal", "tondu"])
def test_bad_inputs(name, bad, match):
    args = {"pressure_pa": P100PSI, "force_n": 0.0} | bad
    with pytest.raises(InputError, match=match):
        get_model(name).contraction(MUSCLE, args["pressure_pa"], args["force_n"])
    with pytest.raises(InputError, match=match):
        fast_contraction(MUSCLE, name)(args["pressure_pa"], args["force_n"])
    with pytest.raises(InputError, match=match):
        fast_contraction(MUSCLE, name)(np.array([args["pressure_pa"]]), args["force_n"])


def test_bad_length_and_shapes():
    with pytest.raises(InputError, match="length = 0 mm is out of range"):
        get_model("ideal").force(MUSCLE, P100PSI, 0.0)
    with pytest.raises(InputError, match="do not broadcast"):
        get_model("ideal").contraction(MUSCLE, np.ones(3), np.ones(4))
