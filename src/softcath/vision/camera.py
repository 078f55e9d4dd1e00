"""Pinhole cameras with OpenCV distortion, the stereo pair, and the camera file.

The paper measures the end-effector's pose with two cameras and multiple-view
geometry (section 4.1, ref. [45] Hartley & Zisserman). A :class:`Camera` holds
the intrinsics ``K`` (pixels), the distortion coefficients in OpenCV's order
(k1, k2, p1, p2[, k3[, k4, k5, k6]]) and the extrinsics ``R``, ``t`` that map
a point of the end-effector's base frame (docs/architecture.md: base at the origin, z
along the un-actuated axis) into that camera: ``x_cam = R @ x_base + t``.
Everything is SI (``t`` in metres); the camera file speaks millimetres
(``t_mm``), as every file of softcath does.

Projection goes through OpenCV (:func:`cv2.projectPoints`);
:meth:`Camera.project_reference` is the same model written out in numpy, kept
to test it against. Triangulation is OpenCV's linear (DLT) method
(:func:`cv2.triangulatePoints`, Hartley & Zisserman section 12.2);
:func:`triangulate_reference` is the same SVD written out.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from ..errors import InputError
from ..units import MM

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
    "triangulate_reference",
    "CAMERA_FILE_FORMAT",
    "ROTATION_TOLERANCE",
]

#: The ``format`` tag of a camera file written by softcath.
CAMERA_FILE_FORMAT = "softcath-cameras/1"

#: Largest |R^T R - I| entry accepted as a rotation (a file rounded to 6 digits passes).
ROTATION_TOLERANCE = 1e-5

_DIST_LENGTHS = (4, 5, 8)


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


def _check_rotation(name: str, R: np.ndarray) -> np.ndarray:
    if R.shape != (3, 3) or not np.all(np.isfinite(R)):
        raise InputError(f"{name} must be a finite 3x3 matrix, got shape {R.shape}")
    dev = float(np.max(np.abs(R.T @ R - np.eye(3))))
    det = float(np.linalg.det(R))
    if dev > ROTATION_TOLERANCE or det <= 0.0:
        raise InputError(
            f"{name} is not a rotation matrix: max |R^T R - I| = {dev:.3g} (allowed "
            f"{ROTATION_TOLERANCE:g}), det = {det:.6g} (must be +1)")
    # Re-orthonormalize what was rounded in the file, so later maths sees an exact rotation.
    u, _, vt = np.linalg.svd(R)
    return u @ vt


@dataclass(frozen=True)
class Camera:
    """One calibrated camera. SI units; see the module docstring for the conventions.

    Attributes:
        K: 3x3 intrinsic matrix (pixels), upper triangular with K[2] = (0, 0, 1).
        dist: distortion coefficients, OpenCV order, 4, 5 or 8 of them.
        R: 3x3 rotation from the base frame to the camera frame.
        t: translation (m) from the base frame to the camera frame.
        image_size: (width, height) in pixels.
        name: a label used in messages (``"left"``, ``"right"``).
    """

    K: np.ndarray
    dist: np.ndarray
    R: np.ndarray
    t: np.ndarray
    image_size: tuple[int, int]
    name: str = "camera"
    _rvec: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        n = self.name
        K = np.asarray(self.K, dtype=float)
        if K.shape != (3, 3) or not np.all(np.isfinite(K)):
            raise InputError(f"{n} camera K must be a finite 3x3 matrix, got shape {K.shape}")
        if K[0, 0] <= 0 or K[1, 1] <= 0:
            raise InputError(f"{n} camera focal lengths K[0][0] = {K[0, 0]:g} px and "
                             f"K[1][1] = {K[1, 1]:g} px must be positive")
        if np.any(np.abs(K[1:, 0]) > 0) or abs(K[2, 1]) > 0 or not np.allclose(K[2], [0, 0, 1]):
            raise InputError(f"{n} camera K must be upper triangular with last row 0 0 1, "
                             f"got {K.tolist()}")
        dist = np.asarray(self.dist, dtype=float).ravel()
        if dist.size not in _DIST_LENGTHS or not np.all(np.isfinite(dist)):
            raise InputError(f"{n} camera dist must hold 4, 5 or 8 finite coefficients "
                             f"(OpenCV order k1 k2 p1 p2 k3 k4 k5 k6), got {dist.size}")
        R = _check_rotation(f"{n} camera R", np.asarray(self.R, dtype=float))
        t = np.asarray(self.t, dtype=float).ravel()
        if t.shape != (3,) or not np.all(np.isfinite(t)):
            raise InputError(f"{n} camera t must be 3 finite numbers of mm, got {t.tolist()}")
        size = tuple(self.image_size)
        if (len(size) != 2 or not all(isinstance(v, (int, np.integer)) and not
                                      isinstance(v, bool) for v in size)
                or min(size) <= 0):
            raise InputError(f"{n} camera image_size must be [width, height] in whole "
                             f"pixels > 0, got {list(size)}")
        object.__setattr__(self, "K", _readonly(K))
        object.__setattr__(self, "dist", _readonly(dist))
        object.__setattr__(self, "R", _readonly(R))
        object.__setattr__(self, "t", _readonly(t))
        object.__setattr__(self, "image_size", (int(size[0]), int(size[1])))
        object.__setattr__(self, "_rvec", _readonly(cv2.Rodrigues(R)[0].ravel()))

    # ---------------------------------------------------------------- geometry
    @property
    def center(self) -> np.ndarray:
        """The camera's optical centre in the base frame (m): -R^T t."""
        return -self.R.T @ self.t

    @property
    def projection_matrix(self) -> np.ndarray:
        """P = K [R | t] (3x4), for undistorted pixel coordinates."""
        return self.K @ np.hstack([self.R, self.t[:, None]])

    def to_camera(self, points) -> np.ndarray:
        """Base-frame points (n, 3) or (3,) in metres into the camera frame."""
        p = np.asarray(points, dtype=float)
        return p @ self.R.T + self.t

    def project(self, points) -> np.ndarray:
        """Pixel coordinates (n, 2) of base-frame points (n, 3) in metres, with distortion.

        A single point (3,) gives (2,). Points behind the camera give NaN.
        """
        p = np.asarray(points, dtype=float)
        single = p.ndim == 1
        p = np.atleast_2d(p).reshape(-1, 3)
        uv, _ = cv2.projectPoints(p, self._rvec, self.t, self.K, self.dist)
        uv = uv.reshape(-1, 2)
        uv[self.to_camera(p)[:, 2] <= 0.0] = np.nan
        return uv[0] if single else uv

    def project_reference(self, points) -> np.ndarray:
        """:meth:`project` written out: pinhole, then OpenCV's radial-tangential model."""
        p = np.atleast_2d(np.asarray(points, dtype=float))
        xc = self.to_camera(p)
        x, y = xc[:, 0] / xc[:, 2], xc[:, 1] / xc[:, 2]
        k = np.zeros(8)
        k[: self.dist.size] = self.dist
        k1, k2, p1, p2, k3, k4, k5, k6 = k
        r2 = x * x + y * y
        radial = (1 + k1 * r2 + k2 * r2**2 + k3 * r2**3) / (1 + k4 * r2 + k5 * r2**2
                                                              + k6 * r2**3)
        xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
        yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
        K = self.K
        u = K[0, 0] * xd + K[0, 1] * yd + K[0, 2]
        v = K[1, 1] * yd + K[1, 2]
        out = np.stack([u, v], axis=1)
        out[xc[:, 2] <= 0.0] = np.nan
        return out

    def undistort_pixels(self, uv) -> np.ndarray:
        """Distorted pixels (n, 2) to the pixels an ideal pinhole camera would see."""
        uv = np.asarray(uv, dtype=np.float64).reshape(-1, 1, 2)
        if not np.any(self.dist):
            return uv.reshape(-1, 2).copy()
        criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-12)
        out = cv2.undistortPoints(uv, self.K, self.dist, None, None, self.K, criteria)
        return out.reshape(-1, 2)

    def rays(self, uv) -> np.ndarray:
        """Unit ray directions (n, 3) in the base frame through distorted pixels (n, 2)."""
        und = self.undistort_pixels(uv)
        return self.pinhole_rays(und)

    def pinhole_rays(self, und) -> np.ndarray:
        """Unit ray directions (n, 3) in the base frame through undistorted pixels (n, 2)."""
        und = np.asarray(und, dtype=float).reshape(-1, 2)
        K, R = self.K, self.R
        y = (und[:, 1] - K[1, 2]) / K[1, 1]
        x = (und[:, 0] - K[0, 2] - K[0, 1] * y) / K[0, 0]
        # camera -> base is R^T d = x R[0] + y R[1] + R[2], written out to stay fast
        d = x[:, None] * R[0] + y[:, None] * R[1] + R[2]
        d /= np.sqrt(np.einsum("ij,ij->i", d, d))[:, None]
        return d

    def replace(self, **changes: Any) -> Camera:
        vals = {"K": self.K, "dist": self.dist, "R": self.R, "t": self.t,
                "image_size": self.image_size, "name": self.name}
        vals.update(changes)
        return Camera(**vals)


@dataclass(frozen=True)
class StereoRig:
    """Two cameras looking at the end-effector, both referred to its base frame."""

    left: Camera
    right: Camera
    info: dict = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        for cam in (self.left, self.right):
            if not isinstance(cam, Camera):
                raise InputError(f"a StereoRig needs two Camera objects, got "
                                 f"{type(cam).__name__}")
        if np.linalg.norm(self.left.center - self.right.center) < 1e-6:
            raise InputError("the two cameras share one optical centre (baseline 0 mm): "
                             "depth cannot be triangulated")

    @property
    def baseline(self) -> float:
        """Distance between the optical centres (m)."""
        return float(np.linalg.norm(self.left.center - self.right.center))

    @property
    def relative(self) -> tuple[np.ndarray, np.ndarray]:
        """(R, T) taking left-camera coordinates to right-camera coordinates (T in m)."""
        R = self.right.R @ self.left.R.T
        return R, self.right.t - R @ self.left.t

    @property
    def fundamental(self) -> np.ndarray:
        """F with x_right^T F x_left = 0 for undistorted pixels (Hartley & Zisserman 9.2)."""
        R, T = self.relative
        tx = np.array([[0, -T[2], T[1]], [T[2], 0, -T[0]], [-T[1], T[0], 0]])
        F = np.linalg.inv(self.right.K).T @ tx @ R @ np.linalg.inv(self.left.K)
        return F / np.linalg.norm(F)


def look_at(eye, target, up=(0.0, 0.0, 1.0), *, focal_px: float = 1600.0,
            image_size: tuple[int, int] = (1280, 960), dist=(0.0, 0.0, 0.0, 0.0, 0.0),
            name: str = "camera") -> Camera:
    """A camera at ``eye`` (m, base frame) looking at ``target``, image up along ``up``.

    The principal point is the image centre; image x points right and y down,
    as in OpenCV.
    """
    eye, target, up = (np.asarray(v, dtype=float) for v in (eye, target, up))
    fwd = target - eye
    if np.linalg.norm(fwd) == 0:
        raise InputError("look_at: eye and target coincide")
    fwd /= np.linalg.norm(fwd)
    right = np.cross(fwd, up)
    if np.linalg.norm(right) < 1e-9:
        raise InputError("look_at: the up vector is parallel to the viewing direction")
    right /= np.linalg.norm(right)
    down = np.cross(fwd, right)
    R = np.stack([right, down, fwd])
    w, h = image_size
    K = np.array([[focal_px, 0, (w - 1) / 2], [0, focal_px, (h - 1) / 2], [0, 0, 1]])
    return Camera(K=K, dist=dist, R=R, t=-R @ eye, image_size=(w, h), name=name)


def synthetic_rig(azimuths_deg=(-45.0, 45.0), elevation_deg: float = 20.0,
                  distance: float = 0.16, target=(0.0, 0.0, 0.022), *,
                  focal_px: float = 2000.0, image_size: tuple[int, int] = (1280, 960),
                  dist=(0.0, 0.0, 0.0, 0.0, 0.0)) -> StereoRig:
    """Two cameras on a sphere around ``target`` (m), in front of the end-effector.

    Azimuth 0 looks from -y toward +y, so +x is to the right in both images;
    positive azimuth moves the camera toward +x. ``elevation_deg`` raises both
    cameras above the base plane (a board lying in that plane stays visible
    for :mod:`softcath.vision.calibrate`). With the defaults a 45 mm
    end-effector fills about a third of a 1280x960 image, and both cameras
    see the tube up to the tip for every bending direction: cameras higher
    up look down the tube's tip when it bends toward them, and the tip
    marker hides the last centimetre or two (docs/vision.md has the figures).
    """
    target = np.asarray(target, dtype=float)
    cams = []
    el = np.radians(elevation_deg)
    for name, az_deg in zip(("left", "right"), azimuths_deg, strict=True):
        az = np.radians(az_deg)
        eye = target + distance * np.array([np.cos(el) * np.sin(az), -np.cos(el) * np.cos(az),
                                            np.sin(el)])
        cams.append(look_at(eye, target, focal_px=focal_px, image_size=image_size, dist=dist,
                            name=name))
    return StereoRig(cams[0], cams[1], info={"source": "synthetic_rig",
                                             "azimuths_deg": list(azimuths_deg),
                                             "elevation_deg": elevation_deg,
                                             "distance_mm": distance / MM})


# ------------------------------------------------------------------ the file

def _camera_to_dict(cam: Camera) -> dict[str, Any]:
    return {
        "K": cam.K.tolist(),
        "dist": cam.dist.tolist(),
        "R": cam.R.tolist(),
        "t_mm": (cam.t / MM).tolist(),
        "image_size": list(cam.image_size),
    }


def rig_to_dict(rig: StereoRig) -> dict[str, Any]:
    """The camera file's content: per camera K, dist, R, t_mm, image_size."""
    out: dict[str, Any] = {
        "format": CAMERA_FILE_FORMAT,
        "frame": "x_cam = R x_base + t; base frame of the end-effector (z along its axis), mm",
        "left": _camera_to_dict(rig.left),
        "right": _camera_to_dict(rig.right),
    }
    if rig.info:
        out["info"] = rig.info
    return out


def _camera_from_dict(data: Any, name: str, where: str) -> Camera:
    if not isinstance(data, dict):
        raise InputError(f"{where}: '{name}' must be an object with K, dist, R, t_mm, "
                         f"image_size")
    required = ("K", "dist", "R", "t_mm", "image_size")
    missing = [k for k in required if k not in data]
    if missing:
        raise InputError(f"{where}: camera '{name}' lacks {', '.join(missing)}")
    unknown = sorted(set(data) - set(required))
    if unknown:
        raise InputError(f"{where}: camera '{name}' has unknown key(s) {', '.join(unknown)}; "
                         f"known: {', '.join(required)}")
    try:
        K = np.array(data["K"], dtype=float)
        dist = np.array(data["dist"], dtype=float)
        R = np.array(data["R"], dtype=float)
        t = np.array(data["t_mm"], dtype=float) * MM
    except (TypeError, ValueError):
        raise InputError(f"{where}: camera '{name}' has a non-numeric K, dist, R or t_mm"
                         ) from None
    size = data["image_size"]
    if not isinstance(size, list) or len(size) != 2:
        raise InputError(f"{where}: camera '{name}' image_size must be [width, height] px, "
                         f"got {size!r}")
    try:
        return Camera(K=K, dist=dist, R=R, t=t, image_size=tuple(size), name=name)
    except InputError as exc:
        raise InputError(f"{where}: {exc}") from None


def rig_from_dict(data: Any, where: str = "camera file") -> StereoRig:
    """Build a :class:`StereoRig` from :func:`rig_to_dict`'s layout, checking every value."""
    if not isinstance(data, dict):
        raise InputError(f"{where}: expected a JSON object with 'left' and 'right' cameras")
    fmt = data.get("format", CAMERA_FILE_FORMAT)
    if fmt != CAMERA_FILE_FORMAT:
        raise InputError(f"{where}: unknown format {fmt!r}; expected {CAMERA_FILE_FORMAT!r}")
    for side in ("left", "right"):
        if side not in data:
            raise InputError(f"{where}: no '{side}' camera")
    left = _camera_from_dict(data["left"], "left", where)
    right = _camera_from_dict(data["right"], "right", where)
    info = {k: v for k, v in data.items() if k not in ("left", "right", "format", "frame")}
    try:
        return StereoRig(left, right, info=info)
    except InputError as exc:
        raise InputError(f"{where}: {exc}") from None


def load_cameras(path: str | Path) -> StereoRig:
    """Read a camera file (JSON, mm) written by ``softcath vision calibrate``."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise InputError(f"cannot read camera file {str(path)!r}: {exc.strerror or exc}"
                         ) from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputError(f"camera file {str(path)!r} is not valid JSON: {exc.msg} at line "
                         f"{exc.lineno}") from None
    return rig_from_dict(data, where=f"camera file {str(path)!r}")


def save_cameras(rig: StereoRig, path: str | Path) -> None:
    """Write the camera file (JSON, mm)."""
    Path(path).write_text(json.dumps(rig_to_dict(rig), indent=2) + "\n")


# ------------------------------------------------------------- triangulation

def triangulate(rig: StereoRig, uv_left, uv_right) -> np.ndarray:
    """Base-frame points (n, 3) in metres from undistorted pixel pairs (n, 2) each (DLT)."""
    a = np.asarray(uv_left, dtype=float).reshape(-1, 2)
    b = np.asarray(uv_right, dtype=float).reshape(-1, 2)
    if a.shape != b.shape:
        raise InputError(f"triangulate: {len(a)} left points but {len(b)} right points")
    X = cv2.triangulatePoints(rig.left.projection_matrix, rig.right.projection_matrix,
                              a.T.copy(), b.T.copy())
    return (X[:3] / X[3]).T


def triangulate_reference(rig: StereoRig, uv_left, uv_right) -> np.ndarray:
    """:func:`triangulate` written out: the homogeneous DLT solved by SVD, one point at a time."""
    P1, P2 = rig.left.projection_matrix, rig.right.projection_matrix
    out = []
    for (u1, v1), (u2, v2) in zip(np.atleast_2d(uv_left), np.atleast_2d(uv_right),
                                  strict=True):
        A = np.stack([u1 * P1[2] - P1[0], v1 * P1[2] - P1[1],
                      u2 * P2[2] - P2[0], v2 * P2[2] - P2[1]])
        X = np.linalg.svd(A)[2][-1]
        out.append(X[:3] / X[3])
    return np.array(out)
