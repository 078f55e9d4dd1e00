"""Speed of inverse kinematics (``softcath bench --only ik``).

Figures (keys carry their unit):

- ``ik_paper_us`` / ``ik_model_us``: one target per call, the way the control
  loop calls it (targets cycle through 256 points of the workspace so that no
  answer is reused);
- ``ik_paper_batch_us_per_target`` / ``ik_model_batch_us_per_target``: a batch
  of 4096 targets in one call, divided by 4096;
- ``ik_tables_build_s``: sampling forward kinematics for the three look-up
  tables, without the disk cache.

The control loop's figures are :mod:`softcath.control.bench` (``--only loop``).
"""

from __future__ import annotations

import math
import time

import numpy as np

__all__ = ["run"]


def run(solver=None) -> dict[str, float]:
    """Measure the figures above; ``solver`` replaces the design's own (for other models)."""
    from ..bench import timeit_us
    from ..design import PAPER_PROTOTYPE
    from .solve import IKSolver

    design = PAPER_PROTOTYPE
    t0 = time.perf_counter()
    if solver is None:
        solver = IKSolver(design, use_cache=False)
    else:
        design = solver.design
    build_s = time.perf_counter() - t0

    rng = np.random.default_rng(0)
    ang = rng.uniform(0, 2 * math.pi, 4096)
    frac = np.sqrt(rng.uniform(0.0, 1.0, 4096))
    targets = frac[:, None] * solver.workspace.boundary_point(ang)
    ring = [targets[k].copy() for k in range(256)]
    state = {"k": 0}

    def one(method):
        def call():
            k = state["k"] = (state["k"] + 1) % len(ring)
            solver.solve(ring[k], method, predict="none")
        return call

    figures: dict[str, float] = {
        "ik_tables_build_s": build_s,
        "ik_paper_us": timeit_us(one("paper")),
        "ik_model_us": timeit_us(one("model")),
        "ik_paper_batch_us_per_target": timeit_us(
            lambda: solver.solve(targets, "paper", predict="none"), min_time=0.5)
        / len(targets),
        "ik_model_batch_us_per_target": timeit_us(
            lambda: solver.solve(targets, "model", predict="none"), min_time=0.5, repeat=3)
        / len(targets),
    }
    return figures
