"""Real-time tracking of the tip mark: an image point, a ray, and the front-view tip.

:class:`TipTracker` finds the red ball at the tip (docs/vision.md, "The
end-effector") in one camera's frames:

* **detect** (start, or after a loss): the whole image's redness
  ``R - max(G, B)`` thresholded at :attr:`TrackerSettings.min_redness`
  levels, the largest connected region;
* **track** (every later frame): only a window around the predicted mark
  (the last position plus the last motion), a few times the mark's radius.

Either way the mark's outline is measured to sub-pixel on ``rays``
radial profiles (bilinear samples of the smoothed redness), and only where
the outside is dark background: where the tube passes in front of the ball
the outline is the tube's, not the ball's. On each profile the outline is
where a model of a blurred edge fits (:func:`fit_edges`): a step from the
background up to the ball whose inside may slope, because a shaded ball is
not equally bright up to its rim. (The crossing of the level halfway between
the ball a few pixels inside and the background, which this replaces, put the
outline of a ball lit from one side outward on its lit side, where the rim is
brighter than its inside: about 0.13 px, a nearly constant (-0.02, -0.04) mm
in the endoscope's front view under the synthetic lamp.) Pixel coordinates
are OpenCV's: pixel (i, j)'s centre is at (u, v) = (i, j), as in the region
centroids and ``cv2.remap``'s samples here, and as the renderer casts its rays
(:mod:`softcath.vision.render`) - with no offset between the two, an evenly lit
mark is found within 0.03 px. The outline's pixels become
rays; the rays that graze a ball of radius rho at distance D form a right
circular cone of half-angle beta = asin(rho / D) around the direction of its
centre c, so ``d_k . c = cos(beta)`` for every outline ray ``d_k`` - linear in
``w = c / cos(beta)`` and solved by least squares. This gives the direction
of the ball's centre exactly under perspective (the centroid of the imaged
disc is not the image of the centre: an off-axis ball images as an ellipse
whose centre lies farther out) and, from beta, a range.

A mark that is not there, or is partly hidden (its area fell by more than
:attr:`TrackerSettings.max_area_drop` from the last frame, too few outline
points against the background, or the cone fits them badly) is reported as
lost (``None``), never guessed.

:func:`front_view_tip` turns the ray into the front-view point (x, y) of the
inverse kinematics (section 5.1) at a tip height z the caller supplies (the
model's, :mod:`softcath.control.servo`); :func:`stereo_tip` triangulates two
cameras' rays into the 3-D tip.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np
from scipy.special import ndtr

from ..errors import InputError
from ..units import MM
from .camera import Camera, StereoRig

__all__ = ["TrackerSettings", "MarkerObservation", "TipTracker", "front_view_tip",
           "ray_at_height", "stereo_tip", "fit_edges"]


@dataclass(frozen=True)
class TrackerSettings:
    """Tuning of :class:`TipTracker` (pixels and 8-bit levels)."""

    #: redness R - max(G, B) a pixel needs to belong to the mark (docs/vision.md: 50)
    min_redness: float = 50.0
    #: smallest mark worth tracking, pixels of area
    min_area_px: float = 30.0
    #: the tracking window's half-size, in mark radii (plus the last motion)
    window_radii: float = 2.0
    #: radial profiles measured around the outline
    rays: int = 48
    #: a mark whose area falls below this share of the last one is lost (hidden)
    max_area_drop: float = 0.5
    #: outline points against the background needed (of ``rays``)
    min_outline_share: float = 0.5
    #: largest RMS misfit of the outline to the cone, pixels
    max_fit_px: float = 1.0
    #: Gaussian smoothing of the redness before the profiles, pixels
    smooth_px: float = 0.8


@dataclass(frozen=True)
class MarkerObservation:
    """The mark in one frame.

    Attributes:
        uv_px: image point of the ball's centre (px), the projection of ``ray``.
        ray: unit direction (3,) from the camera centre to the ball's centre, base frame.
        half_angle_rad: beta, the half-angle the ball subtends.
        range_m: distance from the camera centre to the ball's centre,
            ``marker_radius / sin(beta)`` (monocular; coarse).
        radius_px: the imaged mark's radius (px, from its area).
        area_px: the mark's area (px).
        outline_points: outline points used in the fit.
        fit_px: RMS misfit of the outline to the cone (px).
        mode: ``"detect"`` (whole image) or ``"track"`` (window).
    """

    uv_px: np.ndarray
    ray: np.ndarray
    half_angle_rad: float
    range_m: float
    radius_px: float
    area_px: float
    outline_points: int
    fit_px: float
    mode: str

    def point_m(self, camera: Camera) -> np.ndarray:
        """The ball's centre from this frame alone (camera centre + range along the ray)."""
        return camera.center + self.range_m * self.ray


def _redness(bgr: np.ndarray) -> np.ndarray:
    b, g, r = cv2.split(bgr)
    return cv2.subtract(r, cv2.max(g, b))  # uint8, saturating at 0


class TipTracker:
    """Finds and follows the tip mark in one camera's images.

    Args:
        camera: the calibrated camera the images come from.
        marker_radius_m: the ball's radius (the synthetic rig's 4.8 mm).
        settings: :class:`TrackerSettings`.

    :meth:`update` takes a frame and returns a :class:`MarkerObservation` or
    None (lost). :attr:`lost_frames` counts the frames since the last good one.
    """

    def __init__(self, camera: Camera, marker_radius_m: float = 4.8e-3,
                 settings: TrackerSettings | None = None) -> None:
        if not (math.isfinite(marker_radius_m) and marker_radius_m > 0):
            raise InputError(f"marker radius {marker_radius_m / MM:g} mm must be > 0")
        self.camera = camera
        self.marker_radius_m = float(marker_radius_m)
        self.settings = settings or TrackerSettings()
        self.last: MarkerObservation | None = None
        self._velocity = np.zeros(2)
        self.lost_frames = 0
        n = self.settings.rays
        ang = np.arange(n) * (2 * np.pi / n)
        self._dirs = np.stack([np.cos(ang), np.sin(ang)], axis=1)

    def reset(self) -> None:
        """Forget the mark: the next frame is searched whole."""
        self.last = None
        self._velocity[:] = 0.0

    def predicted_uv(self) -> np.ndarray | None:
        return None if self.last is None else self.last.uv_px + self._velocity

    def update(self, image: np.ndarray) -> MarkerObservation | None:
        """The mark in ``image`` (8-bit BGR of the camera's size), or None if it is not seen."""
        if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
            raise InputError(f"the tracker needs an 8-bit colour image, got {image.dtype} "
                             f"of shape {image.shape}")
        w, h = self.camera.image_size
        if image.shape[:2] != (h, w):
            raise InputError(f"image is {image.shape[1]}x{image.shape[0]} px; the camera "
                             f"is calibrated for {w}x{h}")
        obs = None
        if self.last is not None:
            obs = self._track(image)
            if obs is None:
                self.reset()  # lost: search the whole image from the next frame on
        else:
            obs = self._detect(image)
        if obs is None:
            self.lost_frames += 1
            return None
        if self.last is not None:
            self._velocity = obs.uv_px - self.last.uv_px
        self.last = obs
        self.lost_frames = 0
        return obs

    # ------------------------------------------------------------ stages
    def _detect(self, image: np.ndarray) -> MarkerObservation | None:
        s = self.settings
        mask = (_redness(image) > s.min_redness).astype(np.uint8)
        n, labels, stats, cents = cv2.connectedComponentsWithStats(mask, connectivity=8)
        if n <= 1:
            return None
        k = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
        area = float(stats[k, cv2.CC_STAT_AREA])
        if area < s.min_area_px:
            return None
        return self._measure(image, cents[k], math.sqrt(area / math.pi), None, "detect")

    def _track(self, image: np.ndarray) -> MarkerObservation | None:
        last = self.last
        return self._measure(image, last.uv_px + self._velocity, last.radius_px, last.area_px,
                             "track")

    def _measure(self, image, center_uv, radius_px: float, last_area: float | None,
                 mode: str, retried: bool = False) -> MarkerObservation | None:
        s = self.settings
        h, w = image.shape[:2]
        half = int(math.ceil(s.window_radii * radius_px + 4 + np.abs(self._velocity).max()))
        cu, cv_ = int(round(center_uv[0])), int(round(center_uv[1]))
        u0, u1 = max(0, cu - half), min(w, cu + half + 1)
        v0, v1 = max(0, cv_ - half), min(h, cv_ + half + 1)
        if u1 - u0 < 4 or v1 - v0 < 4:
            return None
        crop = image[v0:v1, u0:u1]
        red = _redness(crop)
        mask = (red > s.min_redness).astype(np.uint8)
        n, labels, stats, cents = cv2.connectedComponentsWithStats(mask, connectivity=8)
        if n <= 1:
            return None
        k = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
        area = float(stats[k, cv2.CC_STAT_AREA])
        if area < s.min_area_px or (last_area is not None and area < s.max_area_drop * last_area):
            return None
        x0, y0, bw, bh = stats[k, :4]
        ch, cw = crop.shape[:2]
        if x0 == 0 or y0 == 0 or x0 + bw >= cw or y0 + bh >= ch:
            at_image_edge = ((x0 == 0 and u0 == 0) or (y0 == 0 and v0 == 0)
                             or (x0 + bw >= cw and u1 == w) or (y0 + bh >= ch and v1 == h))
            if at_image_edge or retried:
                return None  # part of the mark is outside the image: not all of it is seen
            # the mark moved farther than predicted: measure again around where it is
            return self._measure(image, np.array([u0, v0]) + cents[k],
                                 2.0 * math.sqrt(area / math.pi), last_area, mode, True)
        r0 = math.sqrt(area / math.pi)
        c0 = cents[k]
        redf = red.astype(np.float32)
        if s.smooth_px > 0:
            redf = cv2.GaussianBlur(redf, (0, 0), s.smooth_px)
        value = cv2.max(cv2.max(crop[..., 0], crop[..., 1]), crop[..., 2]).astype(np.float32)
        dark_below = 0.5 * (float(np.median(value[labels == k]))
                            + float(np.median(value[labels == 0])))
        # two passes: from the visible region's centroid (off the centre where the tube
        # hides part of the ball), then from the centre the first fit found; the first
        # only places the second, whose outline is fitted to sub-pixel
        fit = None
        center, r_guess, reach = c0, r0, max(4.0, 0.4 * r0)
        for final in (False, True):
            edge = self._outline(redf, value, dark_below, center, r_guess, reach, final)
            if len(edge) < s.min_outline_share * s.rays:
                return None
            fit = self._cone(edge + np.array([u0, v0], float))
            if fit is None:
                return None
            c, beta, fit_px, uv = fit
            center = uv - np.array([u0, v0], float)
            r_guess = float(np.median(np.linalg.norm(edge - center, axis=1)))
            reach = 4.0
        if fit_px > s.max_fit_px:
            return None
        rng = self.marker_radius_m / math.sin(beta) if beta > 0 else math.inf
        return MarkerObservation(uv, c, beta, rng, r0, area, len(edge), fit_px, mode)

    def _outline(self, redf, value, dark_below: float, center, r_guess: float,
                 reach: float, fit_edge: bool = True) -> np.ndarray:
        """Sub-pixel outline points (crop pixels) on radial profiles, against dark only.

        Each profile's half-level crossing; with ``fit_edge``, refined by :func:`fit_edges`.
        """
        steps = np.arange(-reach, reach + 0.01, 0.25) + r_guess
        pts = center[None, None, :] + steps[None, :, None] * self._dirs[:, None, :]
        prof = cv2.remap(redf, pts[..., 0].astype(np.float32), pts[..., 1].astype(np.float32),
                         cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        # each profile's own half level: the ball is shaded, so its inside is not
        # equally red all round, and one level would pull the outline toward the lit side
        level = 0.5 * (prof[:, :4].mean(axis=1) + prof[:, -4:].mean(axis=1))
        above = prof > level[:, None]
        # the outermost sample above the level, followed by one below it
        last_in = np.where(above.any(axis=1),
                           above.shape[1] - 1 - np.argmax(above[:, ::-1], axis=1), -1)
        rows = np.flatnonzero((last_in >= 0) & (last_in < above.shape[1] - 1))
        j = last_in[rows]
        a, b = prof[rows, j], prof[rows, j + 1]
        frac = (a - level[rows]) / np.maximum(a - b, 1e-6)
        radius = steps[j] + frac * (steps[1] - steps[0])
        if fit_edge:
            # the crossing only starts the edge fit: its level is the ball's a few pixels
            # inside, not at the rim, which is brighter on the side a lamp lights
            radius, ok = fit_edges(prof[rows], steps, radius)
            rows, radius = rows[ok], radius[ok]
        edge = center[None, :] + radius[:, None] * self._dirs[rows]
        # keep outline points whose outside is dark background (not the tube)
        out_pts = (center[None, :] + (radius + 2.5)[:, None] * self._dirs[rows]).astype(
            np.float32)
        outside = cv2.remap(value, out_pts[None, :, 0], out_pts[None, :, 1], cv2.INTER_LINEAR,
                            borderMode=cv2.BORDER_REPLICATE)[0]
        return edge[outside < dark_below]

    def _cone(self, edge_img: np.ndarray):
        """The cone through the outline's rays: centre direction, half-angle, misfit, uv."""
        d = self.camera.rays(edge_img)
        wvec, *_ = np.linalg.lstsq(d, np.ones(len(d)), rcond=None)
        norm = float(np.linalg.norm(wvec))
        if not (norm > 1.0):
            return None
        c = wvec / norm
        beta = math.acos(min(1.0 / norm, 1.0))
        # misfit: the angular residual of each outline ray, in pixels near the axis
        resid = np.arccos(np.clip(d @ c, -1, 1)) - beta
        fit_px = float(np.sqrt(np.mean(resid**2)) * self.camera.K[0, 0])
        uv = np.asarray(self.camera.project(self.camera.center + 0.05 * c), float)
        return c, beta, fit_px, uv


#: the edge fit's reach either side of the first estimate, pixels: the blurred step
#: (sigma about 1-1.5 px with the camera's blur and the tracker's smoothing) and a few
#: pixels of the ball's inside, near enough the rim for its slope to be nearly straight
_EDGE_HALF_PX = 3.0


def fit_edges(profiles, steps, start, *, sigma_px: float = 1.0, iterations: int = 4
              ) -> tuple[np.ndarray, np.ndarray]:
    """Sub-pixel positions of an edge on each of several profiles, and which fits held.

    ``profiles`` (k, n) are values at radii ``steps`` (n,) px, bright inside and
    dark outside; ``start`` (k,) is a first estimate of each edge. Each profile
    is fitted (Gauss-Newton, damped) near its start with the image of an edge
    at radius R blurred by a Gaussian of sigma s: the background b outside, and
    A + g (r - R) inside (A at the edge, sloping by g per pixel),

        f(r) = b (1 - F(x)) + A F(x) + g ((r - R) F(x) - s phi(x)),   x = (R - r) / s,

    (F and phi the normal distribution and density; the convolution of that
    profile with the blur, in closed form). The slope g is why: a ball lit from one side is
    brighter or darker at its rim than a few pixels inside, and the crossing of
    a level halfway between those moves outward where the rim is brighter.
    Returns R (k,) and a mask of the fits that converged to an edge (a step up
    from the background, within 1.5 px of the start).
    """
    prof = np.asarray(profiles, dtype=float)
    steps = np.asarray(steps, dtype=float)
    start = np.asarray(start, dtype=float)
    k = len(prof)
    if k == 0:
        return start.copy(), np.zeros(0, dtype=bool)
    # each profile's samples within _EDGE_HALF_PX of its start (steps are evenly spaced)
    ds = steps[1] - steps[0]
    half = int(round(_EDGE_HALF_PX / ds))
    first = np.clip(np.round((start - steps[0]) / ds).astype(int) - half, 0,
                    max(len(steps) - (2 * half + 1), 0))
    idx = first[:, None] + np.arange(min(2 * half + 1, len(steps)))[None, :]
    r = steps[idx]
    prof = np.take_along_axis(prof, idx, axis=1)
    inner = r < start[:, None] - 1.0
    outer = r > start[:, None] + 1.0
    b0 = (prof * outer).sum(1) / np.maximum(outer.sum(1), 1)
    a0 = (prof * inner).sum(1) / np.maximum(inner.sum(1), 1)
    th = np.stack([b0, a0, np.zeros(k), start, np.full(k, float(sigma_px))], axis=1)
    damping = 1e-6  # Marquardt's, small: A, g, R and s are strongly correlated
    J = np.empty(r.shape + (5,))
    for _ in range(iterations):
        b, A, g, R, sg = (th[:, i:i + 1] for i in range(5))
        x = (R - r) / sg
        F = ndtr(x)
        phi = np.exp(-0.5 * x * x) * (1.0 / math.sqrt(2.0 * math.pi))
        along = (r - R) * F - sg * phi
        step_h = A - b
        res = b + step_h * F + g * along - prof
        J[..., 0] = 1.0 - F
        J[..., 1] = F
        J[..., 2] = along
        J[..., 3] = step_h * phi / sg - g * F
        J[..., 4] = -x * J[..., 3] - g * (phi + x * F)
        Jt = J.transpose(0, 2, 1)
        JtJ = Jt @ J
        JtJ += np.eye(5) * (damping * JtJ.diagonal(axis1=1, axis2=2)[:, :, None] + 1e-9)
        rhs = Jt @ res[..., None]
        try:
            th -= np.linalg.solve(JtJ, rhs)[..., 0]
        except np.linalg.LinAlgError:  # a degenerate profile: least norm for all this once
            th -= (np.linalg.pinv(JtJ) @ rhs)[..., 0]
        th[:, 4] = np.clip(th[:, 4], 0.3, 4.0)
    R = th[:, 3]
    ok = np.isfinite(th).all(axis=1) & (np.abs(R - start) < 1.5) & (th[:, 1] > th[:, 0])
    return np.where(ok, R, start), ok


def front_view_tip(obs: MarkerObservation, camera: Camera,
                   height_m: float | Callable[[np.ndarray], float],
                   iterations: int = 3) -> np.ndarray:
    """The front-view tip (x, y) m where the mark's ray crosses the tip's height.

    ``height_m`` is the tip's z (m), or a function of the front-view point
    giving it (the model's tip height there); with a function the crossing
    is found by fixed-point iteration from the height at the ray's crossing
    of the camera's own depth (a few iterations: the height changes slowly
    with the point).
    """
    return ray_at_height(camera, obs.ray, height_m, obs.range_m, iterations)


def ray_at_height(camera: Camera, ray, height_m: float | Callable[[np.ndarray], float],
                  start_range_m: float, iterations: int = 3) -> np.ndarray:
    """The front-view point (x, y) m where a ray from the camera's centre crosses the tip's
    height: :func:`front_view_tip` for any ray (a clicked pixel's, ``camera.rays``).

    With ``height_m`` a function, the fixed-point iteration starts from the
    height at ``start_range_m`` along the ray.
    """
    o, d = camera.center, np.asarray(ray, float).reshape(3)
    if d[2] <= 1e-6:
        raise InputError("the ray does not go up the end-effector's axis (+z)")
    if callable(height_m):
        z = float(height_m(o[:2] + start_range_m * d[:2]))
        for _ in range(iterations):
            xy = o[:2] + d[:2] * (z - o[2]) / d[2]
            z = float(height_m(xy))
    else:
        z = float(height_m)
    return o[:2] + d[:2] * (z - o[2]) / d[2]


def stereo_tip(rig: StereoRig, left: MarkerObservation, right: MarkerObservation
               ) -> np.ndarray:
    """The 3-D tip (m, base frame): the point nearest both cameras' rays to the mark."""
    o1, d1 = rig.left.center, left.ray
    o2, d2 = rig.right.center, right.ray
    # closest points o1 + s d1, o2 + t d2 of two lines (least squares in s, t)
    A = np.stack([d1, -d2], axis=1)
    st, *_ = np.linalg.lstsq(A, o2 - o1, rcond=None)
    return 0.5 * ((o1 + st[0] * d1) + (o2 + st[1] * d2))
