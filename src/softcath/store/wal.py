"""Check a recording's write-ahead log (``FILE.db-wal``) for frames SQLite would skip.

SQLite reads a WAL up to its first frame whose salt or checksum does not match
and silently ignores the rest: a log damaged in its header or in its middle
reads as a shorter (or empty) recording with no error at all. This module walks
the log as SQLite's file format documents it (sqlite.org/fileformat2.html,
"The Write-Ahead Log") and reports how many frames of the log's current
generation could not be used, so that readers and exporters can say so instead
of exporting fewer rows with exit status 0.

Frames left over from an earlier generation of the log (after a checkpoint
restarted it) carry other salts and are not damage; frames of the current
generation after the first bad one are.
"""

from __future__ import annotations

import os
import struct
from dataclasses import dataclass
from pathlib import Path

__all__ = ["WalReport", "check_wal"]

_MAGIC_LE, _MAGIC_BE = 0x377F0682, 0x377F0683
_HEADER, _FRAME_HEADER = 32, 24


@dataclass(frozen=True)
class WalReport:
    """What :func:`check_wal` found in ``FILE.db-wal``."""

    path: Path
    size_bytes: int
    header_ok: bool
    frames_valid: int  # frames SQLite reads (up to the first bad one)
    frames_committed: int  # of those, up to the last commit frame
    frames_unreadable: int  # frames of the current generation after the first bad one

    @property
    def damaged(self) -> bool:
        """True when SQLite would skip data that was written to the log."""
        return (not self.header_ok and self.size_bytes > 0) or self.frames_unreadable > 0

    def describe(self) -> str:
        """One line for an error or warning message."""
        if not self.header_ok:
            return (f"its write-ahead log {self.path.name} ({self.size_bytes} bytes) has a "
                    "damaged header, so SQLite ignores all of it")
        return (f"its write-ahead log {self.path.name} is damaged after frame "
                f"{self.frames_valid}: {self.frames_unreadable} later frame(s) cannot be read")


def _checksum(data: bytes, s0: int, s1: int, big_endian: bool) -> tuple[int, int]:
    words = struct.unpack((">" if big_endian else "<") + f"{len(data) // 4}I", data)
    for i in range(0, len(words), 2):
        s0 = (s0 + words[i] + s1) & 0xFFFFFFFF
        s1 = (s1 + words[i + 1] + s0) & 0xFFFFFFFF
    return s0, s1


def check_wal(db_path: str | Path) -> WalReport | None:
    """Walk ``db_path``'s WAL file; None when there is none (or it is empty)."""
    wal = Path(os.fspath(db_path) + "-wal")
    try:
        data = wal.read_bytes()
    except FileNotFoundError:
        return None
    if not data:
        return None
    size = len(data)
    bad_header = WalReport(wal, size, False, 0, 0, 0)
    if size < _HEADER:
        return bad_header
    magic, _version, page_size, _seq, salt1, salt2, c0, c1 = struct.unpack(">8I", data[:_HEADER])
    if magic not in (_MAGIC_LE, _MAGIC_BE) or page_size < 512 or page_size & (page_size - 1):
        return bad_header
    big = magic == _MAGIC_BE
    s0, s1 = _checksum(data[:24], 0, 0, big)
    if (s0, s1) != (c0, c1):
        return bad_header
    frame = _FRAME_HEADER + page_size
    valid = committed = 0
    off = _HEADER
    while off + frame <= size:
        _pgno, commit, fs1, fs2, fc0, fc1 = struct.unpack(">6I", data[off:off + _FRAME_HEADER])
        if (fs1, fs2) != (salt1, salt2):
            break
        t0, t1 = _checksum(data[off:off + 8], s0, s1, big)
        t0, t1 = _checksum(data[off + _FRAME_HEADER:off + frame], t0, t1, big)
        if (t0, t1) != (fc0, fc1):
            break
        s0, s1 = t0, t1
        valid += 1
        if commit:
            committed = valid
        off += frame
    # The frame the walk stopped at, and every later one, that still carries this
    # generation's salts was written by the same log: SQLite will not read it.
    unreadable = 0
    for k in range(off, size - _FRAME_HEADER + 1, frame):
        if struct.unpack(">2I", data[k + 8:k + 16]) == (salt1, salt2):
            unreadable += 1
    return WalReport(wal, size, True, valid, committed, unreadable)
