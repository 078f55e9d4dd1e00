"""Speed figures of the forward kinematics for ``softcath bench`` (group ``fk``).

Every figure is a full solve (MPAM model + muscle-beam iteration + 15
segments) with the design's default MPAM model, measured in one run so that
the ratios are meaningful on a shared machine:

* ``fk_fast_us`` / ``fk_reference_us`` — one pressure triple with R at
  689.4 kPa (Table 1): softcath's solve (closed form, MPAM fast table,
  bracketed secant steps) vs the paper's (SLSQP per segment, the MPAM's direct
  solve, the plain fixed-point iteration of section 4), in three interleaved
  rounds (medians); ``fk_speedup`` the median of the rounds' ratios, and
  ``fk_speedup_same_iteration`` the same with the secant steps in both;
* ``fk_pair_us`` / ``fk_pair_paper_us`` — one triple with two muscles (R
  413 kPa, G 689.4 kPa, Fig. 18's case), the default resultant-moment
  combination and the paper's steps 1-7 (``combine="paper"``), medians of
  three interleaved rounds; ``fk_triple_us`` all three at 689.4 kPa;
* ``fk_batch_poses_per_s`` — full solves for a batch of 100,000
  single-muscle pressures, returning the backbone polylines, tips and tangents
  (``..._with_muscles_per_s``: the three muscle polylines too;
  ``fk_batch_tips_per_s``: tips and tangents only);
  ``fk_batch_triples_per_s`` random triples with all three muscles
  pressurised (tips only), ``..._paper_per_s`` the same with ``combine="paper"``;
* ``workspace_s`` — :func:`~softcath.kinematics.workspace` with 10,092 pairs;
* ``fk_1e6_s`` / ``fk_1e6_peak_mb`` — 10^6 random triples evaluated in chunks,
  time and the peak of memory allocated meanwhile (tracemalloc);
* ``fk_constant_curvature_tip_gap_mm`` — distance between the tip of the
  constant-curvature arc and eq. (10)'s, for the converged muscle length of R
  at 689.4 kPa (``..._table1_mm``: for Table 1's 37.4 mm).
"""

from __future__ import annotations

import time
import tracemalloc

import numpy as np

from ..bench import timeit_us
from ..design import PAPER_PROTOTYPE, EndEffectorDesign
from ..units import KPA, MM

__all__ = ["run"]


def _rate(fn, count: int, repeat: int = 3) -> float:
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return count / best


def run(design: EndEffectorDesign = PAPER_PROTOTYPE, *, big: int = 1_000_000) -> dict:
    """Measure the figures listed in the module docstring."""
    from . import constant_curvature_profile, planar_profile, solve_pose, workspace
    from .equilibrium import default_contraction

    fast_c = default_contraction(design, "fast")
    ref_c = default_contraction(design, "optimization")
    table1 = [689.4 * KPA, 0.0, 0.0]
    pose = solve_pose(design, table1, contraction=fast_c)
    # Interleaved rounds, so that both methods see the same load on a shared machine.
    fast_runs, ref_runs, same_runs = [], [], []
    for _ in range(3):
        fast_runs.append(timeit_us(lambda: solve_pose(design, table1, contraction=fast_c),
                                   min_time=0.2))
        ref_runs.append(timeit_us(
            lambda: solve_pose(design, table1, "optimization", contraction=ref_c,
                               accelerate=False),
            min_time=0.0, repeat=1))
        same_runs.append(timeit_us(
            lambda: solve_pose(design, table1, "optimization", contraction=ref_c),
            min_time=0.0, repeat=1))
    fig18 = [413 * KPA, 689.4 * KPA, 0.0]
    three = [689.4 * KPA, 689.4 * KPA, 689.4 * KPA]
    pair_runs, paper_runs, three_runs = [], [], []
    for _ in range(3):
        pair_runs.append(timeit_us(lambda: solve_pose(design, fig18, contraction=fast_c),
                                   min_time=0.2))
        paper_runs.append(timeit_us(lambda: solve_pose(design, fig18, contraction=fast_c,
                                                       combine="paper"), min_time=0.2))
        three_runs.append(timeit_us(lambda: solve_pose(design, three, contraction=fast_c),
                                    min_time=0.2))
    fast_us = float(np.median(fast_runs))
    ref_us = float(np.median(ref_runs))
    speedup = float(np.median(np.array(ref_runs) / np.array(fast_runs)))
    same = float(np.median(np.array(same_runs) / np.array(fast_runs)))
    rng = np.random.default_rng(2024)
    n_batch = 100_000
    single = np.zeros((n_batch, 3))
    single[:, 0] = rng.uniform(0.0, design.max_pressure, n_batch)
    triples = rng.uniform(0.0, design.max_pressure, (n_batch, 3))
    poses_rate = _rate(lambda: solve_pose(design, single, contraction=fast_c, muscles=False),
                       n_batch)
    muscles_rate = _rate(lambda: solve_pose(design, single, contraction=fast_c), n_batch)
    tips_rate = _rate(lambda: solve_pose(design, single, contraction=fast_c, polylines=False),
                      n_batch)
    triple_rate = _rate(lambda: solve_pose(design, triples, contraction=fast_c,
                                           polylines=False), n_batch)
    triple_paper_rate = _rate(lambda: solve_pose(design, triples, contraction=fast_c,
                                                 polylines=False, combine="paper"), n_batch)
    t0 = time.perf_counter()
    ws = workspace(design, contraction=fast_c)
    ws_s = time.perf_counter() - t0
    huge = rng.uniform(0.0, design.max_pressure, (big, 3))
    tracemalloc.start()
    base, _ = tracemalloc.get_traced_memory()
    t0 = time.perf_counter()
    solve_pose(design, huge, contraction=fast_c, polylines=False)
    big_s = time.perf_counter() - t0
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    n, l0, a = design.segments, design.backbone_length, design.muscle_offset

    def gap(la: float) -> float:
        tip10 = planar_profile(n, l0, a, la).tip
        tipcc = constant_curvature_profile(n, l0, a, la).tip
        return float(np.linalg.norm(tip10 - tipcc)) / MM

    la = pose.equilibria[0].muscle_length_m
    return {
        "fk_fast_us": fast_us,
        "fk_reference_us": ref_us,
        "fk_speedup": speedup,
        "fk_speedup_same_iteration": same,
        "fk_pair_us": float(np.median(pair_runs)),
        "fk_pair_paper_us": float(np.median(paper_runs)),
        "fk_triple_us": float(np.median(three_runs)),
        "fk_batch_poses_per_s": poses_rate,
        "fk_batch_poses_with_muscles_per_s": muscles_rate,
        "fk_batch_tips_per_s": tips_rate,
        "fk_batch_triples_per_s": triple_rate,
        "fk_batch_triples_paper_per_s": triple_paper_rate,
        "workspace_s": ws_s,
        "workspace_pairs": int(ws.pressures_pa.shape[0]),
        "fk_1e6_s": big_s,
        "fk_1e6_peak_mb": (peak - base) / 2**20,
        "fk_1e6_count": big,
        "fk_constant_curvature_tip_gap_mm": gap(la),
        "fk_constant_curvature_tip_gap_table1_mm": gap(37.4 * MM),
        "fk_table1_deflection_mm": float(pose.deflection_m) / MM,
    }
