"""softcath.calibrate: known parameters recovered from synthetic data within their intervals.

The data are made by the model itself at known ("true") parameter values,
with Gaussian noise of a stated size; the fit starts from the paper's
prototype. What is checked:

* the true values lie inside the 95 % confidence intervals, and over many
  noise draws they do so about 95 % of the time while the intervals' width
  matches the scatter of the estimates (the intervals are neither too
  narrow nor too wide);
* the kinematic parameters (a, EI, a muscle angle) from measured tips;
* the vectorised residuals equal the one-point-at-a-time reference;
* the calibrated design file reads back with the fitted values.
"""

from __future__ import annotations

import numpy as np
import pytest

from softcath import PAPER_PROTOTYPE
from softcath.calibrate import (
    MuscleTable,
    TipTable,
    calibrate,
    get_parameter,
    residuals,
    residuals_reference,
    write_calibrated_design,
)
from softcath.calibrate.params import with_display_values
from softcath.design import load_design
from softcath.mpam import MODELS, get_model

NOISE_MM = 0.02  # bench noise of the synthetic contractions (mm), ~1/40 of Fig. 3's error bars


def _grid():
    # 8 pressures x 4 loads: the kind of table Fig. 6-8 come from (0-827 kPa, loads to 1.5 N).
    p, f = np.meshgrid(np.linspace(150e3, 800e3, 8), np.linspace(0.0, 1.5, 4))
    return p.ravel(), f.ravel()


def _truth(names, values):
    return with_display_values(PAPER_PROTOTYPE, [get_parameter(n) for n in names], values)


def _muscle_table(design, model, seed, noise_mm=NOISE_MM):
    p, f = _grid()
    c = np.asarray(get_model(model).contraction(design.muscle, p, f))
    rng = np.random.default_rng(seed)
    return MuscleTable(f"synthetic-{seed}", p, f, c + rng.normal(0.0, noise_mm * 1e-3, p.size),
                       np.full(p.size, np.nan))


# Tondu-Lopez (closed form, fast): braid angle, gap and frustum length, away from the preset.
TONDU_NAMES = ("theta0", "gap", "phi")
TONDU_TRUE = (33.0, PAPER_PROTOTYPE.muscle.initial_gap * 1e3 + 0.04, 4.0)


def test_tondu_truth_inside_intervals_and_intervals_calibrated():
    truth = _truth(TONDU_NAMES, TONDU_TRUE)
    estimates, errors, covered = [], [], []
    for seed in range(20):
        res = calibrate(PAPER_PROTOTYPE, [_muscle_table(truth, "tondu", seed)],
                        ",".join(TONDU_NAMES), model="tondu")
        assert res.converged and res.identifiable
        assert res.dof == 32 - 3
        # The residual left is the noise: sigma estimate within 40 % of the 0.02 mm drawn.
        assert res.sigma_mm == pytest.approx(NOISE_MM, rel=0.4)
        estimates.append([e.value for e in res.parameters])
        errors.append([e.fitted_std_error for e in res.parameters])
        covered.append([e.contains(v) for e, v in zip(res.parameters, TONDU_TRUE, strict=True)])
    covered = np.array(covered)
    # 95 % intervals: with 20 draws, P(fewer than 16 covered) is 0.3 % for a correct interval.
    assert np.all(covered.sum(axis=0) >= 16), covered.sum(axis=0)
    # The reported standard error matches the scatter of the estimates across draws
    # (the sample standard deviation of 20 draws is within ~35 % of the truth at 2 sigma).
    scatter = np.std(estimates, axis=0, ddof=1)
    reported = np.mean(errors, axis=0)
    np.testing.assert_allclose(scatter / reported, 1.0, atol=0.5)
    # Unbiased: the mean estimate within 3 standard errors of the mean of the truth.
    bias = np.abs(np.mean(estimates, axis=0) - np.array(TONDU_TRUE))
    assert np.all(bias <= 3 * scatter / np.sqrt(20)), (bias, scatter)


@pytest.mark.skipif("improved" not in MODELS, reason="the improved MPAM model is not in the tree")
def test_improved_model_recovers_modulus_gap_and_kappa():
    # The parameters the paper leaves unstated (section 3.1-3.2): E, delta and kappa.
    names, true = ("E", "gap", "kappa"), (0.5, 0.06, 2.0)
    truth = _truth(names, true)
    res = calibrate(PAPER_PROTOTYPE, [_muscle_table(truth, "improved", seed=3)], names,
                    model="improved")
    assert res.converged
    assert res.rms_after_mm < res.rms_before_mm
    assert res.rms_after_mm == pytest.approx(NOISE_MM, rel=0.5)
    for e, v in zip(res.parameters, true, strict=True):
        assert e.contains(v), (e.name, e.value, e.ci_low, e.ci_high, v)
    # kappa is fitted as 1/kappa: its interval in kappa may be open above, never below.
    kappa = res.estimate("kappa")
    assert kappa.fitted_quantity == "1/kappa" and kappa.fitted_unit == "mm/N"
    assert 0 < kappa.ci_low <= kappa.value <= kappa.ci_high


class LinearMuscle:
    """A test double MPAM: Table 1's two points (7.6 mm free, 6.9 mm under 1.69 N at 689.4 kPa,
    section 4.1) on a power law in pressure, linear in load, scaled with the muscle's length."""

    name = "linear-double"

    def contraction(self, muscle, pressure_pa, force_n=0.0):
        p = np.asarray(pressure_pa, dtype=float)
        f = np.asarray(force_n, dtype=float)
        scale = muscle.length / 45e-3
        free = 7.6e-3 * scale * (p / 689.4e3) ** 0.8
        return free - (0.7e-3 / 1.69) * scale * f


def _tip_pressures():
    rows = []
    for k in range(3):
        for p in (300e3, 550e3, 800e3):
            t = np.zeros(3)
            t[k] = p
            rows.append(t)
    for i, j in ((0, 1), (1, 2), (2, 0)):
        t = np.zeros(3)
        t[i], t[j] = 600e3, 400e3
        rows.append(t)
    return np.array(rows)


def test_tip_data_recover_offset_rigidity_and_angle():
    from softcath.kinematics import solve_pose

    names, true = ("a", "EI", "angle_R"), (4.2, 320.0, 300.0)
    truth = _truth(names, true)
    model = LinearMuscle()
    pressures = _tip_pressures()
    tip = solve_pose(truth, pressures, contraction=lambda p, f: model.contraction(
        truth.muscle, p, f), polylines=False).tip_m
    noise = np.random.default_rng(0).normal(0.0, 0.3e-3, tip.shape)  # 0.3 mm, cf. 2 mm (4.1)
    table = TipTable("tips", pressures, tip + noise)
    res = calibrate(PAPER_PROTOTYPE, [table], names, model=model)
    assert res.converged and res.kinematics_converged
    assert res.model == "linear-double"
    for e, v in zip(res.parameters, true, strict=True):
        assert e.contains(v), (e.name, e.value, e.ci_low, e.ci_high, v)
    assert res.rms_after_mm < 0.5 < res.rms_before_mm
    # a and EI trade off (F* = 3 EI delta / (L^2 a)): the correlation says so.
    assert abs(res.correlation[0, 1]) > 0.5


def test_front_view_tips_without_z():
    from softcath.kinematics import solve_pose

    truth = _truth(("angle_G",), (225.0,))
    model = LinearMuscle()
    pressures = _tip_pressures()
    tip = solve_pose(truth, pressures, contraction=lambda p, f: model.contraction(
        truth.muscle, p, f), polylines=False).tip_m.copy()
    tip[:, 2] = np.nan
    res = calibrate(PAPER_PROTOTYPE, [TipTable("front", pressures, tip)], "angle_G",
                    model=model)
    assert res.residual_count == 2 * len(pressures)
    assert res.estimate("angle_G").value == pytest.approx(225.0, abs=1e-4)


def test_vectorised_residuals_equal_reference():
    truth = _truth(TONDU_NAMES, TONDU_TRUE)
    tab = _muscle_table(truth, "tondu", seed=1)
    lengths = np.where(np.arange(len(tab)) % 2 == 0, 40e-3, np.nan)  # two muscles in one file
    tab2 = MuscleTable("two lengths", tab.pressure, tab.force, tab.contraction, lengths)
    model = LinearMuscle()
    from softcath.kinematics import solve_pose

    pressures = _tip_pressures()[:5]
    tip = solve_pose(PAPER_PROTOTYPE, pressures, contraction=lambda p, f: model.contraction(
        PAPER_PROTOTYPE.muscle, p, f), polylines=False).tip_m + 1e-4
    tips = TipTable("tips", pressures, tip)
    for mdl, sets in (("tondu", [tab, tab2]), (model, [tips])):
        fast = residuals(truth, mdl, sets)
        ref = residuals_reference(truth, mdl, sets)
        for a, b in zip(fast, ref, strict=True):
            # Equilibrium tolerance of the kinematics is 1e-9 m (DEFAULT_TOLERANCE).
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-8)


def test_calibrated_design_file(tmp_path):
    truth = _truth(TONDU_NAMES, TONDU_TRUE)
    res = calibrate(PAPER_PROTOTYPE, [_muscle_table(truth, "tondu", seed=5)], TONDU_NAMES,
                    model="tondu")
    path = write_calibrated_design(res, tmp_path / "mine.toml")
    back = load_design(path)
    assert back.muscle.braid_angle == pytest.approx(res.design.muscle.braid_angle, rel=1e-9)
    assert back.muscle.initial_gap == pytest.approx(res.estimate("gap").value * 1e-3, rel=1e-9)
    assert back.muscle_offset == PAPER_PROTOTYPE.muscle_offset  # not fitted: unchanged
    text = path.read_text()
    assert "Calibrated by softcath calibrate" in text and "braid_angle_deg =" in text
    assert "95 % confidence intervals" in text
