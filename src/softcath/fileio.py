"""Files softcath writes for its users: created private, never over an input.

Recordings hold a patient session's pressures and poses, and designs and exports
are derived from them, so softcath creates them readable by their owner (0600)
or owner and group (0640), less the umask, instead of the world-readable 0644
that Python's ``open`` would give. An existing file keeps the mode it has.
"""

from __future__ import annotations

import hashlib
import importlib
import os
import tempfile
import zipfile
from pathlib import Path

from .errors import InputError

__all__ = ["cache_dir", "PRIVATE", "GROUP_READABLE", "create_private", "write_private_text",
           "is_sqlite_file", "refuse_same_file", "source_fingerprint", "load_arrays",
           "save_arrays"]

#: Owner read/write: recordings and CSV exports.
PRIVATE = 0o600
#: Owner read/write, group read: design files a lab shares.
GROUP_READABLE = 0o640

_SQLITE_MAGIC = b"SQLite format 3\x00"


def create_private(path: str | Path, mode: int = PRIVATE) -> None:
    """Create ``path`` empty with ``mode`` if it does not exist (an existing file is kept)."""
    try:
        fd = os.open(os.fspath(path), os.O_WRONLY | os.O_CREAT | os.O_EXCL, mode)
    except FileExistsError:
        return
    except OSError as exc:
        raise InputError(f"cannot create {str(path)!r}: {exc.strerror}") from None
    os.close(fd)


def write_private_text(path: str | Path, text: str, mode: int = PRIVATE) -> None:
    """Write ``text`` (UTF-8) to ``path``, creating it with ``mode``."""
    try:
        fd = os.open(os.fspath(path), os.O_WRONLY | os.O_CREAT | os.O_TRUNC, mode)
        with os.fdopen(fd, "w", encoding="utf-8", newline="") as fh:
            fh.write(text)
    except OSError as exc:
        raise InputError(f"cannot write {str(path)!r}: {exc.strerror}") from None


def read_text(path: str | Path, what: str, encoding: str = "utf-8") -> str:
    """The text of a user's file; a missing, unreadable or non-UTF-8 file is one InputError.

    ``what`` names the file in the message (``"design file"``); ``encoding`` may be
    ``"utf-8-sig"`` for files that spreadsheets save with a byte-order mark.
    """
    p = Path(path)
    try:
        return p.read_text(encoding=encoding)
    except OSError as exc:
        raise InputError(f"cannot read {what} {str(p)!r}: {exc.strerror}") from None
    except UnicodeDecodeError as exc:
        raise InputError(f"{what} {str(p)!r} is not UTF-8 text (byte {exc.start})") from None


def is_sqlite_file(path: str | Path) -> bool:
    """True when ``path`` is a file that starts with SQLite's header."""
    try:
        with open(path, "rb") as fh:
            return fh.read(len(_SQLITE_MAGIC)) == _SQLITE_MAGIC
    except OSError:
        return False


def refuse_same_file(out: str | Path, inputs: list[str | Path], what: str = "output") -> None:
    """Refuse an output path that is one of ``inputs`` (or its WAL/SHM) or any SQLite file.

    Writing a CSV over the recording it was read from would destroy the recording;
    so would writing over any other SQLite file by a slip of the tab key.
    """
    o = Path(out)
    for src in inputs:
        s = Path(src)
        try:
            same = o.exists() and s.exists() and os.path.samefile(o, s)
        except OSError:
            same = False
        base = str(s.resolve())
        names = {base, base + "-wal", base + "-shm", base + "-journal"}
        if same or str(o.resolve()) in names:
            raise InputError(f"{what} {str(o)!r} is the input {str(s)!r} (or part of it); "
                             "give another file name")
    if is_sqlite_file(o):
        raise InputError(f"{what} {str(o)!r} is an existing SQLite file; refusing to "
                         "overwrite it (give another file name)")


def _writable(path: Path) -> bool:
    try:
        path.mkdir(parents=True, exist_ok=True)
        probe = path / f".probe-{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
        return True
    except OSError:
        return False


def cache_dir() -> Path:
    """The directory for what softcath caches for a user (created if needed).

``$SOFTCATH_CACHE_DIR`` if set, else ``$XDG_CACHE_HOME/softcath``, else
``~/.cache/softcath``; when none is writable, ``softcath-<uid>`` in the
system's temporary directory. Look-up tables, the firmware built from the
package and the benchmark's last timings live there.
"""
    candidates = []
    if os.environ.get("SOFTCATH_CACHE_DIR"):
        candidates.append(Path(os.environ["SOFTCATH_CACHE_DIR"]))
    xdg = os.environ.get("XDG_CACHE_HOME")
    if xdg:
        candidates.append(Path(xdg) / "softcath")
    candidates.append(Path.home() / ".cache" / "softcath")
    uid = os.getuid() if hasattr(os, "getuid") else "user"
    candidates.append(Path(tempfile.gettempdir()) / f"softcath-{uid}")
    for path in candidates:
        if _writable(path):
            return path
    raise OSError("no writable cache directory; set SOFTCATH_CACHE_DIR")


# --------------------------------------------------------------------------- cached arrays

def source_fingerprint(*module_names: str) -> str:
    """SHA-256 (16 hex digits) of the source files of the named packages or modules.

    A cached table depends on the code that made it as much as on the design;
    hashing the source makes a cache written by other code miss.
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


def load_arrays(name: str):
    """The numpy arrays cached under ``name`` (a dict), or None if absent or unreadable."""
    import numpy as np

    try:
        path = cache_dir() / f"{name}.npz"
    except OSError:
        return None
    if not path.exists():
        return None
    try:
        with np.load(path, allow_pickle=False) as data:
            return {k: data[k] for k in data.files}
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile):
        return None  # a damaged, cut-short or foreign file: the caller rebuilds it


def save_arrays(name: str, arrays) -> Path | None:
    """Store a dict of numpy arrays under ``name`` atomically; None if there is nowhere to write.

    The arrays go to a private temporary file in the cache directory, which is
    then renamed over ``name``: two processes building the same table never
    read each other's half-written file, and a build cut short leaves none.
    """
    import numpy as np

    try:
        directory = cache_dir()
    except OSError:
        return None
    path = directory / f"{name}.npz"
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
