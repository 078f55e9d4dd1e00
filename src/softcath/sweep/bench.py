"""Speed of a design sweep (``softcath bench``, group ``sweep``; docs/performance.md).

Figures, measured in one run, in this process on one core:

* ``sweep_ms_per_design``: one design x 100 pressures on the paper's scheme
  (``backbone="paper"``; the equilibrium curve,
  the hexagon and the blocked force), averaged over a Latin hypercube of
  :data:`RANGES` in which every design has its own muscle (nothing shared);
* ``sweep_cpu_ms_per_design``: the CPU time of the same (steadier than the
  wall time on a shared machine);
* ``sweep_projected_1000_s``: 1,000 such designs on all the machine's cores,
  projected from the CPU time (``benchmarks/bench_sweep.py`` measures it);
* ``calibrate_fit_ms``: one three-parameter fit of the Tondu model to 32
  bench rows (``tests/test_calibrate.py``'s case).
"""

from __future__ import annotations

import os
import time

import numpy as np

from ..units import KPA, MS

__all__ = ["run", "RANGES"]

#: The sweep size the per-design time is projected to (``sweep_projected_1000_s``).
PROJECTED_DESIGNS = 1000

#: The design ranges of the sweep benchmark (muscle length, braid angle, offset, segments).
RANGES = ("muscle_length_mm=35:60", "braid_angle_deg=25:45", "muscle_offset_mm=3:6",
          "segments=10:20")


def run(designs: int = 30, pressures: int = 100, model: str | None = None) -> dict:
    from ..calibrate import MuscleTable, calibrate
    from ..calibrate.params import get_parameter, with_display_values
    from ..design import PAPER_PROTOTYPE
    from ..mpam import get_model
    from .runner import run_sweep
    from .space import build_designs, parse_random

    def space(n, seed):
        return build_designs(PAPER_PROTOTYPE, [], [parse_random(s) for s in RANGES],
                             samples=n, seed=seed)

    # The paper's scheme: the backbone these figures have been measured on.
    run_sweep(space(2, 0), pressures=pressures, workers=1, model=model,
              backbone="paper")  # warm up the model
    t0, c0 = time.perf_counter(), time.process_time()
    res = run_sweep(space(designs, 2), pressures=pressures, workers=1, model=model,
                    backbone="paper")
    per = (time.perf_counter() - t0) / designs
    cpu = (time.process_time() - c0) / designs
    cores = os.cpu_count() or 1

    truth = with_display_values(PAPER_PROTOTYPE, [get_parameter(n) for n in
                                                  ("theta0", "gap", "phi")], [33.0, 0.12, 4.0])
    p, f = np.meshgrid(np.linspace(150 * KPA, 800 * KPA, 8), np.linspace(0.0, 1.5, 4))
    p, f = p.ravel(), f.ravel()
    c = np.asarray(get_model("tondu").contraction(truth.muscle, p, f))
    c = c + np.random.default_rng(0).normal(0.0, 2e-5, c.size)
    table = MuscleTable("bench", p, f, c, np.full(p.size, np.nan))
    t1 = time.perf_counter()
    calibrate(PAPER_PROTOTYPE, [table], "theta0,gap,phi", model="tondu")
    fit = time.perf_counter() - t1
    return {
        "sweep_ms_per_design": per / MS,
        "sweep_cpu_ms_per_design": cpu / MS,
        "sweep_projected_1000_s": cpu * PROJECTED_DESIGNS / cores,
        "sweep_model": res.model,
        "calibrate_fit_ms": fit / MS,
    }
