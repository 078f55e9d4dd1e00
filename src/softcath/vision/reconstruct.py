"""The end-effector's 3-D backbone and tip from one stereo pair (paper, section 4.1).

The paper reconstructs "the 3D co-ordinates of the central (backbone) curve"
by multiple-view geometry (Hartley & Zisserman, its ref. [45]) and the tip
from a hand-picked marker. Here, after :func:`~softcath.vision.detect.detect_view`
has traced both images:

1. **Tip.** The two marker centres are undistorted and checked against the
   epipolar constraint x_r^T F x_l = 0 (H&Z eq. 9.1): if the right marker is
   farther than ``max_epipolar_px`` from the left marker's epipolar line, the
   views do not show the same scene through these cameras and softcath says
   so. Otherwise the pair is triangulated (DLT, H&Z section 12.2).
2. **Correspondence along the backbone.** Both traces are smoothed along
   their length and resampled. The view that sees more of the tube leads:
   each of its samples' epipolar line is intersected with the other trace;
   where several intersections exist the one at the matching fraction of the
   length is taken, and matches that run against the order along the tube,
   or cross the curve at a grazing angle, are dropped.
3. **Depth.** The matched pairs are triangulated, and :func:`solve_depths`
   finds every leading sample's depth along its ray at once: the matched
   depths (weighted by how well their crossing angle fixes them) plus a
   smoothness term that carries the depth across parts only one camera sees.
   Where the tip marker hides the tube near the tip, :func:`_arc_bridge`
   fills the gap with a circular arc.
4. **Curve.** A cubic least-squares B-spline in arc length smooths the
   points, tip included; the backbone is that spline sampled every
   ``spacing`` metres, base to tip.
5. **Check.** The curve is projected back into both images; the RMS pixel
   distance of the traced centrelines (and of the markers from the tip) is
   the reprojection error. A large one means the views disagree.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
from scipy.interpolate import make_lsq_spline

from ..errors import InputError
from .camera import StereoRig, triangulate
from .detect import DetectionSettings, ReconstructionError, ViewDetection, detect_view
from .geometry import arc_length, polyline_distance, resample_polyline

__all__ = ["Reconstruction", "ReconstructSettings", "reconstruct_pair", "reconstruct_files",
           "load_image", "match_epipolar", "solve_depths", "DepthSolution", "draw_overlay"]


@dataclass(frozen=True)
class ReconstructSettings:
    """Tolerances of the stereo step (pixels unless said), and why.

    Attributes:
        max_epipolar_px: a marker pair farther than this from its epipolar line is
            refused. The paper's hand-picked marker pixels were off by up to 4 px.
        max_reprojection_px: a curve whose RMS reprojection error exceeds this is
            refused as the views disagreeing.
        min_matched_fraction: share of left samples that must find a partner.
        min_crossing_deg: epipolar lines crossing the curve at a smaller angle are
            ill-conditioned and not used.
        spacing: distance (m) between the returned backbone points.
        knot_spacing: distance (m) between the smoothing spline's knots.
        smoothing_length: reach (m) of the smoothness that carries the depth across
            parts of the tube only one view sees (:func:`solve_depths`).
        track_spacing_px: spacing of the smoothed centreline samples that are matched.
    """

    max_epipolar_px: float = 4.0
    max_reprojection_px: float = 3.0
    min_matched_fraction: float = 0.3
    min_crossing_deg: float = 10.0
    spacing: float = 1.0e-3
    knot_spacing: float = 6.0e-3
    smoothing_length: float = 1.0e-3
    track_spacing_px: float = 4.0
    smoothing_order: int = 2
    detection: DetectionSettings = field(default_factory=DetectionSettings)


@dataclass(frozen=True)
class Reconstruction:
    """A measured pose. Lengths in metres, image quantities in pixels.

    Attributes:
        tip_m: (3,) tip marker position in the base frame.
        backbone_m: (n, 3) backbone from the base end to the tip.
        points_m: (m, 3) the triangulated centreline samples before smoothing.
        reprojection_error_px: RMS distance of the reprojected curve and tip from
            what both images show.
        tip_reprojection_error_px: RMS of the tip's reprojection in the two views.
        tip_epipolar_error_px: the right marker's distance from the left marker's
            epipolar line (and back), averaged.
        matched_fraction: share of left centreline samples matched in the right view.
        left, right: the two views' detections.
        elapsed_s: time taken from images to curve.
        converged, iterations: whether the depth solve's fixed point (the 3-D
            spacing it smooths over) settled, and in how many solves.
    """

    tip_m: np.ndarray
    backbone_m: np.ndarray
    points_m: np.ndarray
    reprojection_error_px: float
    tip_reprojection_error_px: float
    tip_epipolar_error_px: float
    matched_fraction: float
    left: ViewDetection
    right: ViewDetection
    elapsed_s: float
    converged: bool = True
    iterations: int = 0

    @property
    def length_m(self) -> float:
        """Arc length of the measured backbone (m)."""
        return float(arc_length(self.backbone_m)[-1])

    @property
    def tip_deflection_m(self) -> float:
        """Distance of the tip from the un-actuated axis z (m)."""
        return float(np.hypot(self.tip_m[0], self.tip_m[1]))

    @property
    def bending_plane_rad(self) -> float:
        """Direction of the tip's deflection from +x (rad), as the muscle angles."""
        return float(np.arctan2(self.tip_m[1], self.tip_m[0]))


def load_image(path: str | Path, name: str = "image") -> np.ndarray:
    """Read an image file as 8-bit BGR, with a clear error when that is impossible."""
    p = Path(path)
    if not p.is_file():
        raise InputError(f"{name} image {str(p)!r} does not exist")
    img = cv2.imread(str(p), cv2.IMREAD_COLOR)
    if img is None:
        raise InputError(f"{name} image {str(p)!r} is not an image OpenCV can read")
    return img


def _epipolar_distance(F: np.ndarray, xl: np.ndarray, xr: np.ndarray) -> float:
    """Symmetric distance (px) of a pair from each other's epipolar lines."""
    a = np.append(xl, 1.0)
    b = np.append(xr, 1.0)
    lr = F @ a
    ll = F.T @ b
    e = abs(float(b @ lr))
    return 0.5 * (e / np.hypot(lr[0], lr[1]) + e / np.hypot(ll[0], ll[1]))


def _longest_increasing(values: np.ndarray) -> np.ndarray:
    """Indices of a longest strictly increasing subsequence (patience sorting)."""
    import bisect

    tails: list[float] = []
    tails_idx: list[int] = []
    prev = np.full(len(values), -1)
    for i, v in enumerate(values):
        k = bisect.bisect_left(tails, v)
        if k == len(tails):
            tails.append(v)
            tails_idx.append(i)
        else:
            tails[k] = v
            tails_idx[k] = i
        prev[i] = tails_idx[k - 1] if k > 0 else -1
    out = []
    i = tails_idx[-1] if tails_idx else -1
    while i >= 0:
        out.append(i)
        i = prev[i]
    return np.array(out[::-1], dtype=int)


def match_epipolar(F: np.ndarray, left_px: np.ndarray, right_px: np.ndarray,
                   min_crossing_deg: float = 10.0, return_angles: bool = False):
    """For each left point (n, 2), where its epipolar line meets the right polyline.

    Both curves are ordered base to tip, in undistorted pixels. Returns the
    indices of the matched left points and the matched right points (k, 2),
    and with ``return_angles`` the sine of the angle at which each epipolar
    line crosses the curve (the match's depth is uncertain by 1 / sine).
    """
    n_r = len(right_px)
    hl = np.hstack([left_px, np.ones((len(left_px), 1))])
    lines = hl @ F.T                                       # (n, 3): l = F x_l
    lines /= np.hypot(lines[:, 0], lines[:, 1])[:, None]
    hr = np.hstack([right_px, np.ones((n_r, 1))])
    D = lines @ hr.T                                       # signed distances (n, n_r)
    seg = np.diff(right_px, axis=0)
    seg_len = np.linalg.norm(seg, axis=1)
    s_r = np.concatenate([[0.0], np.cumsum(seg_len)])
    s_l = arc_length(left_px)
    frac_l = s_l / s_l[-1]
    d0, d1 = D[:, :-1], D[:, 1:]
    cross = (d0 * d1 <= 0) & (d0 != d1)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(cross, d0 / (d0 - d1), np.nan)
        sin_angle = np.abs(d0 - d1) / np.where(seg_len > 0, seg_len, np.inf)[None, :]
    cross &= sin_angle >= np.sin(np.radians(min_crossing_deg))
    frac_r = np.where(cross, (s_r[:-1][None, :] + t * seg_len[None, :]) / s_r[-1], np.inf)
    best = np.argmin(np.abs(frac_r - frac_l[:, None]), axis=1)
    ok = np.isfinite(frac_r[np.arange(len(left_px)), best])
    idx = np.flatnonzero(ok)
    j = best[idx]
    tt = t[idx, j]
    pts = right_px[j] + tt[:, None] * seg[j]
    # Keep the matches in order along both curves.
    keep = _longest_increasing(frac_r[idx, j])
    if return_angles:
        return idx[keep], pts[keep], sin_angle[idx, j][keep]
    return idx[keep], pts[keep]


def _fit_curve(points: np.ndarray, knot_spacing: float, spacing: float) -> np.ndarray:
    """Cubic least-squares B-spline through ordered 3-D points, resampled evenly.

    Knots sit at quantiles of the points' arc-length parameter, so every knot
    span holds data (the Schoenberg-Whitney condition) even where the points
    are sparse.
    """
    u = arc_length(points)
    keep = np.concatenate([[True], np.diff(u) > 1e-9])
    points, u = points[keep], u[keep]
    length = u[-1]
    if len(points) < 8 or length <= 0:
        dense = points
    else:
        k = 3
        n_inner = max(0, min(int(length / knot_spacing), len(points) // 4 - k))
        inner = np.quantile(u[1:-1], np.linspace(0, 1, n_inner + 2)[1:-1])
        knots = np.concatenate([[0.0] * (k + 1), inner, [length] * (k + 1)])
        w = np.ones(len(points))
        w[[0, -1]] = 10.0  # the ends (the base section, the tip marker) are measured best
        spl = make_lsq_spline(u, points, knots, k=k, w=w)
        dense = spl(np.linspace(0, length, max(200, int(length / spacing) * 4)))
    total = arc_length(dense)[-1]
    count = max(2, int(round(total / spacing)) + 1)
    return resample_polyline(dense, count)


@dataclass(frozen=True)
class DepthSolution:
    """What :func:`solve_depths` returns: the points (n, 3) m and how the iteration went.

    ``change_m`` is the largest depth change (m) in the last iteration.
    """

    points_m: np.ndarray
    iterations: int
    change_m: float
    converged: bool


def _difference_operator(h: np.ndarray, order: int) -> tuple[np.ndarray, np.ndarray]:
    """Divided differences of the given order on nodes spaced h (n+1 nodes, n gaps).

    Returns the operator (n+1-order, n+1) and the length each row stands for.
    """
    m = len(h) + 1
    D = np.eye(m)
    widths = np.ones(m)
    spans = np.concatenate([[0.0], np.cumsum(h)])
    for k in range(1, order + 1):
        rows = D.shape[0] - 1
        # Divide the k-th difference by the span of the k+1 nodes it touches / k.
        span = (spans[k:k + rows] - spans[:rows]) / k
        D = (D[1:] - D[:-1]) / span[:, None]
        widths = span
    return D, widths


def solve_depths(center: np.ndarray, rays: np.ndarray, matched: np.ndarray,
                 depth_obs: np.ndarray, tip: np.ndarray, smoothing_length: float,
                 order: int = 2, iterations: int = 15, weights=None,
                 tolerance: float = 1e-7) -> DepthSolution:
    """Points X_i = center + lambda_i rays_i along one view's rays, smooth in 3-D.

    Minimizes sum over matched i of w_i (lambda_i - depth_obs_i)^2 plus
    mu * integral |d^order X / ds^order|^2 ds over the polyline X_0 .. X_{n-1},
    tip. The image fixes each point's ray; the rays that found no partner in
    the other view (hidden there) get their depth from the smoothness
    between their seen neighbours and the tip. The derivatives are taken
    over the 3-D arc length, which depends on the depths, so the solve is
    repeated ``iterations`` times with the spacing of the last solution.
    ``order`` 2 (the bending energy of an elastic rod) bridged unseen parts
    best on the synthetic rig: with the spacing iterated, over half of a
    1 rad arc left unmatched it misses by 0.3 mm where order 3 misses by
    0.7 mm. ``weights`` (default 1) down-weight ill-conditioned matches.
    mu = l^(2 order) rho, with l the smoothing length (m) and rho the
    (weighted) matched points per metre, sets how far the smoothing reaches.
    The fixed point has converged when no depth moves by more than
    ``tolerance`` (m) from one solve to the next.
    """
    n = len(rays)
    w = np.ones(len(matched)) if weights is None else np.asarray(weights, dtype=float)
    data_a = np.zeros((len(matched), n))
    data_a[np.arange(len(matched)), matched] = np.sqrt(w)
    # The spacing the derivatives are taken over is the 3-D arc length, which
    # depends on the depths being solved for: start from a constant depth and
    # re-solve with the spacing of the last solution (a fixed point in a few steps).
    lam = np.full(n, float(np.median(depth_obs)))
    change = np.inf
    done = 0
    for _ in range(iterations):
        done += 1
        previous = lam
        approx = np.vstack([center + lam[:, None] * rays, tip])
        h = np.maximum(np.linalg.norm(np.diff(approx, axis=0), axis=1), 1e-7)
        span = float(np.sum(h[matched[:-1]])) if len(matched) > 1 else float(h.sum())
        rho = float(np.sum(w)) / max(span, 1e-6)
        mu = smoothing_length ** (2 * order) * rho
        D, widths = _difference_operator(h, order)
        D = D * np.sqrt(mu * widths)[:, None]
        # D X with X_j = center + lambda_j d_j (j < n) and X_n = tip, per coordinate.
        pen_a = (D[:, None, :n] * rays.T[None, :, :]).reshape(-1, n)
        pen_b = -(D[:, :n].sum(axis=1)[:, None] * center[None, :]
                  + D[:, n:n + 1] * tip[None, :])
        # Normal equations: the system is banded and small; solve is far cheaper
        # than an SVD, which stands in only if the equations are singular.
        N = pen_a.T @ pen_a
        np.add.at(N, (matched, matched), w)
        rhs = pen_a.T @ pen_b.reshape(-1)
        np.add.at(rhs, matched, w * depth_obs)
        try:
            lam = np.linalg.solve(N, rhs)
        except np.linalg.LinAlgError:
            A = np.vstack([data_a, pen_a])
            B = np.concatenate([np.sqrt(w) * depth_obs, pen_b.reshape(-1)])
            lam = np.linalg.lstsq(A, B, rcond=None)[0]
        change = float(np.max(np.abs(lam - previous)))
        if change < tolerance:
            break
    return DepthSolution(points_m=center + lam[:, None] * rays, iterations=done,
                         change_m=change, converged=change < tolerance)


def _arc_bridge(curve: np.ndarray, tip: np.ndarray, spacing: float,
                tangent_span: float = 3.0e-3) -> np.ndarray:
    """Points on the circular arc from the curve's last point, along its tangent, to the tip.

    Near the tip the marker ball hides the tube from a camera the tip bends
    toward, so the traced curve can stop several millimetres short of the
    tip. A spline would cut that corner by the sagitta of the chord; so the
    gap is filled with the circular arc that leaves the last seen point
    along the curve's tangent and ends at the tip. This is an assumption,
    not a measurement: it is exact for a constant-curvature bend (the shape
    of the paper's printed eq. 11-13, where every segment turns by the same
    angle), while the reference model eq. (10) bends less toward the tip;
    on the Fig. 17 pose seen from cameras at +-25 deg and 30 deg up, with
    13 mm of tube hidden, it leaves 0.5 mm (a spline: 0.63 mm). A gap
    shorter than two ``spacing`` gets nothing.
    """
    end = curve[-1]
    chord = tip - end
    length = float(np.linalg.norm(chord))
    if length < 2.0 * spacing or len(curve) < 4:
        return np.zeros((0, 3))
    s = arc_length(curve)
    near = s >= s[-1] - tangent_span
    if near.sum() < 3:
        near = np.arange(len(curve)) >= len(curve) - 3
    # Tangent at the end: derivative of a quadratic fitted over the last few mm.
    u = s[near] - s[-1]
    T = np.array([np.polyfit(u, curve[near, k], 2)[1] for k in range(3)])
    T /= np.linalg.norm(T)
    c = chord / length
    phi = float(np.arccos(np.clip(T @ c, -1.0, 1.0)))    # half the arc's turning
    count = int(np.ceil(length / spacing))
    if phi < 1e-6:
        return end + np.outer(np.arange(1, count) / count, chord)
    N = c - (c @ T) * T
    N /= np.linalg.norm(N)
    radius = length / (2.0 * np.sin(phi))
    theta = 2.0 * phi * np.arange(1, count) / count
    return end + radius * (np.sin(theta)[:, None] * T + (1.0 - np.cos(theta))[:, None] * N)


def reconstruct_pair(rig: StereoRig, left_image, right_image,
                     settings: ReconstructSettings | None = None) -> Reconstruction:
    """Measure the backbone and tip from a left and a right image (8-bit BGR arrays)."""
    s = settings or ReconstructSettings()
    t0 = time.perf_counter()
    for cam, img in ((rig.left, left_image), (rig.right, right_image)):
        img = np.asarray(img)
        if img.ndim < 2:
            raise InputError(f"the {cam.name} image is not an image (shape {img.shape})")
        h, w = img.shape[:2]
        if (w, h) != cam.image_size:
            raise InputError(
                f"the {cam.name} image is {w}x{h} px but the {cam.name} camera was calibrated "
                f"at {cam.image_size[0]}x{cam.image_size[1]} px")
    dl = detect_view(left_image, s.detection, "left")
    dr = detect_view(right_image, s.detection, "right")
    F = rig.fundamental
    ml = rig.left.undistort_pixels(dl.marker_px)[0]
    mr = rig.right.undistort_pixels(dr.marker_px)[0]
    epi = _epipolar_distance(F, ml, mr)
    if epi > s.max_epipolar_px:
        raise ReconstructionError(
            f"the two views do not agree: the right tip marker is {epi:.1f} px from the left "
            f"marker's epipolar line (allowed {s.max_epipolar_px:g} px); are both images of "
            f"the same pose, left and right not swapped, and taken by the calibrated cameras?")
    tip = triangulate(rig, ml[None], mr[None])[0]

    cl = _smooth_track(rig.left.undistort_pixels(dl.centerline_px), s.track_spacing_px)
    cr = _smooth_track(rig.right.undistort_pixels(dr.centerline_px), s.track_spacing_px)
    # The view that sees more of the tube carries the curve; the other gives depth.
    left_primary = arc_length(cl)[-1] >= arc_length(cr)[-1]
    if left_primary:
        cam, cp = rig.left, cl
        idx, other, sin_cross = match_epipolar(F, cl, cr, s.min_crossing_deg, True)
        pairs = (cl[idx], other)
    else:
        cam, cp = rig.right, cr
        idx, other, sin_cross = match_epipolar(F.T, cr, cl, s.min_crossing_deg, True)
        pairs = (other, cr[idx])
    fraction = len(idx) / len(cp)
    if fraction < s.min_matched_fraction or len(idx) < 4:
        raise ReconstructionError(
            f"the two views do not agree: only {fraction:.0%} of the {cam.name} centreline "
            f"finds its epipolar partner in the other view (need "
            f"{s.min_matched_fraction:.0%})")
    pts = triangulate(rig, *pairs)
    rays = cam.pinhole_rays(cp)
    depth = np.einsum("ij,ij->i", pts - cam.center, rays[idx])
    # A match whose epipolar line crosses the curve at angle theta fixes depth to
    # within (pixel error) / sin(theta): weight it by sin^2, full weight from 30 deg.
    weights = np.minimum(1.0, (sin_cross / np.sin(np.radians(30.0))) ** 2)
    depths = solve_depths(cam.center, rays, idx, depth, tip, s.smoothing_length,
                          s.smoothing_order, weights=weights)
    curve = depths.points_m
    curve = np.vstack([curve, _arc_bridge(curve, tip, s.spacing)])
    backbone = _fit_curve(np.vstack([curve, tip]), s.knot_spacing, s.spacing)
    backbone[-1] = tip  # the spline passes within microns of it; make the ends one point

    # Reprojection: every traced sample against the projected curve, and the tip.
    errs = []
    for c, det in ((rig.left, dl), (rig.right, dr)):
        errs.append(polyline_distance(det.centerline_px, c.project(backbone)))
    tip_err = np.array([np.linalg.norm(rig.left.project(tip) - dl.marker_px),
                        np.linalg.norm(rig.right.project(tip) - dr.marker_px)])
    tip_rms = float(np.sqrt(np.mean(tip_err**2)))
    allerr = np.concatenate(errs + [tip_err])
    rms = float(np.sqrt(np.mean(allerr**2)))
    if rms > s.max_reprojection_px:
        raise ReconstructionError(
            f"the two views do not agree: the reconstructed curve reprojects {rms:.1f} px RMS "
            f"from the traced centrelines (allowed {s.max_reprojection_px:g} px)")
    return Reconstruction(tip_m=tip, backbone_m=backbone, points_m=pts,
                          reprojection_error_px=rms, tip_reprojection_error_px=tip_rms,
                          tip_epipolar_error_px=epi, matched_fraction=fraction, left=dl,
                          right=dr, elapsed_s=time.perf_counter() - t0,
                          converged=depths.converged, iterations=depths.iterations)


def _smooth_track(px: np.ndarray, spacing_px: float) -> np.ndarray:
    """A traced centreline smoothed along its length and resampled every ``spacing_px``.

    The tracer's samples jitter sideways by a few tenths of a pixel; the depth
    smoothing of :func:`solve_depths` would read that jitter as bending. A
    Gaussian of 6 px along the curve removes it (its bias on a curve of
    radius R is 18 / R px, 0.04 px for the tightest bend here).
    """
    if len(px) < 4:
        return px
    from scipy.ndimage import gaussian_filter1d

    even = resample_polyline(px, max(4, int(round(arc_length(px)[-1] / 1.0)) + 1))
    sm = gaussian_filter1d(even, sigma=6.0, axis=0, mode="nearest")
    sm[0], sm[-1] = even[0], even[-1]  # the ends are measured points (base, marker side)
    return resample_polyline(sm, max(4, int(round(arc_length(sm)[-1] / spacing_px)) + 1))


def reconstruct_files(rig: StereoRig, left: str | Path, right: str | Path,
                      settings: ReconstructSettings | None = None) -> Reconstruction:
    """:func:`reconstruct_pair` on two image files."""
    return reconstruct_pair(rig, load_image(left, "left"), load_image(right, "right"), settings)


def draw_overlay(rig: StereoRig, rec: Reconstruction, left_image, right_image) -> np.ndarray:
    """Both images side by side with what was found: traced centreline (green), tip
    marker (yellow circle) and the 3-D backbone projected back (magenta)."""
    views = []
    for cam, det, img in ((rig.left, rec.left, left_image), (rig.right, rec.right, right_image)):
        out = np.array(img, copy=True)
        trace = np.round(det.centerline_px * 4).astype(np.int32).reshape(-1, 1, 2)
        cv2.polylines(out, [trace], False, (0, 200, 0), 2, cv2.LINE_AA, shift=2)
        proj = cam.project(rec.backbone_m)
        proj = proj[np.all(np.isfinite(proj), axis=1)]
        cv2.polylines(out, [np.round(proj * 4).astype(np.int32).reshape(-1, 1, 2)], False,
                      (255, 0, 255), 1, cv2.LINE_AA, shift=2)
        centre = tuple(int(v) for v in np.round(det.marker_px * 4))
        cv2.circle(out, centre, int(round(det.marker_radius_px * 4)), (0, 230, 255), 2,
                   cv2.LINE_AA, shift=2)
        cv2.putText(out, f"{cam.name}: trace (green), backbone (magenta), marker (yellow)",
                    (10, 28), cv2.FONT_HERSHEY_SIMPLEX, 0.7, (255, 255, 255), 1, cv2.LINE_AA)
        views.append(out)
    return np.hstack(views)
