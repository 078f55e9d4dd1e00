"""The exceptions softcath raises, and the checks that raise them.

Every bad value is reported with its name, the value, its unit and what is
allowed, so that the command line can print it as one line and the web API as
an HTTP 422 body without further formatting.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np

from .units import KPA, MM, UM

__all__ = [
    "SoftcathError",
    "InputError",
    "ConvergenceError",
    "BackendError",
    "ForwardUnavailable",
    "CommandRefused",
    "check_finite",
    "check_range",
    "check_choice",
    "format_interval",
    "check_writable_path",
]


class SoftcathError(Exception):
    """Base class of every error softcath raises on purpose."""


class InputError(SoftcathError, ValueError):
    """A value given to softcath is out of range, of the wrong kind or not finite."""


class ConvergenceError(SoftcathError, RuntimeError):
    """A solver did not reach its tolerance; the message says how far it got."""


class BackendError(SoftcathError, RuntimeError):
    """A pressure back-end (simulator, simavr, serial board) failed or was lost."""


class ForwardUnavailable(SoftcathError, RuntimeError):
    """softcath.kinematics is not installed or lacks what inverse kinematics needs."""


class CommandRefused(SoftcathError):
    """A command that a session does not take (for example, any command during a replay).

    The web API answers it with HTTP 409: the request was well formed, the
    session's state refuses it.
    """


def _fmt(value: float) -> str:
    return f"{value:.6g}"


def format_interval(low: float | None, high: float | None, *, low_open: bool = False,
                    high_open: bool = False) -> str:
    """An interval as a person reads it: ``[0, 827]``, ``(0, inf]``."""
    left = "(" if low_open else "["
    right = ")" if high_open else "]"
    lo = "-inf" if low is None else _fmt(low)
    hi = "inf" if high is None else _fmt(high)
    return f"{left}{lo}, {hi}{right}"


def check_finite(name: str, value, unit: str) -> np.ndarray:
    """Return ``value`` as a float array, or raise if any element is NaN or infinite."""
    arr = np.asarray(value, dtype=float)
    if not np.all(np.isfinite(arr)):
        bad = arr[~np.isfinite(arr)].flat[0] if arr.ndim else float(arr)
        raise InputError(f"{name} must be a finite number of {unit}, got {bad}")
    return arr


def check_range(
    name: str,
    value,
    unit: str,
    low: float | None = None,
    high: float | None = None,
    *,
    low_open: bool = False,
    high_open: bool = False,
    scale: float = 1.0,
) -> np.ndarray:
    """Check that every element of ``value`` lies in [low, high] (or the open ends asked).

    ``scale`` converts the SI value to the unit named in the message (for
    example ``1 / MM`` to report metres as millimetres), so that a user who typed
    millimetres reads millimetres.
    """
    arr = check_finite(name, np.asarray(value, dtype=float) * scale, unit) / scale
    shown = arr * scale
    lo = None if low is None else low * scale
    hi = None if high is None else high * scale
    for upper, bad in ((False, None if lo is None else (shown <= lo if low_open else shown < lo)),
                       (True, None if hi is None else (shown >= hi if high_open else shown > hi))):
        if bad is None or not bad.any():
            continue
        # The message is built only here: the solvers check every call's inputs.
        v = shown[bad].flat[0] if shown.ndim else float(shown)
        allowed = format_interval(lo, hi, low_open=low_open, high_open=high_open)
        slip = _unit_slip(v, unit, lo, hi) if upper else ""
        raise InputError(f"{name} = {_fmt(v)} {unit} is out of range; allowed {allowed} {unit}"
                         + slip)
    return arr


#: unit a value is asked in -> (a unit people often type instead, its size in the asked unit)
_UNIT_SLIPS = {"kPa": ("Pa", 1 / KPA), "mm": ("um", UM / MM)}


def _unit_slip(value: float, unit: str, low: float | None, high: float | None) -> str:
    """"; did you give Pa?" when a value far above the range would fit it in the usual slip."""
    if unit not in _UNIT_SLIPS or high is None or value < 10 * high:
        return ""
    other, size = _UNIT_SLIPS[unit]
    converted = value * size
    if (low is None or converted >= low) and (high is None or converted <= high):
        return f"; did you give {other}? {_fmt(value)} {other} is {_fmt(converted)} {unit}"
    return ""


def check_choice(name: str, value: str, choices: Iterable[str]) -> str:
    """Check that ``value`` is one of ``choices``."""
    options = list(choices)
    if value not in options:
        raise InputError(f"unknown {name} {value!r}; choose one of {', '.join(options)}")
    return value


def check_writable_path(path, what: str = "output"):
    """Refuse a file path that cannot be written, before any work is done; return it as a Path."""
    import os
    from pathlib import Path

    p = Path(path)
    if p.is_dir():
        raise InputError(f"{what} {str(p)!r} is a directory; give a file name")
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.is_dir():
        raise InputError(f"cannot write {str(p)!r}: the folder {str(parent)!r} does not exist")
    if not os.access(parent, os.W_OK) or (p.exists() and not os.access(p, os.W_OK)):
        raise InputError(f"cannot write {str(p)!r}: permission denied")
    return p


def is_finite_number(value) -> bool:
    """True for a real, finite int or float (bools excluded)."""
    return (
        isinstance(value, (int, float))
        and not isinstance(value, bool)
        and math.isfinite(float(value))
    )
