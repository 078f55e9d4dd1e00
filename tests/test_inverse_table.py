"""Pressure look-up tables: monotone interpolation, the minimum-pressure rule, the disk cache."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from softcath import PAPER_PROTOTYPE
from softcath.errors import ConvergenceError, InputError
from softcath.inverse import cache
from softcath.inverse.table import PressureTable, build_tables, load_or_build_tables
from support.inverse import FakeForward

PMIN = 137e3  # abstract: 137-827 kPa
PMAX = 827e3


def quadratic_table():
    # d = c (p - p0)^2 with p0 = 100 kPa, c chosen so d(827 kPa) = 25 mm: rising on [137, 827].
    p = np.linspace(PMIN, PMAX, 201)
    c = 25e-3 / (PMAX - 100e3) ** 2
    return PressureTable.from_samples(0, p, c * (p - 100e3) ** 2, PMIN), c


def test_interpolation_against_closed_form():
    table, c = quadratic_table()
    # Analytical inverse of d = c (p - p0)^2: p = p0 + sqrt(d / c). Linear
    # interpolation in d between nodes h = 3.45 kPa apart errs by at most
    # (delta d)^2 |p''| / 8 with delta d = 2 c (p - p0) h and
    # |p''| = 1 / (4 c^2 (p - p0)^3): h^2 / (8 (p - p0)) = 40 Pa at the first
    # node (p - p0 = 37 kPa), 4.6 Pa where d > 5 mm (p - p0 > 325 kPa).
    d = np.linspace(table.deflections_m[0], table.deflections_m[-1], 997)
    exact = 100e3 + np.sqrt(d / c)
    np.testing.assert_allclose(table.pressure(d), exact, atol=41.0)
    # Away from the foot of the curve the error is far smaller.
    mid = d > 5e-3
    np.testing.assert_allclose(table.pressure(d[mid]), exact[mid], atol=5.0)


@settings(max_examples=200, deadline=None)
@given(st.floats(-0.01, 0.04, allow_nan=False, allow_subnormal=False))
def test_fast_matches_reference(a):
    table, _ = quadratic_table()
    assert table.pressure(a) == pytest.approx(table.pressure_reference(a), abs=1e-6)


def test_monotone_and_within_limits():
    table, _ = quadratic_table()
    a = np.linspace(-0.005, 0.03, 5001)
    p = table.pressure(a)
    assert np.all(np.diff(p) >= 0)
    assert np.all((p == 0) | ((p >= PMIN) & (p <= PMAX)))


def test_minimum_working_pressure_rule():
    table, c = quadratic_table()
    d0 = table.deflections_m[0]  # c (37 kPa)^2, the deflection at 137 kPa
    assert d0 == pytest.approx(c * 37e3**2, rel=1e-12)
    assert table.pressure(0.0) == 0.0
    assert table.pressure(-1e-3) == 0.0
    assert table.pressure(0.49 * d0) == 0.0  # nearer to "off"
    assert table.pressure(0.51 * d0) == pytest.approx(PMIN)  # nearer to the first pressure
    assert table.pressure(1.0) == pytest.approx(PMAX)  # beyond A_i: the maximum


def test_dip_is_cut_off():
    # A curve that falls first (the muscle elongates below its critical
    # pressure, section 3) keeps only its rising part.
    p = np.linspace(PMIN, PMAX, 101)
    rise = 20e-3 * (np.clip(p - 300e3, 0, None) / 527e3) ** 1.5 - 1e-4
    d = np.where(p < 300e3, -1e-4 * (p - PMIN) / 163e3, rise)
    table = PressureTable.from_samples(1, p, d, PMIN)
    assert table.first_pressure_pa >= 300e3 - 7e3
    assert np.all(np.diff(table.deflections_m) > 0)


def test_curve_that_never_rises():
    p = np.linspace(PMIN, PMAX, 50)
    with pytest.raises(ConvergenceError, match="does not rise"):
        PressureTable.from_samples(2, p, -p * 1e-9, PMIN)
    with pytest.raises(InputError):
        PressureTable(0, np.array([1.0, 2.0]), np.array([2.0, 1.0]), PMIN)


def test_tables_from_forward_model():
    fake = FakeForward()
    ts = build_tables(PAPER_PROTOTYPE, fake, samples=65)
    # The fake's reaches and directions (closed form: d_i(827 kPa) = A_i along e_i).
    np.testing.assert_allclose(ts.reach_m, [25e-3, 23e-3, 24e-3], rtol=1e-12)
    np.testing.assert_allclose(np.cos(ts.directions_rad - np.asarray(
        PAPER_PROTOTYPE.muscle_angles)), 1.0, rtol=1e-12)
    np.testing.assert_allclose(ts.off_axis_m, 0.0, atol=1e-15)
    # The table reproduces the model at its samples and between them.
    p = np.linspace(200e3, 800e3, 17)
    np.testing.assert_allclose(ts.tables[0].deflection(p), fake.deflection(
        np.stack([p, 0 * p, 0 * p], 1))[:, 0], atol=2e-6)


def test_disk_cache_round_trip(tmp_path, monkeypatch):
    monkeypatch.setenv("SOFTCATH_CACHE_DIR", str(tmp_path))
    fake = FakeForward()
    first = load_or_build_tables(PAPER_PROTOTYPE, fake, samples=33)
    assert not first.from_cache and fake.calls == 1
    assert list(tmp_path.glob("ik-tables-*.npz"))
    second = load_or_build_tables(PAPER_PROTOTYPE, fake, samples=33)
    assert second.from_cache and fake.calls == 1  # no forward kinematics the second time
    assert second.key == first.key
    for a, b in zip(first.tables, second.tables, strict=True):
        np.testing.assert_array_equal(a.pressures_pa, b.pressures_pa)
        np.testing.assert_array_equal(a.deflections_m, b.deflections_m)
    # Another design, or another model, is another key.
    other = PAPER_PROTOTYPE.replace(max_pressure=700e3)
    assert cache.design_key(other, a=1) != cache.design_key(PAPER_PROTOTYPE, a=1)
    fake.model_id += "x"
    third = load_or_build_tables(PAPER_PROTOTYPE, fake, samples=33)
    assert not third.from_cache and third.key != first.key


def test_corrupt_cache_file_is_rebuilt(tmp_path, monkeypatch):
    monkeypatch.setenv("SOFTCATH_CACHE_DIR", str(tmp_path))
    fake = FakeForward()
    first = load_or_build_tables(PAPER_PROTOTYPE, fake, samples=33)
    (tmp_path / f"{first.key}.npz").write_bytes(b"not a zip file")
    again = load_or_build_tables(PAPER_PROTOTYPE, fake, samples=33)
    assert not again.from_cache


def test_cache_dir_fallbacks(tmp_path, monkeypatch):
    monkeypatch.delenv("SOFTCATH_CACHE_DIR", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert cache.cache_dir() == tmp_path / "xdg" / "softcath"
    # An unwritable XDG location falls through to the next candidate.
    blocker = tmp_path / "file"
    blocker.write_text("")
    monkeypatch.setenv("XDG_CACHE_HOME", str(blocker))
    assert cache.cache_dir() != blocker / "softcath"


class FlakyForward(FakeForward):
    """The fake, reporting no convergence (and a wild tip) at some pressures."""

    def tips_converged(self, pressures_pa):
        p = np.asarray(pressures_pa, float).reshape(-1, 3)
        tips = self.tips(p)
        bad = np.any((p > 300e3) & (p < 320e3), axis=1)
        tips[bad, :2] = -0.05
        return tips, ~bad


def test_samples_that_did_not_converge_are_left_out():
    ts = build_tables(PAPER_PROTOTYPE, FlakyForward(), samples=129)
    for i, table in enumerate(ts.tables):
        assert not np.any((table.pressures_pa > 300e3) & (table.pressures_pa < 320e3))
        assert ts.converged[i].sum() == 129 - 3  # 3 grid points fall in (300, 320) kPa
        # The table still starts at the minimum working pressure: no dip was made.
        assert table.first_pressure_pa == pytest.approx(PMIN)
