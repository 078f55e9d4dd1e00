"""Names to factories: the one registry behind ``register_backend`` and ``register_model``.

A factory is a callable, or the string ``"package.module:attr"`` of one, imported
only when first used (so a part that needs an optional dependency costs nothing
until it is chosen). Each entry can carry keyword details (a back-end's usage).
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Iterator, Sequence
from typing import Any

from .errors import InputError

__all__ = ["Registry", "NamesView"]


class Registry:
    """Named factories of one kind (``what``, as error messages name it), in registration order."""

    def __init__(self, what: str, string_form: str) -> None:
        self.what = what
        self.string_form = string_form  # how a string factory is written, for messages
        self._entries: dict[str, tuple[Callable[..., Any] | str, dict[str, Any]]] = {}

    def register(self, name: str, factory: Callable[..., Any] | str, *, replace: bool = False,
                 **details: Any) -> None:
        """Add ``name``; a taken name is refused unless ``replace``."""
        plain = isinstance(name, str) and name.replace("_", "").replace("-", "").isalnum()
        if not plain:
            raise InputError(f"{self.what} name {name!r} must be letters, digits, '-' or '_'")
        if name in self._entries and not replace:
            raise InputError(f"a {self.what} named {name!r} is already registered "
                             "(pass replace=True to replace it)")
        if isinstance(factory, str) and ":" not in factory:
            raise InputError(f"{self.what} factory {factory!r} must be '{self.string_form}'")
        if not isinstance(factory, str) and not callable(factory):
            raise InputError(f"{self.what} factory for {name!r} must be callable or "
                             f"'{self.string_form}'")
        self._entries[name] = (factory, details)

    def names(self) -> list[str]:
        """The registered names, in the order they were registered."""
        return list(self._entries)

    def details(self, name: str) -> dict[str, Any]:
        """The keyword details ``name`` was registered with."""
        return self._entries[name][1]

    def factory(self, name: str) -> Callable[..., Any]:
        """The factory of ``name``, imported now if it was given as a string."""
        factory = self._entries[name][0]
        if isinstance(factory, str):
            module, _, attr = factory.partition(":")
            factory = getattr(importlib.import_module(module), attr)
        return factory

    def copy(self) -> Registry:
        """An independent copy (tests register into one and throw it away)."""
        other = Registry(self.what, self.string_form)
        other._entries = dict(self._entries)
        return other

    def __contains__(self, name: object) -> bool:
        return name in self._entries

    def __len__(self) -> int:
        return len(self._entries)


class NamesView(Sequence):
    """A live, read-only sequence of the names ``names()`` gives (a registry's, in its order).

    A module constant such as ``MODELS = NamesView(model_names)`` then also
    lists what is registered after it was made (a command's choices, a plug-in).
    """

    def __init__(self, names: Callable[[], Sequence[str]]) -> None:
        self._names = names

    def __getitem__(self, i):
        return tuple(self._names())[i]

    def __len__(self) -> int:
        return len(self._names())

    def __iter__(self) -> Iterator[str]:
        return iter(tuple(self._names()))

    def __contains__(self, name) -> bool:
        return name in self._names()

    def __eq__(self, other) -> bool:
        return tuple(self) == tuple(other) if isinstance(other, Sequence) else NotImplemented

    def __hash__(self) -> int:
        return hash(tuple(self))

    def __repr__(self) -> str:
        return repr(tuple(self._names()))
