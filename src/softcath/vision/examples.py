"""The example data shipped under ``softcath/data/vision`` and how it is made.

Four image pairs of the paper's validation cases (section 4.1), each posed by
the forward kinematics at the pressures of its figure, rendered noise-free
through the synthetic rig, with the ground truth beside them; one pair of a
device that differs from the model (:data:`PERTURBED_CASES`); and eight
chessboard pairs (the first lying in the base plane, centred on the base) to
try ``softcath vision calibrate`` on. ``python -m softcath.vision.examples DIR``
writes the same set anywhere.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from ..units import KPA, MM

__all__ = ["EXAMPLE_CASES", "PERTURBED_CASES", "write_case", "write_examples"]

#: folder name -> pressures (kPa) of R, G, B, from the paper's figures.
#: These are rendered from the model itself, so ``vision compare`` on them
#: measures the vision pipeline (a few hundredths of a mm), not the model.
EXAMPLE_CASES = {
    "fig15_R689": (689.4, 0.0, 0.0),      # Fig. 15: MPAM R at 689.4 kPa
    "fig16_G552": (0.0, 551.6, 0.0),      # Fig. 16: MPAM G at 551.6 kPa
    "fig17_RG689": (689.4, 689.4, 0.0),   # Fig. 17: R and G at 689.4 kPa
    "fig18_R413_G689": (413.0, 689.4, 0.0),  # Fig. 18: G at 689.4 kPa, R at 413 kPa
}


#: folder name -> (pressures (kPa) of R, G, B; design fields scaled, name -> factor):
#: a device that is not the model. Its muscles' silicone bladders are 30 % stiffer
#: than the design says (bladder modulus 0.455 instead of 0.35 MPa, a batch-to-batch
#: spread of cast silicone), posed at Fig. 15's pressures, so that ``vision compare``
#: of the nominal model against these images shows the error such a mismatch makes
#: (about 5 mm at the tip) where the cases above show a few hundredths of a mm.
PERTURBED_CASES = {
    "perturbed_R689_stiffer": ((689.4, 0.0, 0.0), {"muscle.bladder_modulus": 1.3}),
}


def write_case(out: Path, rig, name: str, kpa, scale: dict[str, float] | None = None
               ) -> list[Path]:
    """Render one pose folder (left.png, right.png, truth.json) under ``out``.

    ``scale`` multiplies design fields (``{"flexural_rigidity": 1.3}``, or
    ``"muscle.NAME"`` for the muscles' geometry and materials): the images are
    then of that device, and truth.json says how it differs.
    """
    import cv2

    from ..design import MUSCLE_NAMES, PAPER_PROTOTYPE
    from ..kinematics import solve_pose
    from .render import render_pair

    design = PAPER_PROTOTYPE
    for field, k in (scale or {}).items():
        part, _, attr = field.rpartition(".")
        if part == "muscle":
            muscle = design.muscle.replace(**{attr: getattr(design.muscle, attr) * k})
            design = design.replace(muscle=muscle)
        else:
            design = design.replace(**{attr: getattr(design, attr) * k})
    pose = solve_pose(design, np.array(kpa) * KPA)
    d = out / name
    d.mkdir(parents=True, exist_ok=True)
    written = []
    left, right = render_pair(rig, pose.backbone_m)
    for side, img in (("left", left), ("right", right)):
        cv2.imwrite(str(d / f"{side}.png"), img, [cv2.IMWRITE_PNG_COMPRESSION, 9])
        written.append(d / f"{side}.png")
    truth = {"units": "mm", "pressures_kpa": dict(zip(MUSCLE_NAMES, kpa, strict=True)),
             "tip_mm": (pose.tip_m / MM).tolist(),
             "backbone_mm": (pose.backbone_m / MM).tolist()}
    if scale:
        truth["device"] = {"differs_from": "the paper's prototype",
                           "scaled_fields": dict(scale)}
    (d / "truth.json").write_text(json.dumps(truth, indent=1) + "\n")
    return [*written, d / "truth.json"]


def write_examples(folder: str | Path, boards: int = 8) -> list[Path]:
    """Render the example set into ``folder``; returns the files written."""
    import cv2

    from .camera import save_cameras, synthetic_rig
    from .render import Board, base_board_pose, board_calibration_poses, render_board_view

    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    rig = synthetic_rig()
    written = [out / "cameras.json"]
    save_cameras(rig, written[0])
    for name, kpa in EXAMPLE_CASES.items():
        written += write_case(out, rig, name, kpa)
    for name, (kpa, scale) in PERTURBED_CASES.items():
        written += write_case(out, rig, name, kpa, scale)
    board = Board((9, 6), 0.006)
    poses = [base_board_pose(board)] + board_calibration_poses(rig, board, boards - 1)
    for side, cam in (("left", rig.left), ("right", rig.right)):
        folder_b = out / "boards" / side
        folder_b.mkdir(parents=True, exist_ok=True)
        for j, (R, t) in enumerate(poses):
            path = folder_b / f"{j:02d}.png"
            img = cv2.cvtColor(render_board_view(cam, board, R, t), cv2.COLOR_BGR2GRAY)
            cv2.imwrite(str(path), img, [cv2.IMWRITE_PNG_COMPRESSION, 9])
            written.append(path)
    return written


if __name__ == "__main__":  # pragma: no cover
    target = sys.argv[1] if len(sys.argv) > 1 else "vision-examples"
    files = write_examples(target)
    print(f"wrote {len(files)} files under {target}")
