"""Where look-up tables live on disk, and the key that says which design they belong to.

A table is built once per design from forward kinematics and stored as an
``.npz`` file in the user's cache directory: ``$SOFTCATH_CACHE_DIR`` if set,
else ``$XDG_CACHE_HOME/softcath``, else ``~/.cache/softcath``; when none of
these is writable, a ``softcath-<uid>`` folder in the system's temporary
directory. The file name is a SHA-256 of the design (in file units), the table
layout version and a fingerprint of the source of the forward model that made
it, so that a changed design or a changed model never reads a stale table.
"""

from __future__ import annotations

import hashlib
import importlib
import json
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from ..design import EndEffectorDesign, design_to_dict
from ..fileio import cache_dir

__all__ = ["cache_dir", "design_key", "source_fingerprint", "load_arrays", "save_arrays"]


def source_fingerprint(*module_names: str) -> str:
    """SHA-256 (16 hex digits) of the source files of the named packages or modules.

    The tables depend on the forward model's code as much as on the design;
    hashing the source makes a cache written by an older model miss.
    """
    h = hashlib.sha256()
    for name in module_names:
        module = importlib.import_module(name)
        files: list[Path] = []
        if hasattr(module, "__path__"):
            for root in module.__path__:
                files.extend(sorted(Path(root).rglob("*.py")))
        elif getattr(module, "__file__", None):
            files.append(Path(module.__file__))
        for path in files:
            h.update(path.name.encode())
            h.update(path.read_bytes())
    return h.hexdigest()[:16]


def design_key(design: EndEffectorDesign, **extra: Any) -> str:
    """A stable hex key of the design and any extra settings (method, sample count...)."""
    payload = {"design": design_to_dict(design), "extra": extra}
    text = json.dumps(payload, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:24]


def load_arrays(name: str) -> dict[str, np.ndarray] | None:
    """The arrays cached under ``name``, or None if absent or unreadable."""
    try:
        path = cache_dir() / f"{name}.npz"
    except OSError:
        return None
    if not path.exists():
        return None
    try:
        with np.load(path, allow_pickle=False) as data:
            return {k: data[k] for k in data.files}
    except (OSError, ValueError, EOFError):
        return None  # a half-written or foreign file: rebuild it


def save_arrays(name: str, arrays: dict[str, np.ndarray]) -> Path | None:
    """Store ``arrays`` under ``name`` atomically; None if there is nowhere to write."""
    try:
        directory = cache_dir()
    except OSError:
        return None
    path = directory / f"{name}.npz"
    # Write to a private temporary file and rename, so that two processes
    # building the same table never read each other's half-written file.
    fd, tmp = tempfile.mkstemp(dir=directory, prefix=f".{name}-", suffix=".npz")
    try:
        with os.fdopen(fd, "wb") as fh:
            np.savez(fh, **arrays)
        os.replace(tmp, path)
    except OSError:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        return None
    return path
