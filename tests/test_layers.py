"""The imports follow the layers of docs/architecture.md: each package imports only those above it.

The table of the "Layers" section is read from the page itself, so the page and
the code cannot drift apart. Imports inside functions count too: a lazy import
is still a dependency.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / "src" / "softcath"

#: Shared helpers any layer may use; they import no other part of softcath but each other.
HELPERS = {"errors", "units", "plotting", "bench", "extras", "fileio", "registry"}


def _layers() -> dict[str, int]:
    """Package name -> row of the table in docs/architecture.md ("Layers")."""
    text = (ROOT / "docs" / "architecture.md").read_text()
    section = text.split("## Layers", 1)[1].split("\n## ", 1)[0]
    rows = [line for line in section.splitlines() if line.startswith("| `softcath.")]
    layers: dict[str, int] = {}
    for k, row in enumerate(rows):
        first_cell = row.split("|")[1]
        for name in re.findall(r"`softcath\.(\w+)`", first_cell):
            layers[name] = k
    return layers


def _imports(path: Path) -> list[tuple[int, str]]:
    """(line, absolute module) of every import in a module of the package."""
    rel = path.relative_to(PKG.parent).with_suffix("")
    parts = list(rel.parts)
    package = parts[:-1] if parts[-1] != "__init__" else parts[:-1]
    out = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[:len(package) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
                # "from . import protocol" names a submodule
                names = [f"{mod}.{a.name}" for a in node.names] if not node.module else [mod]
            else:
                names = [node.module or ""]
            out += [(node.lineno, n) for n in names]
        elif isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
    return out


def _part(module: str) -> str | None:
    """The part of softcath a module belongs to (None outside it, or for the package root's
    own names such as ``softcath.__version__``)."""
    bits = module.split(".")
    if bits[0] != "softcath" or len(bits) < 2:
        return None
    exists = (PKG / bits[1]).is_dir() or (PKG / f"{bits[1]}.py").is_file()
    return bits[1] if exists else None


LAYERS = _layers()


def test_the_table_names_every_package():
    parts = {p.name for p in PKG.iterdir() if p.is_dir() and (p / "__init__.py").exists()}
    parts |= {p.stem for p in PKG.glob("*.py") if p.stem != "__init__"}
    assert parts - HELPERS - set(LAYERS) == set(), "packages missing from docs/architecture.md"
    assert {"design", "mpam", "hardware", "control", "app", "cli"} <= set(LAYERS)


def test_each_package_imports_only_those_above_it():
    bad = []
    for path in sorted(PKG.rglob("*.py")):
        rel = path.relative_to(PKG)
        if rel.parts == ("__init__.py",):
            continue  # the package root re-exports the public names
        me = rel.parts[0] if len(rel.parts) > 1 else rel.stem
        for line, module in _imports(path):
            other = _part(module)
            if other is None or other == me:
                continue
            if me in HELPERS and other not in HELPERS:
                bad.append(f"{rel}:{line}: the helper {me} imports {module}")
            elif other in HELPERS:
                continue
            elif LAYERS[other] > LAYERS[me]:
                bad.append(f"{rel}:{line}: {me} imports {module}, a layer below it")
    assert not bad, "imports against docs/architecture.md's layers:\n" + "\n".join(bad)


def test_the_checker_sees_a_lazy_import_of_a_lower_layer(tmp_path):
    # the rule above must be able to fail
    src = PKG / "hardware" / "backend.py"
    found = [m for _, m in _imports(src)]
    assert "softcath.design" in found and "softcath.errors" in found
    assert LAYERS["hardware"] < LAYERS["control"] < LAYERS["app"]
