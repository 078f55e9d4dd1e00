"""Stereo calibration from chessboard pairs, with the base frame fixed by a board at the base.

The paper's reconstruction (section 4.1, after Hartley & Zisserman) needs
calibrated cameras; it does not say how they were calibrated. softcath uses
OpenCV's chessboard calibration (Zhang's method): each camera's intrinsics
and distortion from its views of the board (:func:`cv2.calibrateCameraExtended`),
then the right camera's pose relative to the left with the intrinsics held
(:func:`cv2.stereoCalibrateExtended`).

**The base frame.** The camera file refers both cameras to the end-effector's
base frame (docs/architecture.md: base at the origin, z along the un-actuated axis). One
of the pairs (``base_pair``) shows the board lying in the base plane, printed
side toward the cameras. From it:

- z is the board's normal pointing toward the cameras (along the end-effector
  when it stands on the board's plane, as the cameras see it from its tip side);
- x is the board's long side (the direction of its ``cols`` corners), pointing
  to the right in the left image; y = z cross x;
- the origin is the board's centre plus ``base_offset`` (m, in those axes):
  where the end-effector's base sits relative to the board's centre.

Corner order is made the same in every image by that rule (OpenCV may return
a board's corners from either end): hold the board with its long side roughly
left-right in both cameras.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from scipy.optimize import least_squares

from ..errors import InputError
from ..units import MM
from .camera import Camera, StereoRig
from .reconstruct import load_image

__all__ = ["CalibrationResult", "find_board", "calibrate_stereo", "calibrate_dirs",
           "list_images", "IMAGE_SUFFIXES"]

#: File endings read as images when a folder is given.
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")


@dataclass(frozen=True)
class CalibrationResult:
    """A calibrated rig and how well it fits. Pixels for errors, metres for lengths.

    Attributes:
        rig: the two cameras referred to the base frame.
        rms_left_px, rms_right_px: RMS reprojection error of each camera's own fit.
        rms_stereo_px: RMS reprojection error of the joint stereo fit.
        per_pair_px: (n, 2) RMS error of each pair in the stereo fit (left, right).
        base_rms_px: RMS reprojection error of the base board in both views.
        pairs: names of the image pairs, in the order used.
        pattern: inner corners (columns, rows); square_m: side of a square (m).
        base_pair: index of the pair that fixed the base frame.
        base_offset_m: position (m) of the base relative to that board's centre.
        converged: the base-board pose refinement met its tolerance.
    """

    rig: StereoRig
    rms_left_px: float
    rms_right_px: float
    rms_stereo_px: float
    per_pair_px: np.ndarray
    base_rms_px: float
    pairs: tuple[str, ...]
    pattern: tuple[int, int]
    square_m: float
    base_pair: int
    base_offset_m: np.ndarray
    converged: bool

    def summary(self) -> dict:
        """The figures the camera file records under ``calibration`` (mm, px)."""
        return {
            "pattern": list(self.pattern),
            "square_mm": self.square_m / MM,
            "pairs": list(self.pairs),
            "rms_left_px": self.rms_left_px,
            "rms_right_px": self.rms_right_px,
            "rms_stereo_px": self.rms_stereo_px,
            "per_pair_px": self.per_pair_px.tolist(),
            "base_pair": self.pairs[self.base_pair],
            "base_offset_mm": (self.base_offset_m / MM).tolist(),
            "base_rms_px": self.base_rms_px,
            "baseline_mm": self.rig.baseline / MM,
        }


def _object_points(pattern: tuple[int, int], square: float) -> np.ndarray:
    cols, rows = pattern
    grid = np.mgrid[0:cols, 0:rows].T.reshape(-1, 2) * square
    return np.hstack([grid, np.zeros((len(grid), 1))]).astype(np.float32)


def find_board(image, pattern: tuple[int, int], name: str = "image") -> np.ndarray:
    """Sub-pixel inner corners (cols*rows, 2) of a chessboard, in a view-independent order.

    Raises :class:`InputError` naming the image when no board of that size is
    found. The order is reversed when needed so that the first row runs to the
    right in the image (see the module docstring).
    """
    img = np.asarray(image)
    gray = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY) if img.ndim == 3 else img
    # The classic detector refined by cornerSubPix is as accurate as the
    # sector-based one on sharp boards (about 0.05 px on the synthetic rig) and
    # fifty times faster; the sector-based one is the fallback for hard images.
    found, corners = cv2.findChessboardCorners(
        gray, pattern, flags=cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
        | cv2.CALIB_CB_FAST_CHECK)
    if found:
        c = corners.reshape(-1, 2)
        # The refinement window must stay inside one square.
        spacing = float(np.min(np.linalg.norm(np.diff(c[: pattern[0]], axis=0), axis=1)))
        win = int(np.clip(0.3 * spacing, 3, 11))
        corners = cv2.cornerSubPix(gray, corners, (win, win), (-1, -1), (
            cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 100, 1e-5))
    else:
        flags = cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_ACCURACY
        found, corners = cv2.findChessboardCornersSB(gray, pattern, flags=flags)
    if not found:
        raise InputError(f"no {pattern[0]}x{pattern[1]} chessboard (inner corners) found in "
                         f"{name}")
    c = corners.reshape(-1, 2).astype(np.float64)
    cols = pattern[0]
    if c[cols - 1, 0] - c[0, 0] < 0:
        c = c[::-1].copy()
    return c


def _pose_rms(K, dist, obj, img, rvec, tvec) -> float:
    proj, _ = cv2.projectPoints(obj, rvec, tvec, K, dist)
    return float(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - img) ** 2, axis=1))))


def calibrate_stereo(left_images: Sequence, right_images: Sequence,
                     pattern: tuple[int, int] = (9, 6), square: float = 0.010, *,
                     base_pair: int = 0, base_offset=(0.0, 0.0, 0.0),
                     names: Sequence[str] | None = None, fix_k3: bool = True
                     ) -> CalibrationResult:
    """Calibrate two cameras from chessboard image pairs and refer them to the base frame.

    ``left_images``/``right_images``: 8-bit images (arrays), one pair per
    index. ``pattern``: inner corners (columns, rows); ``square``: side (m).
    ``base_pair``: the pair showing the board in the base plane (module
    docstring). ``fix_k3``: keep the sixth-order radial term at zero, which
    few views cannot determine.
    """
    cols, rows = (int(v) for v in pattern)
    if cols < 2 or rows < 2 or cols == rows:
        raise InputError(f"board must have at least 2x2 inner corners and differ in its two "
                         f"sides (its orientation is read from the long side), got "
                         f"{cols}x{rows}")
    pattern = (cols, rows)
    if not (np.isfinite(square) and square > 0):
        raise InputError(f"square size must be a positive number of mm, got {square / MM:g}")
    n = len(left_images)
    if n != len(right_images):
        raise InputError(f"{n} left images but {len(right_images)} right images: calibration "
                         f"needs pairs")
    if n < 3:
        raise InputError(f"calibration needs at least 3 image pairs (8 or more recommended), "
                         f"got {n}")
    names = list(names) if names is not None else [f"pair {k}" for k in range(n)]
    if not 0 <= base_pair < n:
        raise InputError(f"base pair {base_pair} out of range; there are {n} pairs (0 to "
                         f"{n - 1})")
    offset = np.asarray(base_offset, dtype=float).reshape(-1)
    if offset.shape != (3,) or not np.all(np.isfinite(offset)):
        raise InputError(f"base offset must be 3 finite numbers of mm, got "
                         f"{(offset / MM).tolist()}")
    sizes = set()
    img_l, img_r = [], []
    for k in range(n):
        for side, images, store in (("left", left_images, img_l),
                                    ("right", right_images, img_r)):
            img = np.asarray(images[k])
            sizes.add((img.shape[1], img.shape[0]))
            if len(sizes) > 1:
                raise InputError(f"{side} image of {names[k]} is {img.shape[1]}x{img.shape[0]} "
                                 f"px, unlike the others ({sorted(sizes)[0][0]}x"
                                 f"{sorted(sizes)[0][1]} px): one camera, one image size")
            store.append(find_board(img, pattern, f"the {side} image of {names[k]}"))
    size = sizes.pop()
    obj = _object_points(pattern, square)
    objs = [obj] * n
    flags = cv2.CALIB_FIX_K3 if fix_k3 else 0
    rms_l, K1, d1, rv1, tv1, *_ = cv2.calibrateCameraExtended(
        objs, [c.astype(np.float32) for c in img_l], size, None, None, flags=flags)
    rms_r, K2, d2, *_ = cv2.calibrateCameraExtended(
        objs, [c.astype(np.float32) for c in img_r], size, None, None, flags=flags)
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-12)
    out = cv2.stereoCalibrateExtended(
        objs, [c.astype(np.float32) for c in img_l], [c.astype(np.float32) for c in img_r],
        K1, d1, K2, d2, size, None, None, flags=cv2.CALIB_FIX_INTRINSIC, criteria=criteria)
    rms_s, R_s, T_s, per_view = out[0], out[5], out[6].ravel(), out[-1]

    # The base board's pose in the left camera, refined on both views at once.
    b = base_pair
    ok, rvec, tvec = cv2.solvePnP(obj, img_l[b], K1, d1, flags=cv2.SOLVEPNP_ITERATIVE)
    if not ok:
        raise InputError(f"could not find the base board's pose in {names[b]}")

    def residuals(x):
        R_bl = cv2.Rodrigues(x[:3])[0]
        t_bl = x[3:]
        rv_r = cv2.Rodrigues(R_s @ R_bl)[0]
        pl, _ = cv2.projectPoints(obj, x[:3], t_bl, K1, d1)
        pr, _ = cv2.projectPoints(obj, rv_r, R_s @ t_bl + T_s, K2, d2)
        return np.concatenate([(pl.reshape(-1, 2) - img_l[b]).ravel(),
                               (pr.reshape(-1, 2) - img_r[b]).ravel()])

    fit = least_squares(residuals, np.concatenate([rvec.ravel(), tvec.ravel()]),
                        method="lm", xtol=1e-12, ftol=1e-12)
    base_rms = float(np.sqrt(np.mean(fit.fun.reshape(-1, 2) ** 2) * 2))
    R_bl = cv2.Rodrigues(fit.x[:3])[0]
    t_bl = fit.x[3:]
    # Base axes in board coordinates: x along the board, z the normal toward the cameras.
    cam_in_board = -R_bl.T @ t_bl
    sgn = 1.0 if cam_in_board[2] > 0 else -1.0
    M = np.diag([1.0, sgn, sgn])
    center = np.array([(cols - 1) * square / 2, (rows - 1) * square / 2, 0.0])
    R_left = R_bl @ M
    t_left = R_bl @ (center + M @ offset) + t_bl
    R_right = R_s @ R_left
    t_right = R_s @ t_left + T_s
    left = Camera(K=K1, dist=d1.ravel(), R=R_left, t=t_left, image_size=size, name="left")
    right = Camera(K=K2, dist=d2.ravel(), R=R_right, t=t_right, image_size=size, name="right")
    result = CalibrationResult(
        rig=StereoRig(left, right), rms_left_px=float(rms_l), rms_right_px=float(rms_r),
        rms_stereo_px=float(rms_s), per_pair_px=np.asarray(per_view, dtype=float).reshape(n, 2),
        base_rms_px=base_rms, pairs=tuple(names), pattern=pattern, square_m=float(square),
        base_pair=b, base_offset_m=offset, converged=bool(fit.success))
    rig = StereoRig(left, right, info={"calibration": result.summary()})
    return CalibrationResult(**{**result.__dict__, "rig": rig})


def list_images(folder: str | Path, side: str) -> list[Path]:
    """The image files in ``folder``, sorted by name, with a clear error when there are none."""
    p = Path(folder)
    if not p.is_dir():
        raise InputError(f"{side} image folder {str(p)!r} does not exist")
    files = sorted(f for f in p.iterdir() if f.suffix.lower() in IMAGE_SUFFIXES)
    if not files:
        raise InputError(f"no images ({', '.join(IMAGE_SUFFIXES)}) in the {side} folder "
                         f"{str(p)!r}")
    return files


def calibrate_dirs(left_dir: str | Path, right_dir: str | Path,
                   pattern: tuple[int, int] = (9, 6), square: float = 0.010, *,
                   base_pair: int | str = 0, base_offset=(0.0, 0.0, 0.0),
                   fix_k3: bool = True) -> CalibrationResult:
    """:func:`calibrate_stereo` on two folders of images, paired in name order.

    ``base_pair`` is an index into that order or a file name (with or without
    its ending) from the left folder.
    """
    lefts, rights = list_images(left_dir, "left"), list_images(right_dir, "right")
    if len(lefts) != len(rights):
        raise InputError(f"{len(lefts)} images in the left folder but {len(rights)} in the "
                         f"right one: calibration pairs them in name order")
    names = [f"{a.name}/{b.name}" for a, b in zip(lefts, rights, strict=True)]
    if isinstance(base_pair, str) and not base_pair.isdigit():
        stems = [f.stem for f in lefts]
        fnames = [f.name for f in lefts]
        if base_pair in fnames:
            index = fnames.index(base_pair)
        elif base_pair in stems:
            index = stems.index(base_pair)
        else:
            raise InputError(f"base pair {base_pair!r} is not an image of the left folder")
    else:
        index = int(base_pair)
    imgs_l = [load_image(f, "left") for f in lefts]
    imgs_r = [load_image(f, "right") for f in rights]
    return calibrate_stereo(imgs_l, imgs_r, pattern, square, base_pair=index,
                            base_offset=base_offset, names=names, fix_k3=fix_k3)
