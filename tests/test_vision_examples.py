"""The example data shipped in softcath/data/vision: the paper's Fig. 15-18 poses and boards.

Each pair was rendered through the synthetic rig from the forward kinematics at
its figure's pressures (section 4.1); truth.json holds that model backbone.
Targets as in test_vision_reconstruct (0.3 mm tip, 0.5 mm backbone, 0.5 px).
"""

import json

import numpy as np
import pytest

pytest.importorskip("cv2")

from softcath.vision import (  # noqa: E402
    example_data_dir,
    load_cameras,
    polyline_distance,
    reconstruct_files,
)
from softcath.vision.calibrate import calibrate_dirs  # noqa: E402
from softcath.vision.examples import EXAMPLE_CASES, PERTURBED_CASES  # noqa: E402

DATA = example_data_dir()


@pytest.mark.parametrize("name", sorted(EXAMPLE_CASES))
def test_example_pair_reconstructs_to_its_truth(name):
    rig = load_cameras(DATA / "cameras.json")
    folder = DATA / name
    truth = json.loads((folder / "truth.json").read_text())
    assert list(truth["pressures_kpa"].values()) == list(EXAMPLE_CASES[name])
    rec = reconstruct_files(rig, folder / "left.png", folder / "right.png")
    backbone = np.array(truth["backbone_mm"]) * 1e-3
    assert np.linalg.norm(rec.tip_m - backbone[-1]) < 0.3e-3
    assert polyline_distance(rec.backbone_m, backbone).max() < 0.5e-3


def test_example_boards_calibrate_to_the_example_cameras():
    rig = load_cameras(DATA / "cameras.json")
    res = calibrate_dirs(DATA / "boards" / "left", DATA / "boards" / "right", (9, 6), 0.006)
    assert res.rms_stereo_px < 0.5
    for est, cam in ((res.rig.left, rig.left), (res.rig.right, rig.right)):
        # the first board lies in the base plane centred on the base: same base frame
        assert np.linalg.norm(est.center - cam.center) < 0.5e-3
        assert np.degrees(np.arccos((np.trace(est.R @ cam.R.T) - 1) / 2)) < 0.2


def test_example_data_is_small():
    total = sum(f.stat().st_size for f in DATA.rglob("*") if f.is_file())
    assert total < 3_000_000  # a few MB at most (the vision issue)


@pytest.mark.parametrize("name", sorted(PERTURBED_CASES))
def test_perturbed_pair_shows_the_models_error(name):
    from softcath import PAPER_PROTOTYPE
    from softcath.vision.compare import compare_pose

    rig = load_cameras(DATA / "cameras.json")
    folder = DATA / name
    truth = json.loads((folder / "truth.json").read_text())
    kpa, scale = PERTURBED_CASES[name]
    assert list(truth["pressures_kpa"].values()) == list(kpa)
    assert truth["device"]["scaled_fields"] == scale
    rec = reconstruct_files(rig, folder / "left.png", folder / "right.png")
    backbone = np.array(truth["backbone_mm"]) * 1e-3
    assert np.linalg.norm(rec.tip_m - backbone[-1]) < 0.3e-3  # the pipeline still measures well
    comp = compare_pose(PAPER_PROTOTYPE, np.array(kpa) * 1e3, rec)
    # The nominal model is off by what the device differs: the tip error is the distance
    # between the two forward-kinematics tips (the truth and the nominal), to the
    # pipeline's 0.3 mm, and it is millimetres, not the hundredths of the cases above.
    assert comp.tip_error_m == pytest.approx(np.linalg.norm(backbone[-1] - comp.model_tip_m),
                                           abs=0.3e-3)
    assert comp.tip_error_m > 3e-3
