"""Run a sweep: locally on the machine's cores, or on a Dask cluster.

The designs are cut into chunks, and each chunk is one call of
:func:`~softcath.sweep.evaluate.evaluate_chunk` (vectorised over the
pressures inside). Locally the chunks go to a process pool
(:class:`concurrent.futures.ProcessPoolExecutor`, ``spawn`` start so that it
is safe in a threaded host); with a scheduler address they go to that
cluster through :mod:`dask.distributed`, which is imported only then (it is
the ``sweep`` extra). Both paths run the same function on the same chunks
and put the results back in the designs' order, so they return the same
numbers.
"""

from __future__ import annotations

import math
import os
import sys
import time
from dataclasses import dataclass, field
from typing import TextIO

import numpy as np

from ..errors import BackendError, InputError, check_choice
from ..units import KPA
from .evaluate import CURVE_COLUMNS, FIGURES, evaluate_chunk
from .space import DesignSpace

__all__ = ["SweepResult", "ProgressBar", "run_sweep", "pressure_grid", "MAX_PRESSURES"]

#: The most pressure levels per design.
MAX_PRESSURES = 10_000


class ProgressBar:
    """A one-line progress bar on ``stream`` (stderr): designs done, elapsed time, ETA.

    On a terminal it redraws in place; otherwise it prints a line every 10 %.
    """

    def __init__(self, total: int, stream: TextIO | None = None, label: str = "sweep") -> None:
        self.total = max(1, int(total))
        self.stream = stream if stream is not None else sys.stderr
        self.label = label
        self.done = 0
        self.t0 = time.perf_counter()
        self._tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self._last_decile = -1

    def update(self, n: int) -> None:
        self.done = min(self.total, self.done + int(n))
        frac = self.done / self.total
        elapsed = time.perf_counter() - self.t0
        eta = elapsed / frac - elapsed if frac > 0 else math.nan
        width = 30
        bar = "#" * int(round(frac * width)) + "-" * (width - int(round(frac * width)))
        line = (f"{self.label} [{bar}] {self.done}/{self.total} designs  {elapsed:6.1f} s"
                + (f"  ETA {eta:5.1f} s" if self.done < self.total else ""))
        if self._tty:
            self.stream.write("\r" + line + ("\n" if self.done >= self.total else ""))
            self.stream.flush()
        else:
            decile = int(frac * 10)
            if decile != self._last_decile or self.done >= self.total:
                self._last_decile = decile
                self.stream.write(line + "\n")
                self.stream.flush()


@dataclass(frozen=True)
class SweepResult:
    """The figures of every design of a sweep.

    Attributes:
        space: the designs and their parameter values.
        pressures_pa: (N,) the pressure grid of every design.
        table: column -> (n_designs,) array: ``design_id``, each varied
            parameter (display unit), each figure of
            :data:`~softcath.sweep.evaluate.FIGURES`, ``converged``; plus
            ``error`` (a list of strings, empty where fine).
        curves: with ``curves=True``, column -> (n_designs, N) arrays
            (:data:`~softcath.sweep.evaluate.CURVE_COLUMNS`), else None.
        model: the MPAM model's name.
        backbone: the backbone model's name (``"paper"``, ``"rod"``).
        runner: ``"local"`` or ``"dask <address>"``.
        workers: processes (local) or Dask workers used.
        elapsed_s: wall time of the evaluation.
    """

    space: DesignSpace
    pressures_pa: np.ndarray
    table: dict
    curves: dict | None
    model: str
    runner: str
    workers: int
    elapsed_s: float
    chunks: int = 0
    meta: dict = field(default_factory=dict)
    backbone: str = "paper"

    def __len__(self) -> int:
        return len(self.space.designs)

    def best(self) -> dict[str, dict[str, float]]:
        """The design with the largest workspace, deflection and tip force (its row)."""
        out = {}
        for k in ("workspace_area_mm2", "max_deflection_mm", "tip_force_n"):
            v = self.table[k]
            if np.all(np.isnan(v)):
                continue
            i = int(np.nanargmax(v))
            out[k] = {n: float(self.table[n][i]) for n in (*self.space.names, k)}
            out[k]["design_id"] = i
        return out

    def ranges(self) -> dict[str, tuple[float, float]]:
        """(min, max) of each figure over the designs (NaN-free designs)."""
        out = {}
        for k in FIGURES:
            v = self.table[k]
            if np.all(np.isnan(v)):
                out[k] = (math.nan, math.nan)
            else:
                out[k] = (float(np.nanmin(v)), float(np.nanmax(v)))
        return out

    def to_frame(self):
        """The table as a :class:`pandas.DataFrame` (needs the ``sweep`` extra)."""
        import pandas as pd

        return pd.DataFrame(self.table)


def pressure_grid(design, count: int) -> np.ndarray:
    """``count`` pressures evenly from 0 to the design's max pressure (Pa)."""
    if isinstance(count, bool) or not isinstance(count, (int, np.integer)) or \
            not 2 <= count <= MAX_PRESSURES:
        raise InputError(f"pressures = {count!r} is out of range; allowed whole numbers "
                         f"[2, {MAX_PRESSURES}]")
    return np.linspace(0.0, design.max_pressure, int(count))


def _chunks(n: int, workers: int, chunk_size: int | None) -> list[tuple[int, int]]:
    if chunk_size is None:
        # Several chunks per worker for balance and a live progress bar, but
        # not so many that the per-task overhead shows (a design is ~30 ms).
        chunk_size = max(1, min(64, math.ceil(n / (8 * max(1, workers)))))
    return [(s, min(n, s + chunk_size)) for s in range(0, n, chunk_size)]


def _common_pressures(space: DesignSpace, pressures: int | np.ndarray) -> np.ndarray:
    if isinstance(pressures, (int, np.integer)) and not isinstance(pressures, bool):
        lowest = min(d.max_pressure for d in space.designs)
        grid = np.linspace(0.0, lowest, int(pressure_grid(space.base, int(pressures)).size))
    else:
        grid = np.asarray(pressures, dtype=float).reshape(-1)
        if grid.size < 2:
            raise InputError("a sweep needs at least 2 pressures")
    for d in space.designs:
        if not np.all(np.isfinite(grid)) or np.any(grid < 0) or np.any(grid > d.max_pressure):
            raise InputError(f"sweep pressures must lie in [0, {d.max_pressure / KPA:.6g}] kPa "
                             "(the design's max_pressure)")
    return grid


def _backbone_name(backbone: str | None, model) -> str:
    from ..kinematics.models import DEFAULT_BACKBONE, backbone_model_names

    backbone = DEFAULT_BACKBONE if backbone is None else backbone
    check_choice("model", backbone, backbone_model_names())
    if backbone != "paper" and not isinstance(model, str):
        raise InputError(f"the {backbone} model takes its MPAM law by name (--mpam-model), "
                         f"not an object ({type(model).__name__})")
    return backbone


def _model_name(model, design=None) -> tuple[object, str]:
    from ..kinematics.equilibrium import default_model_name

    if model is None:
        model = default_model_name(design)
    if isinstance(model, str):
        from ..mpam import MODELS

        check_choice("MPAM model", model, MODELS)
        return model, model
    return model, getattr(model, "name", type(model).__name__)


def run_sweep(space: DesignSpace, *, pressures: int | np.ndarray = 100, model=None,
              workers: int | None = None, scheduler: str | None = None,
              progress: ProgressBar | None = None, curves: bool = False,
              chunk_size: int | None = None, connect_timeout_s: float = 10.0,
              backbone: str | None = None) -> SweepResult:
    """Evaluate every design of ``space`` at ``pressures`` (a count from 0 to max, or Pa).

    ``model``: the MPAM model (a name, or for the paper's scheme a model
    object; default the design's law). ``backbone``: the backbone model
    (``"paper"``: the section 4 scheme; ``"rod"``: the Cosserat rod;
    :mod:`softcath.sweep.evaluate` says what each computes; default
    :data:`softcath.kinematics.models.DEFAULT_BACKBONE`, as on the command line).

    ``workers``: local processes (default: the machine's cores; 1 runs in this
    process). ``scheduler``: a Dask scheduler address (``tcp://host:port``) or
    a :class:`dask.distributed.Client`; the sweep then runs on that cluster
    (``connect_timeout_s`` to reach it). ``chunk_size``: designs per task
    (default: about eight tasks per worker, at most 64 designs each).
    """
    grid = _common_pressures(space, pressures)
    model, name = _model_name(model, space.designs[0] if len(space.designs) else None)
    backbone = _backbone_name(backbone, model)
    n = len(space.designs)
    t0 = time.perf_counter()
    if scheduler is not None:
        parts, nworkers, runner = _run_dask(space, grid, (model, backbone), curves, scheduler,
                                            progress, chunk_size, connect_timeout_s)
    else:
        if workers is None:
            workers = os.cpu_count() or 1
        if isinstance(workers, bool) or not isinstance(workers, (int, np.integer)) or \
                workers < 1:
            raise InputError(f"workers = {workers!r} must be a whole number >= 1")
        parts, nworkers = _run_local(space, grid, (model, backbone), curves, int(workers),
                                     progress, chunk_size)
        runner = "local"
    elapsed = time.perf_counter() - t0
    table: dict = {"design_id": np.arange(n)}
    for j, pname in enumerate(space.names):
        table[pname] = space.values[:, j].copy()
    for k in FIGURES:
        table[k] = np.concatenate([p[k] for p in parts]) if parts else np.zeros(0)
    table["converged"] = np.concatenate([p["converged"] for p in parts]) if parts else \
        np.zeros(0, bool)
    table["error"] = [e for p in parts for e in p["error"]]
    curve_table = None
    if curves:
        curve_table = {c: np.concatenate([p["curve"][c] for p in parts]) for c in CURVE_COLUMNS}
    return SweepResult(space, grid, table, curve_table, name, runner, nworkers, elapsed,
                       chunks=len(parts), backbone=backbone)


def _run_local(space, grid, models, curves, workers, progress, chunk_size):
    model, backbone = models
    bounds = _chunks(len(space.designs), workers, chunk_size)
    if workers == 1 or len(bounds) <= 1:
        parts = []
        for a, b in bounds:
            parts.append(evaluate_chunk(space.designs[a:b], grid, model, curves, backbone))
            if progress:
                progress.update(b - a)
        return parts, 1
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed

    ctx = multiprocessing.get_context("spawn")
    parts: list = [None] * len(bounds)
    with ProcessPoolExecutor(max_workers=min(workers, len(bounds)), mp_context=ctx) as pool:
        futures = {pool.submit(evaluate_chunk, space.designs[a:b], grid, model, curves,
                               backbone): i
                   for i, (a, b) in enumerate(bounds)}
        for fut in as_completed(futures):
            i = futures[fut]
            parts[i] = fut.result()
            if progress:
                a, b = bounds[i]
                progress.update(b - a)
    return parts, min(workers, len(bounds))


def _run_dask(space, grid, models, curves, scheduler, progress, chunk_size, timeout_s):
    model, backbone = models
    try:
        from dask.distributed import Client, as_completed
    except ImportError as exc:  # the extra is missing
        raise ModuleNotFoundError(exc.msg, name="dask") from None
    own = not isinstance(scheduler, Client)
    if own:
        address = str(scheduler)
        if not address.startswith(("tcp://", "tls://", "inproc://", "ucx://")):
            raise InputError(f"--scheduler {address!r}: expected an address like "
                             "tcp://HOST:PORT")
        try:
            client = Client(address, timeout=f"{float(timeout_s)}s")
        except (OSError, TimeoutError) as exc:
            raise BackendError(f"cannot reach the Dask scheduler at {address}: {exc}") from None
    else:
        client = scheduler
        address = client.scheduler.address
    try:
        nworkers = max(1, len(client.scheduler_info().get("workers", {})))
        bounds = _chunks(len(space.designs), nworkers, chunk_size)
        grid_f = client.scatter(grid, broadcast=True)
        futures = [client.submit(evaluate_chunk, list(space.designs[a:b]), grid_f, model, curves,
                                 backbone, pure=False) for a, b in bounds]
        index = {f.key: i for i, f in enumerate(futures)}
        parts: list = [None] * len(bounds)
        for fut in as_completed(futures):
            i = index[fut.key]
            parts[i] = fut.result()
            if progress:
                a, b = bounds[i]
                progress.update(b - a)
    finally:
        if own:
            client.close()
    return parts, nworkers, f"dask {address}"
