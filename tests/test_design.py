"""The design dataclasses, the paper's preset and TOML round trips."""

import math

import numpy as np
import pytest

from softcath.design import (
    LOCKING_ANGLE,
    PAPER_PROTOTYPE,
    PAPER_SCHEME,
    PRESETS,
    design_from_dict,
    design_to_dict,
    flexural_rigidity_from_tip_load,
    load_design,
    load_preset,
    save_design,
)
from softcath.errors import InputError


@pytest.mark.parametrize("preset", PRESETS)
def test_preset_stated_values(preset):
    d = load_preset(preset)
    m = d.muscle
    # Fig. 6-8 captions: alpha = 36 deg, r_i = 0.25 mm, r_o = 0.55 mm, r_n = 0.04 mm,
    # m = 30, phi = 5 mm, E = 0.35 MPa, nu = 0.499; section 2: 45 mm MPAM.
    assert m.length == pytest.approx(45e-3)
    assert m.inner_radius == pytest.approx(0.25e-3)
    assert m.outer_radius == pytest.approx(0.55e-3)
    assert m.strand_radius == pytest.approx(0.04e-3)
    assert m.strand_count == 30
    assert math.degrees(m.braid_angle) == pytest.approx(36.0)
    assert m.frustum_length == pytest.approx(5e-3)
    assert m.poisson_ratio == pytest.approx(0.499)
    if preset == "paper_scheme":  # section 3.2: E = 0.35 MPa (the physical preset fits it)
        assert m.bladder_modulus == pytest.approx(0.35e6)
    # Section 4: muscles at 307.5, 219 and 75 degrees; 15 segments (section 4.1).
    np.testing.assert_allclose(np.degrees(d.muscle_angles), [307.5, 219.0, 75.0])
    assert d.segments == 15
    # Section 2: 827 kPa reservoir, 1034 kPa transducer.
    assert d.max_pressure == pytest.approx(827e3)
    assert d.transducer_range == pytest.approx(1034e3)


def test_flexural_rigidity_from_paper_tip_load():
    # Section 4: 0.1 N at the tip deflects ~15 mm; section 2: 50 mm long.
    # Cantilever EI = F L^3 / (3 delta) = 0.1 N (50 mm)^3 / (3 x 15 mm) = 277.78 N mm^2
    # (docs/design-gaps.md, "Flexural rigidity": 277.8 N mm^2).
    ei = flexural_rigidity_from_tip_load(0.1, 15e-3, 50e-3)
    assert ei * 1e6 == pytest.approx(277.78, abs=0.01)  # N mm^2
    # The paper's scheme (section 4, step 4) uses exactly this EI.
    assert PAPER_SCHEME.flexural_rigidity == pytest.approx(ei, rel=1e-9)


def test_locking_angle():
    # tan^2(theta) = 2 at the locking angle of a braided sleeve (54.7356 deg).
    assert math.degrees(LOCKING_ANGLE) == pytest.approx(54.7356, abs=1e-4)


def test_braid_quantities_of_the_stated_muscle():
    # Fig. 4's braid unwrapped: b cos(theta0) = l0 and b sin(theta0) = 2 pi N r. For the
    # stated 45 mm muscle, 36 deg braid and r = r_o = 0.55 mm (no gap): b = 45 / cos 36 deg
    # = 55.623 mm and N = 55.623 sin 36 deg / (2 pi 0.55) = 9.4609 turns.
    m = PAPER_PROTOTYPE.muscle.replace(length=45e-3, braid_angle=math.radians(36.0),
                                       outer_radius=0.55e-3, initial_gap=0.0)
    assert m.strand_length * 1e3 == pytest.approx(55.623, abs=5e-4)
    assert m.turns == pytest.approx(9.4609, abs=1e-4)
    assert m.braid_radius * 1e3 == pytest.approx(0.55)


def test_toml_round_trip(tmp_path):
    path = tmp_path / "d.toml"
    save_design(PAPER_PROTOTYPE, path, header="test")
    assert load_design(path) == PAPER_PROTOTYPE
    changed = PAPER_PROTOTYPE.replace(muscle_offset=5e-3,
                                      muscle=PAPER_PROTOTYPE.muscle.replace(frustum_growth=2e3))
    save_design(changed, path)
    assert load_design(path) == changed


@pytest.mark.parametrize(
    "changes, words",
    [
        ({"inner_radius": -1e-4}, ["inner_radius", "-0.1 mm"]),
        ({"inner_radius": 0.6e-3}, ["inner_radius", "outer_radius"]),
        ({"braid_angle": math.radians(60)}, ["braid_angle", "60 deg", "54.7356"]),
        ({"braid_angle": 0.0}, ["braid_angle", "0 deg"]),
        ({"length": float("nan")}, ["length", "NaN"]),
        ({"length": 9e-3}, ["length", "frustum_length"]),
        ({"poisson_ratio": 0.5}, ["poisson_ratio"]),
        ({"strand_count": 2.5}, ["strand_count"]),
    ],
)
def test_bad_muscle_values(changes, words):
    with pytest.raises(InputError) as info:
        PAPER_PROTOTYPE.muscle.replace(**changes)
    for w in words:
        assert w in str(info.value)


@pytest.mark.parametrize(
    "changes, words",
    [
        ({"muscle_offset": -1e-3}, ["muscle_offset", "mm"]),
        ({"segments": 0}, ["segments"]),
        ({"max_pressure": 2000e3}, ["max_pressure", "transducer_range"]),
        ({"muscle_angles": (0.0, 1.0)}, ["muscle_angles"]),
        ({"flexural_rigidity": float("nan")}, ["flexural_rigidity", "NaN"]),
    ],
)
def test_bad_design_values(changes, words):
    with pytest.raises(InputError) as info:
        PAPER_PROTOTYPE.replace(**changes)
    for w in words:
        assert w in str(info.value)


def test_bad_files(tmp_path):
    with pytest.raises(InputError, match="cannot read"):
        load_design(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("this is = = not toml")
    with pytest.raises(InputError, match="not valid TOML"):
        load_design(bad)
    data = design_to_dict(PAPER_PROTOTYPE)
    data["muscle"]["lenght_mm"] = 45.0
    with pytest.raises(InputError, match="unknown key 'lenght_mm'"):
        design_from_dict(data)
    data = design_to_dict(PAPER_PROTOTYPE)
    del data["muscle"]["length_mm"]
    with pytest.raises(InputError, match="missing key"):
        design_from_dict(data)
    data = design_to_dict(PAPER_PROTOTYPE)
    data["muscle"]["length_mm"] = "long"
    with pytest.raises(InputError, match="must be a number"):
        design_from_dict(data)


def test_muscle_index():
    assert PAPER_PROTOTYPE.muscle_index("g") == 1
    with pytest.raises(InputError, match="unknown muscle 'X'"):
        PAPER_PROTOTYPE.muscle_index("X")


def test_braid_friction_field():
    # softcath's addition to the paper's symbols (docs/mpam-model.md): a dimensionless
    # friction coefficient >= 0, default 0 (frictionless braid), in the TOML as
    # braid_friction without a unit suffix.
    # Only the paper-scheme reproduction holds its load step by friction.
    m = PAPER_SCHEME.muscle
    assert m.braid_friction == pytest.approx(0.2)
    assert design_to_dict(PAPER_SCHEME)["muscle"]["braid_friction"] == pytest.approx(0.2)
    with pytest.raises(InputError, match="braid_friction"):
        m.replace(braid_friction=-0.1)
    from softcath.design import MuscleGeometry

    plain = {k: getattr(m, k) for k in ("length", "inner_radius", "outer_radius",
                                         "strand_radius", "strand_count", "braid_angle",
                                         "frustum_length", "bladder_modulus", "poisson_ratio",
                                         "braid_modulus", "initial_gap")}
    assert MuscleGeometry(**plain).braid_friction == 0.0


def test_presets_named_and_labelled():
    from importlib import resources

    assert PRESETS[0] == "paper_prototype"
    assert load_preset("paper_scheme") == PAPER_SCHEME
    assert load_preset("paper_prototype") == PAPER_PROTOTYPE
    text = resources.files("softcath").joinpath("presets", "paper_scheme.toml").read_text()
    assert "PAPER-SCHEME REPRODUCTION" in text
    # Section 4.1 / Table 1: the scheme's offset 4.5 mm, kept with the section 3.1 law.
    assert PAPER_SCHEME.muscle_offset == pytest.approx(4.5e-3)
    assert PAPER_SCHEME.muscle.law == "improved"
    with pytest.raises(InputError, match="unknown preset 'nope'"):
        load_preset("nope")


def test_law_field_round_trip(tmp_path):
    path = tmp_path / "d.toml"
    changed = PAPER_SCHEME.replace(muscle=PAPER_SCHEME.muscle.replace(law="ideal"))
    save_design(changed, path)
    assert 'law = "ideal"' in path.read_text()
    assert load_design(path).muscle.law == "ideal"
    with pytest.raises(InputError, match="law"):
        PAPER_SCHEME.muscle.replace(law="")
    data = design_to_dict(PAPER_SCHEME)
    data["muscle"]["law"] = 3
    with pytest.raises(InputError, match="must be a name"):
        design_from_dict(data)
    # Files written before the key existed are the section 3.1 model.
    del data["muscle"]["law"]
    assert design_from_dict(data).muscle.law == "improved"
