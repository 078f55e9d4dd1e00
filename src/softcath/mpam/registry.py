"""The MPAM models softcath knows by name: :func:`register_model` adds one.

:func:`get_model` gives the one of a name (made once, shared).

A model is registered with a factory (its class, or any callable returning a
:class:`~softcath.mpam.MuscleModel`), or the string ``"package.module:Factory"``
of one, imported on first use. docs/mpam-model.md, "Adding a model", tells how.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

from ..errors import InputError, check_choice
from ..registry import NamesView, Registry
from ._base import MuscleModel

__all__ = ["register_model", "get_model", "model_names", "MODELS", "DEFAULT_MODEL"]

#: The model used when none is named.
DEFAULT_MODEL = "improved"


_REGISTRY = Registry("MPAM model", "package.module:Factory")
_INSTANCES: dict[str, MuscleModel] = {}


def register_model(name: str, factory: Callable[[], MuscleModel] | str, *,
                   replace: bool = False) -> None:
    """Make ``get_model(name)`` (and ``--model NAME`` of the commands) give this model.

    ``factory()`` must return an object satisfying :class:`MuscleModel` whose
    ``name`` is ``name`` (checked when it is first made). A string
    ``"package.module:Factory"`` is imported only when the model is first used.
    Registering a taken name is refused unless ``replace``.
    """
    _REGISTRY.register(name, factory, replace=replace)
    _INSTANCES.pop(name, None)


def model_names() -> tuple[str, ...]:
    """The registered names, the default first, then in the order they were registered."""
    names = _REGISTRY.names()
    if DEFAULT_MODEL in names:
        names.remove(DEFAULT_MODEL)
        names.insert(0, DEFAULT_MODEL)
    return tuple(names)


#: Names of the models :func:`get_model` knows, the default first (a live view).
MODELS: Sequence[str] = NamesView(model_names)


def _make(name: str) -> MuscleModel:
    model = _REGISTRY.factory(name)()
    if not isinstance(model, MuscleModel):
        missing = [m for m in ("name", "contraction", "force", "state", "critical_pressure",
                               "force_and_slope", "scalar_contraction", "fast_table")
                   if not hasattr(model, m)]
        raise TypeError(f"MPAM model {name!r} does not satisfy softcath.mpam.MuscleModel "
                        f"(missing: {', '.join(missing)}; subclass BaseMuscleModel for the "
                        "optional ones)")
    if model.name != name:
        raise TypeError(f"MPAM model registered as {name!r} calls itself {model.name!r}")
    return model


def get_model(name: str = DEFAULT_MODEL) -> MuscleModel:
    """The model called ``name`` (one of :data:`MODELS`); unknown names raise InputError.

    The models hold no state, so one instance per name is shared.
    """
    if not isinstance(name, str):
        raise InputError(f"MPAM model name must be a string, got {name!r}")
    check_choice("MPAM model", name, model_names())
    if name not in _INSTANCES:
        _INSTANCES[name] = _make(name)
    return _INSTANCES[name]
