"""Accuracy and speed of the stereo pipeline for ``softcath bench`` (group ``vision``).

All on the synthetic rig (1280x960, the end-effector about a third of the
image), against the ground truth the images were rendered from:

* ``vision_reconstruct_ms_per_pair`` — detection in both images, matching,
  triangulation and the smoothed backbone, median over repeated runs
  (target: under 500 ms); ``vision_detect_ms_per_view`` its per-image part;
* ``vision_tip_error_mm`` / ``vision_max_backbone_error_mm`` — the worst tip
  error and the worst backbone point's distance from the true backbone over
  the poses below, noise-free (targets 0.3 and 0.5 mm); ``vision_noisy_...``
  the same with sensor noise of 5 levels (of 255) and a 1 px blur (target 1 mm);
* ``vision_calibration_rms_px`` — stereo reprojection error of a calibration
  from 8 rendered chessboard pairs with lens distortion (target under 0.5 px),
  ``vision_calibration_s`` its time;
* ``vision_render_ms_per_pair`` — the synthetic rig's ray cast of one pair.

The poses: straight, each muscle's direction at about 1 rad of bend (R 307.5,
G 219, B 75 degrees; section 4) and two in between, with the paper's
R at 689.4 kPa from the forward kinematics when it is installed.
"""

from __future__ import annotations

import time

import numpy as np

from ..units import KPA, MM, MS

__all__ = ["run", "placement_study", "POSES", "PLACEMENTS"]

#: (bend rad, bending plane deg) of the constant-curvature poses measured.
POSES = [(0.0, 0.0), (1.13, 307.5), (1.0, 219.0), (1.2, 75.0), (0.6, 150.0), (1.3, 10.0)]


#: camera placements compared by :func:`placement_study`: (azimuths deg, elevation deg).
PLACEMENTS = [((-45.0, 45.0), 20.0), ((-45.0, 45.0), 30.0), ((-25.0, 25.0), 30.0),
              ((-60.0, 60.0), 30.0), ((-35.0, 35.0), 40.0), ((-90.0, -30.0), 30.0)]


def placement_study() -> list[dict]:
    """Worst and median backbone error (mm) over many poses, per camera placement.

    The poses: the forward kinematics at the paper's Fig. 15-18 pressures and
    at 827 kPa in one and two muscles, and constant-curvature arcs of up to
    1.3 rad in twelve bending directions. Slow (a minute); not part of ``run``.
    """
    from ..design import PAPER_PROTOTYPE
    from ..kinematics import solve_pose
    from .camera import synthetic_rig
    from .detect import ReconstructionError
    from .geometry import constant_curvature_backbone, polyline_distance
    from .reconstruct import reconstruct_pair
    from .render import render_pair

    kpa = [(689.4, 0, 0), (0, 551.6, 0), (689.4, 689.4, 0), (413, 689.4, 0), (0, 0, 827),
           (0, 827, 827), (827, 0, 827)]
    truths = [solve_pose(PAPER_PROTOTYPE, np.array(p) * KPA).backbone_m for p in kpa]
    truths += [constant_curvature_backbone(PAPER_PROTOTYPE.backbone_length, 1.2,
                                           np.radians(a), 16) for a in range(0, 360, 30)]
    rows = []
    for az, el in PLACEMENTS:
        rig = synthetic_rig(az, el)
        errs, failed = [], 0
        for t in truths:
            try:
                rec = reconstruct_pair(rig, *render_pair(rig, t))
            except ReconstructionError:
                failed += 1
                continue
            errs.append(polyline_distance(rec.backbone_m, t).max() / MM)
        rows.append({"azimuths_deg": list(az), "elevation_deg": el, "poses": len(truths),
                     "failed": failed, "worst_mm": max(errs), "median_mm": float(np.median(errs)),
                     "over_0.5_mm": int(np.sum(np.array(errs) > 0.5))})
    return rows


def _median_ms(fn, repeat: int) -> float:
    fn()
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times) / MS)


def run() -> dict:
    from ..design import PAPER_PROTOTYPE
    from .calibrate import calibrate_stereo
    from .camera import synthetic_rig
    from .detect import detect_view
    from .geometry import constant_curvature_backbone, polyline_distance
    from .reconstruct import reconstruct_pair
    from .render import (
        Board,
        base_board_pose,
        board_calibration_poses,
        render_board_view,
        render_pair,
    )

    rig = synthetic_rig()
    L0 = PAPER_PROTOTYPE.backbone_length
    truths = [constant_curvature_backbone(L0, b, np.radians(p), 16) for b, p in POSES]
    try:
        from ..kinematics import solve_pose

        truths.append(solve_pose(PAPER_PROTOTYPE, np.array([689.4 * KPA, 0.0, 0.0])).backbone_m)
    except ImportError:  # the kinematics are optional for this benchmark
        pass
    t0 = time.perf_counter()
    pairs = [render_pair(rig, t) for t in truths]
    render_ms = (time.perf_counter() - t0) / len(truths) / MS
    noisy = [render_pair(rig, t, noise_sigma=5.0, blur_sigma_px=1.0, seed=k)
             for k, t in enumerate(truths)]

    def errors(images):
        tip, worst = [], []
        for truth, (left, right) in zip(truths, images, strict=True):
            rec = reconstruct_pair(rig, left, right)
            tip.append(np.linalg.norm(rec.tip_m - truth[-1]))
            worst.append(polyline_distance(rec.backbone_m, truth).max())
        return max(tip) / MM, max(worst) / MM

    tip_mm, max_mm = errors(pairs)
    noisy_tip_mm, noisy_max_mm = errors(noisy)
    left, right = pairs[1]
    rec_ms = _median_ms(lambda: reconstruct_pair(rig, left, right), 7)
    det_ms = _median_ms(lambda: detect_view(left), 7)

    cal_rig = synthetic_rig(dist=(-0.08, 0.05, 0.0, 0.0, 0.0))
    board = Board((9, 6), 0.006)
    poses = [base_board_pose(board)] + board_calibration_poses(cal_rig, board, 7)
    bl = [render_board_view(cal_rig.left, board, R, t) for R, t in poses]
    br = [render_board_view(cal_rig.right, board, R, t) for R, t in poses]
    t0 = time.perf_counter()
    cal = calibrate_stereo(bl, br, board.pattern, board.square)
    cal_s = time.perf_counter() - t0
    return {
        "vision_reconstruct_ms_per_pair": rec_ms,
        "vision_detect_ms_per_view": det_ms,
        "vision_tip_error_mm": tip_mm,
        "vision_max_backbone_error_mm": max_mm,
        "vision_noisy_tip_error_mm": noisy_tip_mm,
        "vision_noisy_max_backbone_error_mm": noisy_max_mm,
        "vision_poses": len(truths),
        "vision_calibration_rms_px": cal.rms_stereo_px,
        "vision_calibration_s": cal_s,
        "vision_render_ms_per_pair": render_ms,
    }


if __name__ == "__main__":  # pragma: no cover
    import json
    import sys

    if "--placements" in sys.argv:
        for row in placement_study():
            print(json.dumps(row))
    else:
        print(json.dumps(run(), indent=1))
