"""Speed of the control loop (``softcath bench --only loop``).

Figures (keys carry their unit):

- ``loop_missed_fraction``, ``loop_jitter_p99_ms`` (start lateness),
  ``loop_compute_p99_ms`` (work per tick): the :class:`~softcath.control.ControlLoop`
  at 500 Hz with the model-based IK, the first-order back-end, and a stick
  that moves on every tick (around a circle once every 2 s, so every tick
  solves a new target), for ``loop_seconds`` (30 s for the recorded figure),
  with the displayed pose from the pose process (the loop's default);
- ``loop_realtime_*``: the same for ``realtime_seconds`` with the loop's
  thread at ``SCHED_FIFO`` (``realtime_priority=10``; ``loop_realtime`` says
  whether Linux allowed it);
- ``loop_slack_pose_*``: the same for ``compare_seconds`` with the pose in
  the loop's slack instead, to tell the loop's own cost from the pose's;
- ``loop_machine_busy_fraction``, ``loop_machine_steal_fraction`` (and the
  ``loop_realtime_machine_*`` pair): from /proc/stat over each run, how busy
  all processors were and how much time the hypervisor took from this virtual
  machine, since on a shared machine both decide the timing figures.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["run"]


def _cpu_times() -> tuple[float, float, float] | None:
    """(busy, steal, total) jiffies of all processors from /proc/stat (Linux), else None."""
    try:
        with open("/proc/stat") as fh:
            fields = [float(v) for v in fh.readline().split()[1:]]
    except (OSError, ValueError):
        return None
    idle = fields[3] + (fields[4] if len(fields) > 4 else 0.0)
    steal = fields[7] if len(fields) > 7 else 0.0
    total = sum(fields[:8])
    return total - idle - steal, steal, total


def _machine_share(before, after) -> dict[str, float]:
    """How busy the machine was during a run, and how much time the hypervisor took."""
    if before is None or after is None:
        return {}
    busy, steal, total = (a - b for a, b in zip(after, before, strict=True))
    if total <= 0:
        return {}
    return {"busy_fraction": busy / total, "steal_fraction": steal / total}


def run(loop_seconds: float = 30.0, loop_rate_hz: float = 500.0, solver=None,
        compare_seconds: float = 10.0, realtime_seconds: float = 30.0) -> dict[str, float]:
    """Measure the figures above; ``solver`` replaces the design's own (for other models)."""
    from ..design import PAPER_PROTOTYPE
    from ..hardware import FirstOrderBackend
    from ..inverse.solve import get_solver
    from .loop import ControlLoop

    if solver is None:
        design = PAPER_PROTOTYPE
        solver = get_solver(design)
    else:
        design = solver.design
    # The solver's first calls fill its caches; that start-up is not part of the figure.
    for target in 0.5 * solver.workspace.boundary_point(np.linspace(0, 2 * math.pi, 32)):
        solver.solve(target, "model")
    figures: dict[str, float] = {}

    def run_loop(seconds, pose, priority=None):
        loop = None

        def move(rec):
            # Around a circle of radius 400 stick units, once every 2 s.
            a = 2 * math.pi * rec.index / (2.0 * loop_rate_hz)
            loop.set_stick(int(round(400 * math.cos(a))), int(round(400 * math.sin(a))))

        loop = ControlLoop(design, FirstOrderBackend(design), rate_hz=loop_rate_hz,
                           method="model", solver=solver, on_step=move, pose=pose,
                           realtime_priority=priority)
        loop.prepare()  # the pose process's start-up is not part of the figure
        before = _cpu_times()
        stats = loop.run_for(seconds)
        return stats, _machine_share(before, _cpu_times())

    stats, share = run_loop(loop_seconds, "process")
    figures.update({f"loop_machine_{k}": v for k, v in share.items()})
    figures.update({
        "loop_rate_hz": loop_rate_hz,
        "loop_seconds": float(loop_seconds),
        "loop_ticks": stats.ticks,
        "loop_missed_fraction": stats.missed_fraction,
        "loop_jitter_p50_ms": stats.jitter_p50_ms,
        "loop_jitter_p99_ms": stats.jitter_p99_ms,
        "loop_jitter_max_ms": stats.jitter_max_ms,
        "loop_compute_p50_ms": stats.compute_p50_ms,
        "loop_compute_p99_ms": stats.compute_p99_ms,
    })
    if realtime_seconds > 0:
        # The same with the loop's thread at SCHED_FIFO priority 10 (if allowed):
        # on a shared machine, what is left when other processes cannot delay a tick.
        rt, share = run_loop(realtime_seconds, "process", priority=10)
        figures.update({f"loop_realtime_machine_{k}": v for k, v in share.items()})
        figures.update({
            "loop_realtime": rt.realtime,
            "loop_realtime_seconds": float(realtime_seconds),
            "loop_realtime_missed_fraction": rt.missed_fraction,
            "loop_realtime_jitter_p99_ms": rt.jitter_p99_ms,
            "loop_realtime_jitter_max_ms": rt.jitter_max_ms,
        })
    if compare_seconds > 0:
        # The same loop with the display pose left to the slack after a tick
        # (it then runs only when a pose is 0.25 s old): how much of the
        # figure above is the pose process competing for the processor.
        slack, _ = run_loop(compare_seconds, "slack")
        figures.update({
            "loop_slack_pose_seconds": float(compare_seconds),
            "loop_slack_pose_missed_fraction": slack.missed_fraction,
            "loop_slack_pose_jitter_p99_ms": slack.jitter_p99_ms,
        })
    return figures
