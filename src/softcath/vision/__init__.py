"""Stereo measurement of the end-effector's pose, and the model held against it.

The paper validates its kinematics with two cameras (section 4.1): the
backbone's 3-D curve and a tip marker, reconstructed by multiple-view
geometry, its marker pixels picked by hand. This package does it
automatically, so that a user can measure their own prototype:

- :mod:`~softcath.vision.camera`: pinhole cameras with OpenCV distortion,
  the stereo rig, the camera file (JSON, mm), triangulation.
- :mod:`~softcath.vision.calibrate`: intrinsics and stereo extrinsics from
  chessboard pairs, with the base frame fixed by a board at the base.
- :mod:`~softcath.vision.detect`: the tube and its red tip marker in one
  image, and the traced centreline.
- :mod:`~softcath.vision.reconstruct`: epipolar matching, triangulation and
  the smoothed 3-D backbone from a pair.
- :mod:`~softcath.vision.compare`: the measured pose against the model's
  (Fig. 15-18 of the paper).
- :mod:`~softcath.vision.render`: the synthetic rig, images of a known pose
  through known cameras, for tests and demos.

OpenCV (``opencv-python-headless``) is the ``vision`` extra; it is imported
only inside this package.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from ..extras import require

require("vision", "cv2", what="softcath.vision")

from .camera import (
    Camera,
    StereoRig,
    load_cameras,
    look_at,
    rig_from_dict,
    rig_to_dict,
    save_cameras,
    synthetic_rig,
    triangulate,
)
from .detect import DetectionSettings, ReconstructionError, ViewDetection, detect_view
from .geometry import constant_curvature_backbone, polyline_distance
from .reconstruct import (
    Reconstruction,
    ReconstructSettings,
    load_image,
    reconstruct_files,
    reconstruct_pair,
)
from .render import Board, Scene, degrade, render_board_view, render_pair, render_view

__all__ = [
    "Camera",
    "StereoRig",
    "look_at",
    "synthetic_rig",
    "load_cameras",
    "save_cameras",
    "rig_to_dict",
    "rig_from_dict",
    "triangulate",
    "DetectionSettings",
    "ViewDetection",
    "ReconstructionError",
    "detect_view",
    "Reconstruction",
    "ReconstructSettings",
    "reconstruct_pair",
    "reconstruct_files",
    "load_image",
    "Scene",
    "Board",
    "render_view",
    "render_pair",
    "render_board_view",
    "degrade",
    "constant_curvature_backbone",
    "polyline_distance",
    "example_data_dir",
]


def example_data_dir() -> Path:
    """The folder of the example rendered pairs and their cameras.json (package data)."""
    return Path(str(resources.files("softcath") / "data" / "vision"))
