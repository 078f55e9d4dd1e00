"""``softcath bench``: the speed figures of every part, measured in one run.

Each part contributes a function in :data:`BENCHMARKS` that returns a dict of
figures whose keys name their unit (``mpam_scalar_us``, ``fk_batch_poses_per_s``).
Methods are compared as ratios within one run, since this kind of machine is
shared; docs/performance.md records the figures with the machine and date.
"""

from __future__ import annotations

import importlib
import platform
import sys
import time
from collections.abc import Callable
from typing import Any

from .units import US

__all__ = ["BENCHMARKS", "run_benchmarks", "timeit_us", "machine_info"]

#: "group": "module:function" returning a dict of measured figures.
BENCHMARKS: dict[str, str] = {
    "mpam": "softcath.mpam.bench:run",
    "fk": "softcath.kinematics.bench:run",
    "fk_rod": "softcath.kinematics.rod_bench:run",
    "ik": "softcath.inverse.bench:run",
    "loop": "softcath.control.bench:run",
    "sweep": "softcath.sweep.bench:run",
    "hil": "softcath.hardware.bench:run",
    "vision": "softcath.vision.bench:run",
    "app": "softcath.app.bench:run",
    "servo": "softcath.sim.bench:run",
}


def timeit_us(fn: Callable[[], Any], *, min_time: float = 0.2, repeat: int = 5) -> float:
    """Median time of one call of ``fn`` in microseconds (calls batched to ``min_time``)."""
    fn()  # warm up (caches, lazy imports)
    n = 1
    while True:
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        dt = time.perf_counter() - t0
        if dt >= min_time / repeat or n >= 1 << 20:
            break
        n *= 2
    samples = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        samples.append((time.perf_counter() - t0) / n)
    samples.sort()
    return samples[len(samples) // 2] / US


def machine_info() -> dict[str, Any]:
    import os

    return {
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
        "date": time.strftime("%Y-%m-%d"),
    }


#: Seconds each group took on the shared 2-core development machine under load
#: (2026-12-16, one process per group; servo on a quiet machine): the first estimate
#: before a run has been timed here. Afterwards the last run's times
#: (:func:`group_estimates`) are used.
TYPICAL_S: dict[str, float] = {"mpam": 7, "fk": 137, "fk_rod": 90, "ik": 19, "loop": 110,
                               "sweep": 38, "hil": 36, "vision": 208, "app": 110,
                               "servo": 150}

_TIMES_FILE = "bench-times.json"


def _times_path():
    from .fileio import cache_dir

    return cache_dir() / _TIMES_FILE


def group_estimates() -> dict[str, float]:
    """Seconds each group is expected to take: the last run here, else :data:`TYPICAL_S`."""
    import json

    est = dict(TYPICAL_S)
    try:
        last = json.loads(_times_path().read_text())
        est.update({g: float(t) for g, t in last.items() if g in BENCHMARKS})
    except (OSError, ValueError, TypeError, AttributeError):
        pass
    return est


def _remember(times: dict[str, float]) -> None:
    import json

    try:
        path = _times_path()
        old = json.loads(path.read_text()) if path.exists() else {}
        path.write_text(json.dumps({**old, **times}))
    except (OSError, ValueError, TypeError):
        pass  # an estimate is a convenience; never fail a benchmark over it


def run_benchmarks(groups: list[str] | None = None,
                   progress: Callable[[str, int, int], None] | None = None,
                   done: Callable[[str, float], None] | None = None) -> dict[str, Any]:
    """Run the chosen groups (all by default) and merge their figures into one dict.

    ``progress(group, k, n)`` is called before group k of n, ``done(group, s)``
    after it with its wall time; the times are kept for the next estimate.
    """
    chosen = [g for g in BENCHMARKS if not groups or g in groups]
    figures: dict[str, Any] = {}
    times: dict[str, float] = {}
    for k, group in enumerate(chosen, 1):
        module_name, func_name = BENCHMARKS[group].split(":")
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as exc:
            if exc.name and module_name.startswith(exc.name):
                continue  # that part is not there yet
            raise
        if progress:
            progress(group, k, len(chosen))
        t0 = time.perf_counter()
        figures.update(getattr(module, func_name)())
        times[group] = time.perf_counter() - t0
        if done:
            done(group, times[group])
    _remember(times)
    return figures
