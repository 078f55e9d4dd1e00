"""Stereo calibration on rendered chessboards recovers the cameras that rendered them.

Target (the vision issue): calibration reprojection error under 0.5 px on
synthetic boards. Ground truth is the synthetic rig itself (known K, R, t).
"""

import numpy as np
import pytest
from numpy.testing import assert_allclose

cv2 = pytest.importorskip("cv2")

from softcath.errors import InputError  # noqa: E402
from softcath.vision import polyline_distance, reconstruct_pair, render_pair  # noqa: E402
from softcath.vision.calibrate import calibrate_dirs, calibrate_stereo, find_board  # noqa: E402
from softcath.vision.camera import synthetic_rig  # noqa: E402
from softcath.vision.geometry import constant_curvature_backbone  # noqa: E402
from softcath.vision.render import (  # noqa: E402
    Board,
    base_board_pose,
    board_calibration_poses,
    render_board_view,
)

BOARD = Board((9, 6), 0.006)
BASE_CENTRE = np.array([-0.012, 0.008, 0.0])  # the board lies off the base, in its plane


def _rotation_deg(Ra, Rb):
    return float(np.degrees(np.linalg.norm(cv2.Rodrigues(Ra @ Rb.T)[0])))


def _render_boards(rig, count):
    poses = [base_board_pose(BOARD, BASE_CENTRE)] + board_calibration_poses(rig, BOARD,
                                                                            count - 1)
    left = [render_board_view(rig.left, BOARD, R, t) for R, t in poses]
    right = [render_board_view(rig.right, BOARD, R, t) for R, t in poses]
    return left, right


@pytest.fixture(scope="module")
def distorted():
    rig = synthetic_rig(dist=(-0.08, 0.05, 0.0, 0.0, 0.0))
    left, right = _render_boards(rig, 8)
    result = calibrate_stereo(left, right, BOARD.pattern, BOARD.square, base_pair=0,
                              base_offset=-BASE_CENTRE)
    return rig, result, left, right


def test_calibration_recovers_the_cameras(distorted):
    truth, res, _, _ = distorted
    assert res.rms_left_px < 0.5 and res.rms_right_px < 0.5   # target: under 0.5 px
    assert res.rms_stereo_px < 0.5
    assert res.per_pair_px.max() < 0.5
    assert res.converged
    for est, cam in ((res.rig.left, truth.left), (res.rig.right, truth.right)):
        assert_allclose(est.K[[0, 1], [0, 1]], cam.K[[0, 1], [0, 1]], rtol=5e-3)
        assert_allclose(est.K[:2, 2], cam.K[:2, 2], atol=5.0)        # px
        assert abs(est.dist[0] - cam.dist[0]) < 0.01                # k1 = -0.08
        # The base frame from the board at the base: camera pose in that frame.
        assert _rotation_deg(est.R, cam.R) < 0.2
        assert np.linalg.norm(est.center - cam.center) < 0.5e-3    # m
    assert abs(res.rig.baseline - truth.baseline) < 0.3e-3


def test_calibrated_cameras_measure_a_pose(distorted):
    """End to end: images through the true cameras, measured through the calibrated ones."""
    truth, res, _, _ = distorted
    backbone = constant_curvature_backbone(0.045, 1.0, np.radians(219.0), 16)
    rec = reconstruct_pair(res.rig, *render_pair(truth, backbone))
    # Calibration errors of a few hundredths of a pixel and millimetre add to the
    # reconstruction's own; the result stays inside the noise-free targets.
    assert np.linalg.norm(rec.tip_m - backbone[-1]) < 0.3e-3
    assert polyline_distance(rec.backbone_m, backbone).max() < 0.5e-3


def test_summary_and_board_order(distorted):
    truth, res, left, _ = distorted
    s = res.summary()
    assert s["pattern"] == [9, 6] and s["square_mm"] == pytest.approx(6.0)
    assert s["base_offset_mm"] == pytest.approx((-BASE_CENTRE * 1e3).tolist())
    assert res.rig.info["calibration"]["rms_stereo_px"] == res.rms_stereo_px
    # find_board returns the first row running to the right in the image.
    c = find_board(left[3], (9, 6))
    assert c[8, 0] > c[0, 0]


def test_board_missing_in_one_image(distorted):
    _, _, left, right = distorted
    blank = np.full_like(left[0], 80)
    with pytest.raises(InputError, match="no 9x6 chessboard .* found in the right image of "
                                         "pair 2"):
        calibrate_stereo(left[:4], right[:2] + [blank] + right[3:4], (9, 6), 0.006)


@pytest.mark.parametrize("kwargs, message", [
    ({"pattern": (6, 6)}, "differ in its two sides"),
    ({"square": 0.0}, "square size"),
    ({"base_pair": 7}, "base pair 7 out of range"),
    ({"base_offset": (1.0, 2.0)}, "3 finite numbers"),
])
def test_bad_calibration_arguments(distorted, kwargs, message):
    _, _, left, right = distorted
    args = {"pattern": (9, 6), "square": 0.006}
    args.update(kwargs)
    with pytest.raises(InputError, match=message):
        calibrate_stereo(left[:3], right[:3], **args)


def test_pairs_and_sizes_must_match(distorted):
    _, _, left, right = distorted
    with pytest.raises(InputError, match="3 left images but 2 right"):
        calibrate_stereo(left[:3], right[:2])
    with pytest.raises(InputError, match="at least 3 image pairs"):
        calibrate_stereo(left[:2], right[:2])
    small = cv2.resize(right[1], (640, 480))
    with pytest.raises(InputError, match="640x480 px, unlike the others"):
        calibrate_stereo(left[:3], [right[0], small, right[2]], (9, 6), 0.006)


def test_folders(tmp_path, distorted):
    _, _, left, right = distorted
    (tmp_path / "L").mkdir()
    (tmp_path / "R").mkdir()
    for k in range(4):
        cv2.imwrite(str(tmp_path / "L" / f"b{k}.png"), left[k])
        cv2.imwrite(str(tmp_path / "R" / f"b{k}.png"), right[k])
    res = calibrate_dirs(tmp_path / "L", tmp_path / "R", (9, 6), 0.006, base_pair="b0",
                         base_offset=-BASE_CENTRE)
    assert res.pairs[0] == "b0.png/b0.png" and res.rms_stereo_px < 0.5
    with pytest.raises(InputError, match="not an image of the left folder"):
        calibrate_dirs(tmp_path / "L", tmp_path / "R", (9, 6), 0.006, base_pair="nope")
    with pytest.raises(InputError, match="does not exist"):
        calibrate_dirs(tmp_path / "none", tmp_path / "R")
    (tmp_path / "E").mkdir()
    with pytest.raises(InputError, match="no images"):
        calibrate_dirs(tmp_path / "L", tmp_path / "E")
