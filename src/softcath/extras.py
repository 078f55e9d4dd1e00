"""softcath's optional extras: which import each needs, and one error that names the extra.

The core needs numpy and scipy only (pyproject.toml). A command or a package
that needs more checks its extra before any work starts (:func:`require`), so
that a core-only install says ``pip install 'softcath[plot]'`` up front instead
of failing with a bare ``ModuleNotFoundError`` after minutes of computing.
"""

from __future__ import annotations

import importlib.util

__all__ = ["EXTRAS", "MissingExtraError", "require", "missing_modules", "extra_for_module"]

#: extra (as in ``pip install 'softcath[NAME]'``) -> the import names it provides
EXTRAS: dict[str, tuple[str, ...]] = {
    "plot": ("matplotlib",),
    "web": ("fastapi", "uvicorn", "websockets"),
    "hardware": ("serial",),
    "vision": ("cv2", "matplotlib"),
    "sweep": ("dask", "distributed", "pandas", "pyarrow"),
    "test": ("elastica",),
}


class MissingExtraError(ModuleNotFoundError):
    """An optional package is not installed; the message names the extra that brings it."""

    def __init__(self, extra: str, modules: list[str], what: str = "") -> None:
        self.extra = extra
        names = ", ".join(repr(m) for m in modules)
        plural, them = ("packages", "them") if len(modules) > 1 else ("package", "it")
        subject = f"{what} needs" if what else "this needs"
        super().__init__(f"{subject} the optional {plural} {names}; install {them} with "
                         f"pip install 'softcath[{extra}]'", name=modules[0])


def missing_modules(extra: str, modules: tuple[str, ...] | None = None) -> list[str]:
    """The import names of ``extra`` (or just ``modules`` of it) that are not installed."""
    return [m for m in (modules or EXTRAS[extra]) if importlib.util.find_spec(m) is None]


def require(extra: str, *modules: str, what: str = "") -> None:
    """Raise :class:`MissingExtraError` if ``extra`` (or its named ``modules``) is missing."""
    missing = missing_modules(extra, modules or None)
    if missing:
        raise MissingExtraError(extra, missing, what)


def extra_for_module(name: str | None) -> str | None:
    """The extra that provides import ``name`` (``pyarrow.parquet`` -> ``sweep``), or None."""
    top = (name or "").partition(".")[0]
    for extra, modules in EXTRAS.items():
        if top in modules:
            return extra
    return None
