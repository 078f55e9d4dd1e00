"""The real-time tip tracker against the renderer's ground truth (softcath.vision.track)."""

from __future__ import annotations

import numpy as np
import pytest

from softcath import PAPER_PROTOTYPE
from softcath.kinematics import solve_pose
from softcath.sim.device import endoscope_camera, stereo_cameras
from softcath.vision.render import Scene, degrade, render_view
from softcath.vision.track import TipTracker, front_view_tip, stereo_tip

# poses across the workspace: one and two muscles, up to the maximum pressure
PRESSURES_KPA = [(0, 0, 0), (827, 0, 0), (0, 827, 0), (0, 0, 827), (689.4, 827, 0),
                 (400, 0, 600), (0, 300, 500), (200, 0, 0)]


def _poses():
    return [solve_pose(PAPER_PROTOTYPE, np.array(p) * 1e3) for p in PRESSURES_KPA]


def _image(cam, backbone, scene, noise, blur, seed):
    img = render_view(cam, backbone, scene, supersample=3)
    return degrade(img, noise_sigma=noise, blur_sigma_px=blur, seed=seed) if noise or blur \
        else img


# the vision tests' noise level (docs/vision.md: sigma 5 levels, 1 px blur)
@pytest.mark.parametrize("noise, blur", [(0.0, 0.0), (5.0, 1.0)])
def test_endoscope_tracker_finds_the_rendered_tip(noise, blur):
    cam = endoscope_camera()
    scene = Scene(tube=False)
    for k, pose in enumerate(_poses()):
        tracker = TipTracker(cam, scene.marker_radius)
        obs = tracker.update(_image(cam, pose.backbone_m, scene, noise, blur, k))
        assert obs is not None and obs.mode == "detect"
        # the ray points at the ball's centre: at the true height it lands on the true tip,
        # within half the closed loop's 0.3 mm error target (the rest is the controller's)
        xy = front_view_tip(obs, cam, float(pose.tip_m[2]))
        assert np.linalg.norm(xy - pose.tip_m[:2]) < 0.15e-3, (PRESSURES_KPA[k], xy, pose.tip_m)
        # and its image point is the projection of the true tip (a pixel is 0.3-0.4 mm there)
        assert np.linalg.norm(obs.uv_px - cam.project(pose.tip_m)) < 0.5
        # the monocular range from the ball's apparent size is coarse but honest
        assert abs(obs.range_m - np.linalg.norm(pose.tip_m)) < 2e-3
        # a second frame is tracked in the window, with the same answer
        obs2 = tracker.update(_image(cam, pose.backbone_m, scene, noise, blur, 100 + k))
        assert obs2 is not None and obs2.mode == "track"
        assert np.linalg.norm(front_view_tip(obs2, cam, float(pose.tip_m[2])) - xy) < 0.05e-3


def test_front_view_tip_with_a_height_function():
    cam = endoscope_camera()
    pose = solve_pose(PAPER_PROTOTYPE, [700e3, 0, 300e3])
    obs = TipTracker(cam).update(render_view(cam, pose.backbone_m, Scene(tube=False)))
    calls = []

    def height(xy):
        calls.append(xy)
        return float(pose.tip_m[2])

    xy = front_view_tip(obs, cam, height)
    assert np.linalg.norm(xy - pose.tip_m[:2]) < 0.15e-3
    assert len(calls) >= 2


def test_stereo_tracker_triangulates_the_tip():
    rig = stereo_cameras()
    scene = Scene()
    for pose in _poses()[1:5]:
        obs = []
        for k, cam in enumerate((rig.left, rig.right)):
            obs.append(TipTracker(cam).update(_image(cam, pose.backbone_m, scene, 5.0, 1.0, k)))
        assert all(o is not None for o in obs)
        tip = stereo_tip(rig, obs[0], obs[1])
        # the tube in front of part of the ball is left out of the outline; the bound is
        # docs/vision.md's target for the tip of a full reconstruction, 0.3 mm
        assert np.linalg.norm(tip - pose.tip_m) < 0.3e-3, (tip, pose.tip_m)


def test_a_hidden_mark_is_lost_not_guessed_and_found_again():
    cam = endoscope_camera()
    pose = solve_pose(PAPER_PROTOTYPE, [500e3, 0, 0])
    seen = render_view(cam, pose.backbone_m, Scene(tube=False))
    hidden = render_view(cam, pose.backbone_m, Scene(tube=False, marker=False))
    tracker = TipTracker(cam)
    assert tracker.update(seen) is not None
    assert tracker.update(degrade(hidden, noise_sigma=5.0, seed=1)) is None
    assert tracker.update(hidden) is None
    assert tracker.lost_frames == 2
    back = tracker.update(seen)
    assert back is not None and back.mode == "detect" and tracker.lost_frames == 0
    # half the mark covered (a dark object in front of it): lost, not a shifted centre
    covered = seen.copy()
    u = int(round(back.uv_px[0]))
    covered[:, u:] = hidden[:, u:]
    assert tracker.update(covered) is None


def test_tracker_refuses_wrong_images():
    from softcath.errors import InputError

    tracker = TipTracker(endoscope_camera())
    with pytest.raises(InputError):
        tracker.update(np.zeros((10, 10, 3), np.uint8))
    with pytest.raises(InputError):
        tracker.update(np.zeros((240, 320), np.uint8))
