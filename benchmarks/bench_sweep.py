"""Benchmark: a design sweep of 1,000 designs x 100 pressures (target: under a minute).

Run from the project folder::

    .venv/bin/python benchmarks/bench_sweep.py [--designs 1000] [--pressures 100] [--workers N]

The designs are a Latin-hypercube sample of muscle length, braid angle,
offset and segments (every design has its own muscle, the expensive case:
nothing is shared between designs), on the paper's scheme
(``backbone="paper"``). The figures go to docs/performance.md ("Calibration,
sweeps and the report") with the machine and the date.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import time

from softcath import PAPER_PROTOTYPE
from softcath.bench import machine_info
from softcath.sweep import build_designs, parse_random, run_sweep
from softcath.sweep.bench import RANGES
from softcath.units import MS


def run(designs: int = 1000, pressures: int = 100, workers: int | None = None,
        model: str | None = None) -> dict:
    space = build_designs(PAPER_PROTOTYPE, [], [parse_random(s) for s in RANGES],
                          samples=designs, seed=1)
    workers = workers or os.cpu_count() or 1
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0, c0 = time.perf_counter(), time.process_time()
    res = run_sweep(space, pressures=pressures, workers=workers, model=model,
                    backbone="paper")
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)  # the pool's workers, reaped
    cpu = (time.process_time() - c0) + (after.ru_utime - before.ru_utime) + (
        after.ru_stime - before.ru_stime)
    # One design on one core, in this process, for the per-design cost.
    t1 = time.perf_counter()
    run_sweep(build_designs(PAPER_PROTOTYPE, [], [parse_random(s) for s in RANGES],
                            samples=20, seed=2), pressures=pressures, workers=1, model=model,
              backbone="paper")
    per_design = (time.perf_counter() - t1) / 20
    return {
        "sweep_designs": designs,
        "sweep_pressures": pressures,
        "sweep_workers": workers,
        "sweep_model": res.model,
        "sweep_wall_s": wall,
        "sweep_designs_per_s": designs / wall,
        "sweep_cpu_s": cpu,
        "sweep_wall_on_free_cores_s": cpu / workers,
        "sweep_one_core_ms_per_design": per_design / MS,
        "sweep_not_converged": int((~res.table["converged"]).sum()),
        "sweep_failed": int(sum(1 for e in res.table["error"] if e)),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--designs", type=int, default=1000)
    ap.add_argument("--pressures", type=int, default=100)
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--model", default=None)
    args = ap.parse_args()
    figures = run(args.designs, args.pressures, args.workers, args.model)
    figures["machine"] = machine_info()
    print(json.dumps(figures, indent=2))


if __name__ == "__main__":
    main()
