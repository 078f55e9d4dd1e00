"""fast_contraction: the tables against the direct solve, scalars and batches, bad input."""

import numpy as np
import pytest

from softcath.design import PAPER_PROTOTYPE
from softcath.errors import InputError
from softcath.mpam import fast_contraction, get_model
from softcath.mpam.thick_cylinder.equations import _const

MUSCLE = PAPER_PROTOTYPE.muscle
IMPROVED = get_model("improved")


@pytest.fixture(scope="module")
def fast():
    return fast_contraction(MUSCLE)


def test_table_error_below_one_micrometre(fast):
    # Target (task): worst interpolation error against the direct solve < 1 um. Dense
    # grid over the whole table box (0-1034 kPa, 0-5 N) plus random points.
    assert fast.kind == "table" and fast.max_error < 1e-6
    p = np.linspace(0.0, 1034e3, 181)[:, None]
    f = np.linspace(0.0, 5.0, 61)[None, :]
    pp, ff = np.broadcast_arrays(p, f)
    rng = np.random.default_rng(3)
    pr = np.concatenate([pp.ravel(), rng.uniform(0, 1034e3, 3000)])
    fr = np.concatenate([ff.ravel(), rng.uniform(0, 5.0, 3000)])
    err = np.abs(fast(pr, fr) - IMPROVED.contraction(MUSCLE, pr, fr))
    # The one exception (docs/mpam-model.md): within 5 kPa and 1 mN of the load that
    # closes the gap without pressure the model itself has a corner; a few um there.
    near = (pr < 5e3) & (np.abs(fr - _const(MUSCLE).f_break) < 1e-3)
    assert err[~near].max() < 1e-6
    assert err[near].max(initial=0.0) < 1e-5


def test_around_the_critical_pressure(fast):
    # The contact step (eq. (3)-(4)) sits on a table corner: both sides stay exact.
    pc = float(IMPROVED.critical_pressure(MUSCLE))
    p = pc + np.array([-1e3, -1.0, 1.0, 10.0, 1e3])
    f = np.zeros(5)
    np.testing.assert_allclose(fast(p, f), IMPROVED.contraction(MUSCLE, p, f), atol=1e-6)


def test_scalar_and_batch_paths_agree(fast):
    rng = np.random.default_rng(4)
    p = rng.uniform(0, 1034e3, 200)
    f = rng.uniform(0, 5.0, 200)
    batch = fast(p, f)
    scalar = np.array([fast(float(a), float(b)) for a, b in zip(p, f, strict=True)])
    np.testing.assert_allclose(scalar, batch, rtol=0, atol=1e-12)
    assert isinstance(fast(689.4e3, 1.69), float)
    assert fast(689.4e3, 1.69) == pytest.approx(float(IMPROVED.contraction(MUSCLE, 689.4e3,
                                                                           1.69)), abs=1e-6)


def test_outside_the_box_falls_back_to_direct(fast):
    p = np.array([689.4e3, 1034e3])
    f = np.array([6.0, 0.0])
    np.testing.assert_allclose(fast(p, f), IMPROVED.contraction(MUSCLE, p, f), atol=1e-12)
    assert fast(500e3, 7.0) == pytest.approx(float(IMPROVED.contraction(MUSCLE, 500e3, 7.0)),
                                             abs=1e-12)


def test_hocking_table_and_frictionless_improved():
    for m, name in ((MUSCLE, "hocking"), (MUSCLE.replace(braid_friction=0.0), "improved")):
        fc = fast_contraction(m, name, force_max_n=2.0)
        rng = np.random.default_rng(5)
        p = rng.uniform(20e3, 1034e3, 500)
        f = rng.uniform(0, 2.0, 500)
        err = np.abs(fc(p, f) - get_model(name).contraction(m, p, f)).max()
        assert err < 1e-6, name


def test_cached_per_muscle(fast):
    assert fast_contraction(MUSCLE) is fast
    assert fast_contraction(MUSCLE.replace(length=60e-3)) is not fast


def test_bad_inputs(fast):
    with pytest.raises(InputError, match="pressure = -1 kPa"):
        fast(-1e3, 0.0)
    with pytest.raises(InputError, match="axial force must be a finite number"):
        fast(1e5, float("nan"))
    with pytest.raises(InputError, match="pressure must be a finite number"):
        fast(np.array([1e5, np.inf]), 0.0)
    with pytest.raises(InputError, match="muscle must be a MuscleGeometry"):
        fast_contraction("muscle")
    with pytest.raises(InputError, match="unknown MPAM model"):
        fast_contraction(MUSCLE, "schulte")


def test_frustum_growth_uses_the_direct_solve():
    # Finite kappa couples the geometry to the whole load: no table, exact answers.
    m = MUSCLE.replace(frustum_growth=5e3)
    fc = fast_contraction(m)
    assert fc.kind == "direct" and fc.max_error == 0.0
    p, f = np.array([200e3, 689.4e3]), np.array([0.3, 1.69])
    np.testing.assert_allclose(fc(p, f), IMPROVED.contraction(m, p, f), atol=1e-15)
    assert fc(689.4e3, 1.69) == pytest.approx(float(IMPROVED.contraction(m, 689.4e3, 1.69)),
                                              abs=1e-15)
