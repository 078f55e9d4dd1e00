"""Round trips through the synthetic rig: render a known pose, reconstruct it, compare.

Targets (the vision issue): on noise-free 1280x960 pairs with the end-effector
filling about a third of the image, the tip within 0.3 mm and every backbone
point within 0.5 mm of ground truth; with realistic noise within 1 mm. The
paper's own hand-picked reconstruction was good to about 2 mm at the tip
(section 4.1). Ground truth is the closed-form circular arc
(:func:`constant_curvature_backbone`) or the forward kinematics' backbone.
"""

import numpy as np
import pytest
from numpy.testing import assert_allclose

cv2 = pytest.importorskip("cv2")

from softcath import PAPER_PROTOTYPE  # noqa: E402
from softcath.errors import InputError  # noqa: E402
from softcath.vision import (  # noqa: E402
    ReconstructionError,
    Scene,
    constant_curvature_backbone,
    detect_view,
    polyline_distance,
    reconstruct_files,
    reconstruct_pair,
    render_pair,
    synthetic_rig,
)
from softcath.vision.compare import compare_pose, compare_with_model  # noqa: E402
from softcath.vision.reconstruct import match_epipolar, solve_depths  # noqa: E402

L0 = PAPER_PROTOTYPE.backbone_length  # 45 mm (section 4.1)

RIGS = {
    "side": synthetic_rig(),  # the default: +-45 deg around -y, 20 deg up
    "front": synthetic_rig((-25.0, 25.0), 30.0),
    "wide": synthetic_rig((-40.0, 35.0), 25.0),
    "high": synthetic_rig((-10.0, 15.0), 40.0),
}

# (rig, bend rad, plane deg): straight, each muscle's direction (R 307.5, G 219,
# B 75; section 4) and in between, up to the paper's largest deflection (about
# 25 mm at 827 kPa, section 5.1: a 1.3 rad arc of 45 mm deflects 25.6 mm).
CASES = [
    ("side", 1.3, 290.0),
    ("side", 1.1, 90.0),
    ("front", 0.0, 0.0),
    ("front", 1.0, 219.0),
    ("front", 1.2, 75.0),
    ("front", 0.6, 150.0),
    ("wide", 1.13, 307.5),
    ("wide", 1.3, 10.0),
    ("high", 1.0, 219.0),
    ("high", 1.2, 75.0),
]


def _arc(bend, plane_deg):
    return constant_curvature_backbone(L0, bend, np.radians(plane_deg), 16)


@pytest.fixture(scope="module")
def rendered():
    out = {}
    for rig_name, bend, plane in CASES:
        truth = _arc(bend, plane)
        out[(rig_name, bend, plane)] = (truth, render_pair(RIGS[rig_name], truth))
    return out


@pytest.mark.parametrize("case", CASES, ids=[f"{r}-{b}-{p}" for r, b, p in CASES])
def test_noise_free_round_trip(rendered, case):
    truth, (left, right) = rendered[case]
    rec = reconstruct_pair(RIGS[case[0]], left, right)
    tip_err = np.linalg.norm(rec.tip_m - truth[-1])
    point_err = polyline_distance(rec.backbone_m, truth)
    assert tip_err < 0.3e-3          # target: 0.3 mm at the tip
    assert point_err.max() < 0.5e-3  # target: every backbone point within 0.5 mm
    # The curve runs the whole way: from the base (the origin) to the tip.
    assert np.linalg.norm(rec.backbone_m[0] - truth[0]) < 0.5e-3
    assert_allclose(rec.backbone_m[-1], rec.tip_m, atol=1e-9)
    assert abs(rec.length_m - L0) < 0.5e-3
    assert rec.reprojection_error_px < 0.5
    assert rec.tip_epipolar_error_px < 0.5
    assert rec.converged


def test_forward_kinematics_pose_round_trip_and_compare():
    """The paper's Fig. 15 case (R at 689.4 kPa) rendered from the model, measured, compared."""
    pytest.importorskip("softcath.kinematics")
    from softcath.kinematics import solve_pose

    p = np.array([689.4e3, 0.0, 0.0])
    pose = solve_pose(PAPER_PROTOTYPE, p)
    rig = RIGS["front"]
    left, right = render_pair(rig, pose.backbone_m)
    rec = reconstruct_pair(rig, left, right)
    comp = compare_pose(PAPER_PROTOTYPE, p, rec)
    # The measurement of the model's own pose must agree with the model to the
    # reconstruction's accuracy (targets above), far inside the paper's ~1 mm.
    assert comp.tip_error_m < 0.3e-3
    assert comp.max_error_m < 0.5e-3
    assert comp.model_converged
    assert_allclose(comp.model_tip_m, pose.tip_m)


def test_compare_sees_a_wrong_model():
    """Compared with a different pose, the errors are that pose's distance (analytic)."""
    truth = _arc(1.0, 219.0)
    rig = RIGS["front"]
    rec = reconstruct_pair(rig, *render_pair(rig, truth))
    other = truth + np.array([0.0, 0.0, 2e-3])  # the same curve lifted by 2 mm
    comp = compare_with_model(rec, other)
    assert abs(comp.tip_error_m - 2e-3) < 0.3e-3
    assert 1.0e-3 < comp.max_error_m < 2.5e-3


def test_realistic_noise_blur_and_lighting(rendered):
    """Sensor noise (5 of 255 levels), 1 px blur, a dimmer exposure and a side light."""
    rig = RIGS["front"]
    scene = Scene(gain=0.8, light_dir=(1.0, -0.3, 0.4), background_gradient=0.4)
    for bend, plane in ((1.2, 75.0), (0.6, 150.0)):
        truth = _arc(bend, plane)
        left, right = render_pair(rig, truth, scene, noise_sigma=5.0, blur_sigma_px=1.0,
                                  seed=7)
        rec = reconstruct_pair(rig, left, right)
        assert np.linalg.norm(rec.tip_m - truth[-1]) < 1e-3            # target: 1 mm
        assert polyline_distance(rec.backbone_m, truth).max() < 1e-3   # target: 1 mm


def test_lens_distortion_round_trip():
    rig = synthetic_rig(dist=(-0.08, 0.05, 0.0005, -0.0005, 0.0))
    truth = _arc(1.0, 219.0)
    rec = reconstruct_pair(rig, *render_pair(rig, truth))
    assert np.linalg.norm(rec.tip_m - truth[-1]) < 0.3e-3
    assert polyline_distance(rec.backbone_m, truth).max() < 0.5e-3


def test_detection_traces_the_projected_axis(rendered):
    truth, (left, _) = rendered[("front", 1.0, 219.0)]
    det = detect_view(left, name="left")
    cam = RIGS["front"].left
    dense = constant_curvature_backbone(L0, 1.0, np.radians(219.0), 2000)
    axis_px = cam.project(dense)
    assert polyline_distance(det.centerline_px, axis_px).max() < 1.0    # px
    assert np.linalg.norm(det.marker_px - cam.project(truth[-1])) < 1.0  # px
    assert np.linalg.norm(det.centerline_px[0] - cam.project(truth[0])) < 2.0  # base, px


def test_depth_solver_carries_depth_over_an_unseen_part():
    """solve_depths on exact rays: full data reproduces the arc; half the data bridges."""
    center = np.array([-0.06, -0.13, 0.1])
    X = constant_curvature_backbone(L0, 1.0, 0.5, 241)
    tip, X = X[-1], X[:-20]
    rays = X - center
    lam = np.linalg.norm(rays, axis=1)
    rays /= lam[:, None]
    every = np.arange(len(X))
    sol = solve_depths(center, rays, every, lam, tip, 1e-3)
    assert sol.converged and sol.iterations <= 15
    assert np.abs(np.linalg.norm(sol.points_m - X, axis=1)).max() < 0.05e-3
    half = every[: len(X) // 2]
    sol = solve_depths(center, rays, half, lam[half], tip, 1e-3)
    assert np.abs(np.linalg.norm(sol.points_m - X, axis=1)).max() < 0.5e-3


def test_epipolar_matching_finds_true_partners():
    rig = RIGS["wide"]
    pts = _arc(0.8, 40.0)
    dense = constant_curvature_backbone(L0, 0.8, np.radians(40.0), 400)
    left = rig.left.project(pts[2:-2])
    right = rig.right.project(dense)
    idx, matched = match_epipolar(rig.fundamental, left, right)
    assert len(idx) == len(left)
    assert_allclose(matched, rig.right.project(pts[2:-2]), atol=0.05)


# ------------------------------------------------------------- bad input

def test_no_end_effector_in_the_image(rendered):
    _, (left, right) = rendered[("front", 0.0, 0.0)]
    blank = np.full_like(left, 25)
    with pytest.raises(ReconstructionError, match="no end-effector found in the left image"):
        reconstruct_pair(RIGS["front"], blank, right)
    noise = np.random.default_rng(0).integers(0, 255, left.shape, dtype=np.uint8)
    with pytest.raises(ReconstructionError, match="right"):
        reconstruct_pair(RIGS["front"], left, noise)


def test_no_tip_marker():
    rig = RIGS["front"]
    left, right = render_pair(rig, _arc(0.6, 150.0), Scene(marker=False))
    with pytest.raises(ReconstructionError, match="no red tip marker"):
        reconstruct_pair(rig, left, right)


def test_views_that_do_not_agree(rendered):
    rig = RIGS["front"]
    _, (l1, r1) = rendered[("front", 1.0, 219.0)]
    _, (l2, r2) = rendered[("front", 1.2, 75.0)]
    with pytest.raises(ReconstructionError, match="do not agree"):
        reconstruct_pair(rig, l1, r2)       # two different poses
    with pytest.raises(ReconstructionError, match="do not agree"):
        reconstruct_pair(rig, r1, l1)       # left and right swapped
    other = RIGS["wide"]
    with pytest.raises(ReconstructionError, match="do not agree"):
        reconstruct_pair(other, l1, r1)     # images of another rig


def test_mismatched_image_size(rendered):
    _, (left, right) = rendered[("front", 0.0, 0.0)]
    with pytest.raises(InputError, match="640x480 px but the left camera was calibrated at "
                                         "1280x960"):
        reconstruct_pair(RIGS["front"], cv2.resize(left, (640, 480)), right)


def test_missing_and_unreadable_files(tmp_path, rendered):
    _, (left, right) = rendered[("front", 0.0, 0.0)]
    good = tmp_path / "left.png"
    cv2.imwrite(str(good), left)
    junk = tmp_path / "right.png"
    junk.write_bytes(b"not an image at all")
    with pytest.raises(InputError, match="does not exist"):
        reconstruct_files(RIGS["front"], tmp_path / "none.png", good)
    with pytest.raises(InputError, match="is not an image OpenCV can read"):
        reconstruct_files(RIGS["front"], good, junk)


def test_grey_image_is_refused(rendered):
    _, (left, right) = rendered[("front", 0.0, 0.0)]
    grey = cv2.cvtColor(left, cv2.COLOR_BGR2GRAY)
    with pytest.raises(InputError, match="colour image"):
        reconstruct_pair(RIGS["front"], grey, right)
