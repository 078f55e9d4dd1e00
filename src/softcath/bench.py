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

__all__ = ["BENCHMARKS", "run_benchmarks", "timeit_us", "machine_info"]

#: "group": "module:function" returning a dict of measured figures.
BENCHMARKS: dict[str, str] = {
    "mpam": "softcath.mpam.bench:run",
    "fk": "softcath.kinematics.bench:run",
    "ik": "softcath.inverse.bench:run",
    "loop": "softcath.control.bench:run",
    "sweep": "softcath.sweep.bench:run",
    "hil": "softcath.hardware.bench:run",
    "vision": "softcath.vision.bench:run",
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
    return samples[len(samples) // 2] * 1e6


def machine_info() -> dict[str, Any]:
    import os

    return {
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
        "date": time.strftime("%Y-%m-%d"),
    }


def run_benchmarks(groups: list[str] | None = None, progress: Callable[[str], None] | None = None
                   ) -> dict[str, Any]:
    """Run the chosen groups (all by default) and merge their figures into one dict."""
    figures: dict[str, Any] = {}
    for group, target in BENCHMARKS.items():
        if groups and group not in groups:
            continue
        module_name, func_name = target.split(":")
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as exc:
            if exc.name and module_name.startswith(exc.name):
                continue  # that part is not there yet
            raise
        if progress:
            progress(group)
        figures.update(getattr(module, func_name)())
    return figures
