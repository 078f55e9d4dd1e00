"""The MPAM model registry: one way to add a model (docs/mpam-model.md, "Adding a model")."""

from __future__ import annotations

import math
import sys
import types

import numpy as np
import pytest

from softcath.design import PAPER_PROTOTYPE
from softcath.errors import InputError
from softcath.mpam import (
    MODELS,
    BaseMuscleModel,
    MuscleModel,
    fast_contraction,
    get_model,
    model_names,
    register_model,
)
from softcath.mpam import registry as registry_module

MUSCLE = PAPER_PROTOTYPE.muscle


class LinearModel(BaseMuscleModel):
    """A toy law of one's own: contraction = 10 mm per MPa, less 1 mm per N (smooth, no root)."""

    name = "linear"

    def contraction(self, muscle, pressure_pa, force_n=0.0):
        return 1e-8 * np.asarray(pressure_pa, float) - 1e-3 * np.asarray(force_n, float)

    def force(self, muscle, pressure_pa, length_m):
        return (1e-8 * np.asarray(pressure_pa, float) - (muscle.length - length_m)) / 1e-3

    def state(self, muscle, pressure_pa, force_n=0.0):
        raise NotImplementedError

    def critical_pressure(self, muscle, force_n=0.0):
        return 1e5 * np.asarray(force_n, float)


@pytest.fixture
def registry(monkeypatch):
    """The registry and its instances, restored after the test."""
    monkeypatch.setattr(registry_module, "_REGISTRY", registry_module._REGISTRY.copy())
    monkeypatch.setattr(registry_module, "_INSTANCES", dict(registry_module._INSTANCES))
    fast_contraction.cache_clear()
    yield registry_module._REGISTRY
    fast_contraction.cache_clear()


def test_the_built_in_models_default_first():
    assert model_names()[0] == "improved" == MODELS[0]
    assert set(MODELS) >= {"improved", "ideal", "tondu", "hocking"}
    for name in MODELS:
        assert isinstance(get_model(name), MuscleModel)


def test_a_registered_model_is_everywhere_the_names_are(registry):
    register_model("linear", LinearModel)
    # MODELS is a live view: a module that imported it earlier sees the new name
    assert "linear" in MODELS and MODELS[-1] == "linear" and len(MODELS) == len(model_names())
    m = get_model("linear")
    assert m is get_model("linear")  # one shared instance
    assert float(m.contraction(MUSCLE, 500e3)) == pytest.approx(5e-3)


def test_base_model_gives_a_table_of_its_own_contraction(registry):
    register_model("linear", LinearModel)
    fast = fast_contraction(MUSCLE, "linear")
    # 0.5 MPa and 0.3 N: 5 mm - 0.3 mm (the law above, exact in a bicubic table)
    assert fast(500e3, 0.3) == pytest.approx(4.7e-3, abs=1e-9)
    assert fast.kind == "table"


def test_closed_forms_are_part_of_the_protocol():
    # The ideal braid's closed form (Chou-Hannaford) is the model's own scalar path;
    # free, it sits at the locking length b / sqrt(3) for any P > 0.
    scalar = get_model("ideal").scalar_contraction(MUSCLE)
    assert scalar(689.4e3, 0.0) == pytest.approx(
        MUSCLE.length - MUSCLE.strand_length / math.sqrt(3.0), rel=1e-12)
    assert scalar(689.4e3, 0.5) == pytest.approx(
        float(get_model("ideal").contraction(MUSCLE, 689.4e3, 0.5)), rel=1e-12)
    # the models without a closed form decline it
    assert get_model("hocking").scalar_contraction(MUSCLE) is None
    assert get_model("improved").scalar_contraction(MUSCLE) is None


def test_a_string_factory_is_imported_on_first_use(registry, monkeypatch):
    mod = types.ModuleType("softcath_test_lazy_model")
    mod.LinearModel = LinearModel
    register_model("linear", "softcath_test_lazy_model:LinearModel")
    assert "softcath_test_lazy_model" not in sys.modules
    monkeypatch.setitem(sys.modules, "softcath_test_lazy_model", mod)
    assert isinstance(get_model("linear"), LinearModel)


def test_bad_registrations_are_refused(registry):
    with pytest.raises(InputError, match="already registered"):
        register_model("ideal", LinearModel)
    with pytest.raises(InputError, match="module:Factory"):
        register_model("x", "softcath.mpam.ideal")
    with pytest.raises(InputError, match="letters, digits"):
        register_model("two words", LinearModel)

    class NoFastPaths:  # the four methods only, without BaseMuscleModel
        name = "bare"
        contraction = force = state = critical_pressure = LinearModel.contraction

    register_model("bare", NoFastPaths)
    with pytest.raises(TypeError, match="missing: force_and_slope, scalar_contraction, fast_table"):
        get_model("bare")
    register_model("misnamed", LinearModel)
    with pytest.raises(TypeError, match="calls itself 'linear'"):
        get_model("misnamed")


def test_unknown_model_lists_the_registered_ones():
    with pytest.raises(InputError, match="unknown MPAM model 'schulte'; choose one of improved"):
        get_model("schulte")
