"""The repository stands on its own: no project file points at a file outside it.

A clone is all a user has. Code, presets, docs and tests may cite the paper by
its journal reference and point at files of the repository, never at notes or
paths of the machine the project was developed on.
"""
from __future__ import annotations

import os
import re
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SELF = Path(__file__).resolve()

#: Directories that are built or installed, not part of the project's sources.
_SKIP_DIRS = {".git", ".venv", "build", "dist", "out", "node_modules", "__pycache__",
              ".pytest_cache", ".ruff_cache", ".hypothesis"}

#: Path fragments that only exist outside a clone (absolute workspace paths, the
#: paper's text file of the development workspace). Built from parts so that this
#: file does not match itself.
_FOREIGN = [re.compile(p) for p in (
    "/" + "work/", "shared/" + "seed", "seed/" + "000_", "/" + "home/[a-z]",
)]

#: A Markdown file named in a project file (``docs/x.md``, ``README.md``, ``x.md``).
_MD_REF = re.compile(r"(?<![\w/.-])([\w./-]*[\w-]+\.md)\b")


def _project_files() -> list[Path]:
    try:
        out = subprocess.run(["git", "ls-files", "--cached", "--others", "--exclude-standard"],
                             cwd=ROOT, capture_output=True, text=True, check=True).stdout
        files = [ROOT / line for line in out.splitlines() if line]
    except (OSError, subprocess.CalledProcessError):  # a source tree without git
        files = []
        for dirpath, dirnames, filenames in os.walk(ROOT):
            dirnames[:] = [d for d in dirnames
                           if d not in _SKIP_DIRS and not d.endswith(".egg-info")]
            files += [Path(dirpath) / f for f in filenames]
    return [f for f in files if f.is_file() and f.resolve() != SELF
            and not set(f.relative_to(ROOT).parts) & _SKIP_DIRS]


def _text(path: Path) -> str | None:
    data = path.read_bytes()
    if b"\0" in data[:4096]:
        return None
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        return None


FILES = _project_files()
TEXTS = {f: t for f in FILES if (t := _text(f)) is not None}
MD_FILES = [f for f in FILES if f.suffix == ".md"]


def _resolves(ref: str, where: Path) -> bool:
    """A Markdown reference is a repository file: from the root, beside the file, or in docs/."""
    candidates = [ROOT / ref, where.parent / ref, ROOT / "docs" / ref]
    if any(c.is_file() for c in candidates):
        return True
    # a bare name written inside a sentence ("see kinematics.md")
    return "/" not in ref and any(f.name == ref for f in MD_FILES)


def test_the_project_has_files_to_check():
    # the check below must not pass vacuously
    assert len(TEXTS) > 100
    assert ROOT / "README.md" in TEXTS and ROOT / "docs" / "architecture.md" in TEXTS


def test_no_project_file_names_a_path_outside_the_repository():
    bad = [f"{f.relative_to(ROOT)}:{n}: {line.strip()}"
           for f, text in TEXTS.items()
           for n, line in enumerate(text.splitlines(), 1)
           if any(p.search(line) for p in _FOREIGN)]
    assert not bad, "paths outside the repository:\n" + "\n".join(bad)


def test_every_markdown_file_named_is_in_the_repository():
    bad = [f"{f.relative_to(ROOT)}:{n}: {m.group(1)}"
           for f, text in TEXTS.items()
           for n, line in enumerate(text.splitlines(), 1)
           for m in _MD_REF.finditer(line)
           if not _resolves(m.group(1), f)]
    assert not bad, "Markdown files named but not in the repository:\n" + "\n".join(bad)


@pytest.mark.parametrize("needle", ["DESIGN", "TOOLCHAIN", "STYLE"])
def test_the_checker_catches_a_foreign_note(needle, tmp_path):
    # the reference check fails for a note that is not in the repository
    where = tmp_path / "x.py"
    refs = [m.group(1) for m in _MD_REF.finditer(f"see {needle}.md, section 2")]
    assert refs == [f"{needle}.md"] and not _resolves(refs[0], where)
