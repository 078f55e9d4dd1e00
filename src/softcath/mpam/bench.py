"""Speed of the MPAM models (``softcath bench``, group ``mpam``; docs/performance.md).

Figures, measured in one run with :func:`softcath.bench.timeit_us`:

* ``mpam_batch_us_per_point``: the improved model over a 1,000-point pressure
  curve (0-827 kPa, no load) in one call, per point (target <= 20 us);
* ``mpam_batch_loaded_us_per_point``: the same under a 1 N load (the
  friction-held path solves the free state first);
* ``mpam_scalar_us``: one scalar call of the improved model (target <= 1 ms);
* ``mpam_fast_scalar_us`` / ``mpam_fast_batch_ns_per_point``: the table of
  :func:`softcath.mpam.fast_contraction` (a float pair; 100,000 random points);
* ``mpam_fast_build_s`` and ``mpam_fast_max_error_um``: building that table
  and its largest error against the direct solve at its check points.
"""

from __future__ import annotations

import time

import numpy as np

from ..units import KPA, NS, UM, US

__all__ = ["run"]


def run() -> dict[str, float]:
    from ..bench import timeit_us
    from ..design import PAPER_PROTOTYPE
    from . import fast_contraction, get_model

    muscle = PAPER_PROTOTYPE.muscle
    model = get_model("improved")
    p = np.linspace(0.0, 827 * KPA, 1000)
    batch = timeit_us(lambda: model.contraction(muscle, p))
    loaded = timeit_us(lambda: model.contraction(muscle, p, 1.0))
    scalar = timeit_us(lambda: model.contraction(muscle, 689.4 * KPA))
    fast_contraction.cache_clear()
    t0 = time.perf_counter()
    fc = fast_contraction(muscle)
    build = time.perf_counter() - t0
    rng = np.random.default_rng(1)
    pr = rng.uniform(0.0, 827 * KPA, 100_000)
    fr = rng.uniform(0.0, 2.5, 100_000)
    fast_scalar = timeit_us(lambda: fc(689.4 * KPA, 1.69))
    fast_batch = timeit_us(lambda: fc(pr, fr), repeat=3)
    return {
        "mpam_batch_us_per_point": batch / p.size,
        "mpam_batch_loaded_us_per_point": loaded / p.size,
        "mpam_scalar_us": scalar,
        "mpam_fast_scalar_us": fast_scalar,
        "mpam_fast_batch_ns_per_point": fast_batch * US / NS / pr.size,
        "mpam_fast_build_s": build,
        "mpam_fast_max_error_um": fc.max_error / UM,
    }
