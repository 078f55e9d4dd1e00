"""Write a sweep to Parquet (pandas + pyarrow) or SQLite (the standard library).

Both hold the same tables, in file units (the unit in every column name):

``designs``
    one row per design: ``design_id``, each varied parameter, the figures of
    :data:`~softcath.sweep.evaluate.FIGURES`, ``converged``, ``error``.
``curves`` (with ``--curves``)
    one row per design and pressure: ``design_id`` and
    :data:`~softcath.sweep.evaluate.CURVE_COLUMNS`.
``meta``
    key/value: the base design (JSON in file units), the model, the pressure
    grid, the runner, the softcath version and the date.

A Parquet sweep is ``FILE.parquet`` (designs, with ``meta`` in the schema's
key/value metadata) and, with curves, ``FILE.curves.parquet``; a SQLite sweep
is one file with the three tables.
"""

from __future__ import annotations

import json
import sqlite3
import time
from pathlib import Path

import numpy as np

from ..design import design_to_dict
from ..errors import InputError, check_writable_path
from ..units import KPA
from .evaluate import CURVE_COLUMNS
from .runner import SweepResult

__all__ = ["write_sweep", "check_sweep_output", "read_sweep", "FORMATS"]

#: File kinds by extension.
FORMATS = {".parquet": "parquet", ".pq": "parquet", ".sqlite": "sqlite", ".sqlite3": "sqlite",
           ".db": "sqlite"}


def check_sweep_output(path: str | Path) -> str:
    """The format of ``path`` (by extension), or InputError if it cannot be written."""
    p = Path(path)
    kind = FORMATS.get(p.suffix.lower())
    if kind is None:
        raise InputError(f"--out {str(p)!r}: unknown format {p.suffix or '(none)'!r}; use "
                         ".parquet or .sqlite")
    check_writable_path(p, "--out")
    if kind == "parquet":
        from ..extras import require

        require("sweep", "pyarrow", what="writing a .parquet sweep")
    return kind


def _meta(res: SweepResult) -> dict[str, str]:
    from .. import __version__

    return {
        "softcath_version": __version__,
        "created": time.strftime("%Y-%m-%dT%H:%M:%S"),
        "model": res.model,
        "backbone": res.backbone,
        "runner": res.runner,
        "workers": str(res.workers),
        "elapsed_s": f"{res.elapsed_s:.6g}",
        "parameters": json.dumps(list(res.space.names)),
        "pressures_kpa": json.dumps([round(float(v) / KPA, 9) for v in res.pressures_pa]),
        "base_design": json.dumps(design_to_dict(res.space.base), default=str),
    }


def _curve_rows(res: SweepResult) -> dict[str, np.ndarray]:
    c = res.curves
    n, m = c["pressure_kpa"].shape
    out = {"design_id": np.repeat(np.arange(n), m)}
    for k in CURVE_COLUMNS:
        out[k] = c[k].reshape(-1)
    return out


def write_sweep(res: SweepResult, path: str | Path) -> list[Path]:
    """Write ``res`` to ``path`` (.parquet or .sqlite); returns the files written."""
    kind = check_sweep_output(path)
    p = Path(path)
    try:
        if kind == "parquet":
            return _write_parquet(res, p)
        return [_write_sqlite(res, p)]
    except OSError as exc:
        raise InputError(f"cannot write {str(p)!r}: {exc.strerror or exc}") from None


def _write_parquet(res: SweepResult, p: Path) -> list[Path]:
    import pyarrow as pa
    import pyarrow.parquet as pq

    table = pa.table({k: (list(v) if k == "error" else np.asarray(v))
                      for k, v in res.table.items()})
    table = table.replace_schema_metadata({k.encode(): v.encode()
                                           for k, v in _meta(res).items()})
    pq.write_table(table, p)
    out = [p]
    if res.curves is not None:
        cp = p.with_name(p.stem + ".curves" + p.suffix)
        pq.write_table(pa.table(_curve_rows(res)), cp)
        out.append(cp)
    return out


def _write_sqlite(res: SweepResult, p: Path) -> Path:
    if p.exists():
        p.unlink()
    con = sqlite3.connect(p)
    try:
        cols = list(res.table)

        def sql_type(k):
            if k == "error":
                return "TEXT"
            if k in ("design_id", "converged"):
                return "INTEGER"
            return "REAL"

        con.execute("CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL)")
        con.executemany("INSERT INTO meta VALUES (?, ?)", list(_meta(res).items()))
        con.execute("CREATE TABLE designs (" + ", ".join(f'"{k}" {sql_type(k)}' for k in cols)
                    + ", PRIMARY KEY (design_id))")
        n = len(res.table["design_id"])

        def cell(k, i):
            v = res.table[k][i]
            if k == "error":
                return v
            if k in ("design_id", "converged"):
                return int(v)
            v = float(v)
            return None if np.isnan(v) else v

        con.executemany(f"INSERT INTO designs VALUES ({', '.join('?' * len(cols))})",
                        ([cell(k, i) for k in cols] for i in range(n)))
        if res.curves is not None:
            rows = _curve_rows(res)
            ccols = list(rows)
            con.execute("CREATE TABLE curves (" + ", ".join(
                f'"{k}" {"INTEGER" if k == "design_id" else "REAL"}' for k in ccols) + ")")
            con.executemany(f"INSERT INTO curves VALUES ({', '.join('?' * len(ccols))})",
                            zip(*[rows[k].tolist() for k in ccols], strict=True))
        con.commit()
    finally:
        con.close()
    return p


def read_sweep(path: str | Path) -> tuple[dict[str, np.ndarray], dict[str, str]]:
    """The ``designs`` table (column -> array) and ``meta`` of a written sweep."""
    p = Path(path)
    kind = FORMATS.get(p.suffix.lower())
    if kind is None or not p.is_file():
        raise InputError(f"{str(p)!r} is not a sweep file (.parquet or .sqlite)")
    if kind == "parquet":
        import pyarrow.parquet as pq

        t = pq.read_table(p)
        meta = {k.decode(): v.decode() for k, v in (t.schema.metadata or {}).items()
                if not k.startswith(b"pandas")}
        return {c: (t.column(c).to_pylist() if c == "error" else t.column(c).to_numpy())
                for c in t.column_names}, meta
    con = sqlite3.connect(p)
    try:
        cur = con.execute("SELECT * FROM designs ORDER BY design_id")
        names = [d[0] for d in cur.description]
        rows = cur.fetchall()
        meta = dict(con.execute("SELECT key, value FROM meta").fetchall())
    finally:
        con.close()
    out = {}
    for j, c in enumerate(names):
        col = [r[j] for r in rows]
        out[c] = col if c == "error" else np.array([np.nan if v is None else v for v in col],
                                                   dtype=float)
    return out, meta
