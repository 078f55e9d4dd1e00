"""Skip a test (or a whole test module) when an optional extra of softcath is not installed.

On a core-only install the extras' tests skip with the extra to install; under
``make test`` (everything installed, SOFTCATH_NO_SKIP=1) a skip is a failure,
so nothing is skipped there unnoticed (tests/conftest.py).
"""

from __future__ import annotations

import pytest

from softcath.extras import missing_modules

__all__ = ["need"]


def need(extra: str, *modules: str) -> None:
    """Skip unless ``extra`` (or just its ``modules``) is installed; works at module level too."""
    missing = missing_modules(extra, modules or None)
    if missing:
        pytest.skip(f"needs the {extra} extra ({', '.join(missing)} missing): "
                    f"pip install 'softcath[{extra}]'", allow_module_level=True)
