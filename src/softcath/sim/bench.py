"""Closed-loop figures for ``softcath bench`` (group ``servo``) and docs/closed-loop.md.

All on devices drawn with :func:`~softcath.sim.mismatch.draw_mismatch` at
15 % from the paper-scheme preset (``PAPER_SCHEME``), seen by the endoscope camera at 60 frames
a second with noise of 5 levels and a 1 px blur (the vision tests' level),
on the firmware-in-simavr pneumatics (``pneumatics="plant"``):

* ``vision_track_ms_per_frame`` - the tracker on a window around the
  prediction (median wall time a frame; target 5 ms); ``vision_detect_ms_per_frame``
  the whole-image search it starts and re-acquires with;
* 12 seeded targets across the hexagon (one device, seed 0):
  ``servo_open_loop_error_mm`` (median; ``..._max_mm`` the largest),
  ``servo_open_loop_angle_far_deg`` (the angle between target and tip at the
  farthest target, against the paper's 9 deg, section 5.3),
  ``servo_closed_loop_error_mm`` (the largest steady-state error over the
  reachable targets; target 0.3 mm), ``servo_overshoot_mm`` (largest; target 1 mm);
* ``servo_settling_ms`` - 10 mm steps from rest on six seeded devices, six
  directions, to 2 % (0.2 mm): median (``..._max_ms`` the slowest; target 500 ms);
* the paper's line and circle (Figs. 26-27) at 5 mm/s: ``servo_line_rms_error_mm``,
  ``servo_line_open_loop_rms_error_mm``, and the same for the circle (target 0.5 mm);
* ``servo_hidden_hold_ok`` - the mark hidden for 0.5 s: the set-points held
  and the tip found again and back within 0.3 mm;
* ``servo_loop_compute_ms_per_frame`` - tracker + controller per frame
  (median; ``..._p99`` the 99th percentile), against the 16.7 ms of a 60 fps
  frame.

``python -m softcath.sim.bench --plots DIR`` also draws the line and the circle.
"""

from __future__ import annotations

import argparse
import math
import sys
import time

import numpy as np

from ..design import PAPER_SCHEME
from ..units import KPA, MM, MS

__all__ = ["run", "MISMATCH_PCT"]

MISMATCH_PCT = 15.0
_PNEUMATICS = "plant"


def _device(design, seed: int, pneumatics: str = _PNEUMATICS):
    from .device import SimulatedDevice

    return SimulatedDevice(design, pneumatics=pneumatics, noise_sigma=5.0, blur_sigma_px=1.0,
                           seed=seed)


def _tracker_figures() -> dict:
    from ..kinematics import solve_pose
    from ..vision.render import Scene, degrade, render_view
    from ..vision.track import TipTracker
    from .device import endoscope_camera

    cam = endoscope_camera()
    frames = []
    for k, p in enumerate(np.linspace(300 * KPA, 700 * KPA, 8)):
        pose = solve_pose(PAPER_SCHEME, [p, 0.0, 0.6 * p])
        frames.append(degrade(render_view(cam, pose.backbone_m, Scene(tube=False)),
                              noise_sigma=5.0, blur_sigma_px=1.0, seed=k))
    tracker = TipTracker(cam)
    track, detect = [], []
    for rep in range(40):
        for img in frames:
            t0 = time.perf_counter()
            assert tracker.update(img) is not None
            track.append(time.perf_counter() - t0)
        tracker.reset()
        t0 = time.perf_counter()
        tracker.update(frames[rep % len(frames)])
        detect.append(time.perf_counter() - t0)
        tracker.reset()
    return {"vision_track_ms_per_frame": float(np.median(track)) / MS,
            "vision_detect_ms_per_frame": float(np.median(detect)) / MS}


def step_figures(pneumatics: str = _PNEUMATICS, progress=None) -> tuple[dict, list]:
    from ..inverse import get_solver
    from .closed_loop import seeded_targets, servo_step
    from .mismatch import draw_mismatch

    solver = get_solver(PAPER_SCHEME)
    device = draw_mismatch(PAPER_SCHEME, MISMATCH_PCT, seed=0).design
    rows, compute = [], []
    targets = seeded_targets(solver.workspace, 12, seed=0)
    for k, target in enumerate(targets):
        with _device(device, k, pneumatics) as dev:
            r = servo_step(PAPER_SCHEME, dev, target, solver=solver)
        rows.append(r)
        compute.extend(r.record.control_ms[1:])
        if progress:
            progress(f"target {k + 1}/12: open {r.open_loop_error_m / MM:.2f} mm, "
                     f"closed {r.closed_loop_error_m / MM:.3f} mm")
    reach = [r for r in rows if r.reachable]
    far = max(rows, key=lambda r: float(np.linalg.norm(r.target_m)))
    steps = []
    for seed in range(6):
        ang = math.radians(37.0 + 60.0 * seed)
        target = 10 * MM * np.array([math.cos(ang), math.sin(ang)])
        design = draw_mismatch(PAPER_SCHEME, MISMATCH_PCT, seed=seed).design
        with _device(design, seed, pneumatics) as dev:
            s = servo_step(PAPER_SCHEME, dev, target, solver=solver)
        steps.append(s)
        compute.extend(s.record.control_ms[1:])
        if progress:
            progress(f"10 mm step {seed + 1}/6: {s.settling_s / MS:.0f} ms")
    settle = np.array([s.settling_s for s in steps]) / MS
    out = {
        "servo_open_loop_error_mm": float(np.median([r.open_loop_error_m for r in rows])) / MM,
        "servo_open_loop_error_max_mm": max(r.open_loop_error_m for r in rows) / MM,
        "servo_open_loop_angle_far_deg": far.open_loop_angle_deg,
        "servo_far_target_mm": float(np.linalg.norm(far.target_m)) / MM,
        "servo_closed_loop_error_mm": max(r.closed_loop_error_m for r in reach) / MM,
        "servo_reachable_targets": len(reach),
        "servo_overshoot_mm": max(r.overshoot_m for r in rows + steps) / MM,
        "servo_error_reduction_min_x": min(r.open_loop_error_m / r.closed_loop_error_m
                                           for r in reach),
        "servo_settling_ms": float(np.nanmedian(settle)),
        "servo_settling_max_ms": float(np.max(settle)) if np.all(np.isfinite(settle))
        else float("nan"),
        "servo_loop_compute_ms_per_frame": float(np.median(compute)),
        "servo_loop_compute_p99_ms": float(np.percentile(compute, 99)),
    }
    return out, rows + steps


def hidden_figures(pneumatics: str = _PNEUMATICS) -> dict:
    from .closed_loop import servo_step
    from .mismatch import draw_mismatch

    design = draw_mismatch(PAPER_SCHEME, MISMATCH_PCT, seed=5).design
    with _device(design, 5, pneumatics) as dev:
        r = servo_step(PAPER_SCHEME, dev, [7 * MM, 3 * MM], duration_s=2.0, hide=(0.8, 1.3))
    rec = r.record
    hidden = (rec.time_s > 0.9) & (rec.time_s < 1.3)
    held = rec.setpoints_pa[hidden]
    ok = (all(rec.mode[k] == "hold" for k in np.flatnonzero(hidden))
          and float(np.abs(held - held[0]).max()) < 1e-6 and rec.mode[-1] == "closed_loop"
          and r.closed_loop_error_m <= 0.3 * MM)
    return {"servo_hidden_hold_ok": bool(ok), "servo_hidden_lost_frames": r.tracking_lost_frames,
            "servo_hidden_error_after_mm": r.closed_loop_error_m / MM}


def path_figures(pneumatics: str = _PNEUMATICS, plots: str | None = None,
                 progress=None) -> dict:
    from ..inverse import get_solver
    from ..inverse.trajectory import default_circle, default_line
    from .closed_loop import servo_path
    from .mismatch import draw_mismatch

    ws = get_solver(PAPER_SCHEME).workspace
    design = draw_mismatch(PAPER_SCHEME, MISMATCH_PCT, seed=0).design
    out = {}
    for shape, pts in (("line", default_line(ws)), ("circle", default_circle(ws))):
        r = servo_path(PAPER_SCHEME, lambda: _device(design, 0, pneumatics), pts, shape,
                       closed=shape == "circle")
        out[f"servo_{shape}_rms_error_mm"] = r.rms_error_m / MM
        out[f"servo_{shape}_max_error_mm"] = r.max_error_m / MM
        out[f"servo_{shape}_open_loop_rms_error_mm"] = r.open_loop_rms_error_m / MM
        if plots:
            from pathlib import Path

            from .plot import plot_path

            plot_path(r, str(Path(plots) / f"closed-loop-{shape}.png"))
        if progress:
            progress(f"{shape}: closed {r.rms_error_m / MM:.3f} mm RMS, open "
                     f"{r.open_loop_rms_error_m / MM:.3f} mm RMS")
    return out


def run(pneumatics: str = _PNEUMATICS, plots: str | None = None, progress=None) -> dict:
    out = _tracker_figures()
    steps, _ = step_figures(pneumatics, progress)
    out.update(steps)
    out.update(hidden_figures(pneumatics))
    out.update(path_figures(pneumatics, plots, progress))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m softcath.sim.bench",
                                 description="closed-loop figures (docs/closed-loop.md)")
    ap.add_argument("--pneumatics", choices=["plant", "lag"], default=_PNEUMATICS)
    ap.add_argument("--plots", metavar="DIR", default=None,
                    help="also write closed-loop-line.png and closed-loop-circle.png there")
    args = ap.parse_args(argv)
    figures = run(args.pneumatics, args.plots,
                  progress=lambda m: sys.stderr.write(m + "\n"))
    for k, v in figures.items():
        print(f"{k:40s} {v:.4g}" if isinstance(v, float) else f"{k:40s} {v}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
