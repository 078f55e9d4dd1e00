"""Where look-up tables live on disk, and the key that says which design they belong to.

A table is built once per design from forward kinematics and stored as an
``.npz`` file in the user's cache directory: ``$SOFTCATH_CACHE_DIR`` if set,
else ``$XDG_CACHE_HOME/softcath``, else ``~/.cache/softcath``; when none of
these is writable, a ``softcath-<uid>`` folder in the system's temporary
directory. The file name is a SHA-256 of the design (in file units), the table
layout version and a fingerprint of the source of the forward model that made
it, so that a changed design or a changed model never reads a stale table. The
helpers are shared (:mod:`softcath.fileio`, :func:`softcath.design.design_key`):
the rod model keeps its fast table the same way.
"""

from __future__ import annotations

from ..design import design_key
from ..fileio import cache_dir, load_arrays, save_arrays, source_fingerprint

__all__ = ["cache_dir", "design_key", "source_fingerprint", "load_arrays", "save_arrays"]
