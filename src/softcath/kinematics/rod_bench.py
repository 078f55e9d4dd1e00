"""Speed and accuracy figures of the rod model for ``softcath bench`` (group ``fk_rod``).

* ``fk_rod_reference_ms`` — :func:`~.rod.solve_rod`, the discretised rod
  (40 elements), one pressure triple with R at 689.4 kPa (medians of three
  rounds); ``fk_rod_wrench_ms`` the same with a 0.05 N lateral tip force (four
  load steps); ``fk_rod_uniform_ms`` the exact uniform-strain solve of the
  same triple;
* ``fk_rod_reference_fresh_ms``, ``fk_rod_physical_reference_fresh_ms`` and
  ``fk_rod_physical_reference_fresh_p90_ms`` — the same solve on 30 different
  random triples of the pressure cube, one call each (a quarter with one
  muscle on): what teleoperation asks, where no two calls share a pressure
  and nothing the law solved for one triple helps the next; median and 90th
  percentile;
* ``fk_rod_table_build_s`` — building the fast table (grid solves and its
  own error check); ``fk_rod_table_points`` its points per axis;
* ``fk_rod_fast_us`` — one tip from the table in plain floats;
  ``fk_rod_fast_pose_us`` the whole :class:`PoseResult` (polylines, tensions);
* ``fk_rod_batch_poses_per_s`` — tips for 100,000 random triples;
* ``fk_rod_fast_max_error_mm`` — the largest tip distance between table and
  exact solve at 2,000 random triples of the pressure cube (a quarter with
  one muscle off, a quarter with two off).

The MPAM law is the ideal braid (closed form, energy-consistent): the table's
evaluation costs the same for any law, while its build time and accuracy
depend on the law; ``law=`` names another. The physical preset's own law
(``design.muscle.law``, braid-energy for ``paper_prototype``: solved point by
point, with corners in pressure) is measured beside it with the keys
``fk_rod_physical_reference_ms``, ``fk_rod_physical_table_build_s`` (a build
from nothing, not the disk cache), ``fk_rod_physical_table_points`` and
``fk_rod_physical_fast_max_error_mm`` (the same 2,000 triples).
"""

from __future__ import annotations

import time

import numpy as np

from ..bench import timeit_us
from ..design import PAPER_PROTOTYPE, EndEffectorDesign
from ..units import KPA, MM, MS, US

__all__ = ["run"]


def _fresh_ms(design: EndEffectorDesign, count: int = 30, seed: int = 11) -> np.ndarray:
    """Milliseconds of one reference solve on each of ``count`` different random triples."""
    from .rod import solve_rod

    rng = np.random.default_rng(seed)
    triples = rng.uniform(0.0, design.max_pressure, (count, 3))
    triples[::4, 1:] = 0.0
    solve_rod(design, triples[0] * 0.5)   # warm up (the law's geometry, lazy imports)
    out = np.empty(count)
    for i, triple in enumerate(triples):
        t0 = time.perf_counter()
        solve_rod(design, triple)
        out[i] = (time.perf_counter() - t0) / MS
    return out


def run(design: EndEffectorDesign = PAPER_PROTOTYPE, *, law: str = "ideal",
        check: int = 2000) -> dict:
    """Measure the figures listed in the module docstring."""
    from .rod import arc_pose, solve_rod, solve_uniform
    from .rod_fast import RodTable

    physical = design
    design = design.replace(muscle=design.muscle.replace(law=law))
    p = [689.4 * KPA, 0.0, 0.0]
    ref, wrench, uni = [], [], []
    for _ in range(3):
        ref.append(timeit_us(lambda: solve_rod(design, p), min_time=0.0, repeat=3))
        wrench.append(timeit_us(lambda: solve_rod(design, p, tip_force_n=[0.05, 0.0, 0.0]),
                                min_time=0.0, repeat=1))
        uni.append(timeit_us(lambda: solve_uniform(design, [p]), min_time=0.0, repeat=3))
    fresh = _fresh_ms(design)
    phys_fresh = _fresh_ms(physical)
    t0 = time.perf_counter()
    table = RodTable(design)
    build_s = time.perf_counter() - t0
    fast_us = timeit_us(lambda: table.tip(p), min_time=0.2)
    pose_us = timeit_us(lambda: table.pose(p), min_time=0.2)
    rng = np.random.default_rng(7)
    batch = rng.uniform(0.0, design.max_pressure, (100_000, 3))
    best = float("inf")
    for _ in range(3):
        t0 = time.perf_counter()
        table.tips(batch)
        best = min(best, time.perf_counter() - t0)
    pts = rng.uniform(0.0, design.max_pressure, (check, 3))
    q = check // 4
    pts[:q, 0] = 0.0
    pts[q:2 * q, 1:] = 0.0
    exact = solve_uniform(design, pts)
    _, _, tips, _, _ = arc_pose(design, exact.curvature, exact.strain, nodes=2)
    err = float(np.max(np.linalg.norm(table.tips(pts) - tips, axis=-1)))
    phys_ref = [timeit_us(lambda: solve_rod(physical, p), min_time=0.0, repeat=3)
                for _ in range(3)]
    t0 = time.perf_counter()
    phys_table = RodTable(physical)
    phys_build_s = time.perf_counter() - t0
    exact = solve_uniform(physical, pts)
    _, _, tips, _, _ = arc_pose(physical, exact.curvature, exact.strain, nodes=2)
    phys_err = float(np.max(np.linalg.norm(phys_table.tips(pts) - tips, axis=-1)))
    return {
        "fk_rod_physical_law": physical.muscle.law,
        "fk_rod_physical_reference_ms": float(np.median(phys_ref)) * US / MS,
        "fk_rod_physical_table_build_s": phys_build_s,
        "fk_rod_physical_table_points": phys_table.points,
        "fk_rod_physical_fast_max_error_mm": phys_err / MM,
        "fk_rod_physical_reference_fresh_ms": float(np.median(phys_fresh)),
        "fk_rod_physical_reference_fresh_p90_ms": float(np.percentile(phys_fresh, 90)),
        "fk_rod_reference_ms": float(np.median(ref)) * US / MS,
        "fk_rod_reference_fresh_ms": float(np.median(fresh)),
        "fk_rod_wrench_ms": float(np.median(wrench)) * US / MS,
        "fk_rod_uniform_ms": float(np.median(uni)) * US / MS,
        "fk_rod_table_build_s": build_s,
        "fk_rod_table_points": table.points,
        "fk_rod_fast_us": fast_us,
        "fk_rod_fast_pose_us": pose_us,
        "fk_rod_batch_poses_per_s": batch.shape[0] / best,
        "fk_rod_fast_max_error_mm": err / MM,
        "fk_rod_table_self_check_mm": table.max_error_m / MM,
    }
