"""The synthetic rig: images of a known pose through known cameras, and chessboards.

The paper's end-effector is covered in a white film and carries a
high-contrast mark at the tip (section 4.1); it is 8 mm in diameter (section
2). :func:`render_view` ray-casts that scene: a light tube of radius
``Scene.tube_radius`` around the backbone polyline (solid cylinders between
the vertices and spheres at the joints, so the surface is the tube swept by a
ball; the base end is a flat disc), a saturated red ball centred on the tip,
and a dark background. Pixels are supersampled, so edges are anti-aliased as
a real sensor sees them. :func:`degrade` adds what a real camera adds: blur,
sensor noise and exposure changes. :func:`render_board_view` draws a
chessboard at a given pose for the calibration tests.

The ray-primitive intersections are vectorized over all pixels of a
primitive's bounding box; :func:`first_hit_reference` is the same scene
intersected one ray at a time, kept to test the fast path against.

Everything is SI (metres); images are 8-bit BGR as OpenCV reads them.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import cv2
import numpy as np

from ..errors import InputError
from ..units import MM
from .camera import Camera, StereoRig

__all__ = [
    "Scene",
    "Board",
    "render_view",
    "render_pair",
    "render_board_view",
    "degrade",
    "first_hit_reference",
    "board_pose_facing",
    "base_board_pose",
    "board_calibration_poses",
]

_BG, _TUBE, _MARKER, _BOARD = 0, 1, 2, 3


@dataclass(frozen=True)
class Scene:
    """Looks of the end-effector and its surroundings (colours RGB in 0..1, lengths in m).

    The defaults follow the paper: an 8 mm white tube (section 2) with a red
    mark at the tip (section 4.1), lit by room light (mostly ambient) and one
    directional lamp.
    """

    tube_radius: float = 4.0 * MM
    marker_radius: float = 4.8 * MM
    tube_color: tuple[float, float, float] = (0.90, 0.90, 0.87)
    marker_color: tuple[float, float, float] = (0.85, 0.07, 0.06)
    background: tuple[float, float, float] = (0.10, 0.10, 0.11)
    background_gradient: float = 0.0
    ambient: float = 0.55
    diffuse: float = 0.45
    light_dir: tuple[float, float, float] = (-0.3, -1.0, 1.2)
    gain: float = 1.0
    marker: bool = True
    #: draw the tube; off for a camera looking out along the hollow axis from the base
    #: (the endoscope's view, :mod:`softcath.sim.device`), which sees only the tip mark
    tube: bool = True

    def __post_init__(self) -> None:
        for name in ("tube_radius", "marker_radius"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise InputError(f"{name} must be a positive number of mm, got {v / MM:g}")
        if np.linalg.norm(self.light_dir) == 0:
            raise InputError("light_dir must not be the zero vector")

    def replace(self, **changes) -> Scene:
        import dataclasses

        return dataclasses.replace(self, **changes)


@dataclass(frozen=True)
class Board:
    """A printed chessboard: ``pattern`` inner corners (columns, rows), squares of ``square`` m.

    The board frame has its origin at the first inner corner, x along the
    columns, y along the rows and z = x cross y, as OpenCV's object points.
    A white ``margin`` (in squares) surrounds the pattern.
    """

    pattern: tuple[int, int] = (9, 6)
    square: float = 0.010
    margin: float = 1.0

    def object_points(self) -> np.ndarray:
        cols, rows = self.pattern
        grid = np.mgrid[0:cols, 0:rows].T.reshape(-1, 2) * self.square
        return np.hstack([grid, np.zeros((len(grid), 1))])

    @property
    def center(self) -> np.ndarray:
        cols, rows = self.pattern
        return np.array([(cols - 1) * self.square / 2, (rows - 1) * self.square / 2, 0.0])

    def outline(self) -> np.ndarray:
        """Corners (4, 3) of the printed sheet, margin included, board frame."""
        cols, rows = self.pattern
        e = (1.0 + self.margin) * self.square
        x0, x1 = -e, (cols - 1) * self.square + e
        y0, y1 = -e, (rows - 1) * self.square + e
        return np.array([[x0, y0, 0], [x1, y0, 0], [x1, y1, 0], [x0, y1, 0]], dtype=float)


# ----------------------------------------------------------- intersections

def _sphere_hit(o, d, c, rho):
    """Entry distance along unit rays d (n, 3) from o into the ball (c, rho); inf if missed."""
    oc = o - c
    b = d @ oc
    cc = oc @ oc - rho * rho
    disc = b * b - cc
    with np.errstate(invalid="ignore"):
        t = -b - np.sqrt(disc)
    t = np.where((disc >= 0) & (t > 0), t, np.inf)
    return t


def _cylinder_hit(o, d, a, b, r):
    """Entry distance into the solid cylinder a-b of radius r, and whether it is on a cap."""
    axis = b - a
    length = float(np.linalg.norm(axis))
    w = axis / length
    oa = o - a
    dw = d @ w
    oaw = float(oa @ w)
    dp = d - dw[:, None] * w
    oap = oa - oaw * w
    A = np.einsum("ij,ij->i", dp, dp)
    B = 2.0 * (dp @ oap)
    C = float(oap @ oap) - r * r
    with np.errstate(divide="ignore", invalid="ignore"):
        disc = B * B - 4 * A * C
        sq = np.sqrt(np.maximum(disc, 0.0))
        c_in = np.where(A > 1e-15, (-B - sq) / (2 * A), -np.inf if C < 0 else np.inf)
        c_out = np.where(A > 1e-15, (-B + sq) / (2 * A), np.inf if C < 0 else -np.inf)
        miss_side = (A > 1e-15) & (disc < 0)
        t1 = (0.0 - oaw) / dw
        t2 = (length - oaw) / dw
    parallel = np.abs(dw) < 1e-15
    inside_slab = (oaw >= 0) & (oaw <= length)
    s_in = np.where(parallel, -np.inf if inside_slab else np.inf, np.minimum(t1, t2))
    s_out = np.where(parallel, np.inf if inside_slab else -np.inf, np.maximum(t1, t2))
    t_in = np.maximum(c_in, s_in)
    t_out = np.minimum(c_out, s_out)
    hit = (~miss_side) & (t_in <= t_out) & (t_in > 0)
    return np.where(hit, t_in, np.inf), s_in > c_in


def _primitives(backbone: np.ndarray, scene: Scene):
    """The scene as (kind, params, material) tuples, with a bounding ball each."""
    prims = []
    r = scene.tube_radius
    pts = backbone
    for i in range(len(pts) - 1 if scene.tube else 0):
        a, b = pts[i], pts[i + 1]
        if np.linalg.norm(b - a) < 1e-12:
            continue
        prims.append(("cyl", (a, b, r), _TUBE, (0.5 * (a + b),
                                                 float(np.hypot(np.linalg.norm(b - a) / 2, r)))))
    for p in pts[1:] if scene.tube else ():
        prims.append(("sph", (p, r), _TUBE, (p, r)))
    if scene.marker:
        prims.append(("sph", (pts[-1], scene.marker_radius), _MARKER,
                      (pts[-1], scene.marker_radius)))
    return prims


def _normals(kind, params, points, on_cap, d):
    if kind == "sph":
        c, rho = params
        return (points - c) / rho
    a, b, _ = params
    w = (b - a) / np.linalg.norm(b - a)
    ap = points - a
    radial = ap - (ap @ w)[:, None] * w
    radial /= np.maximum(np.linalg.norm(radial, axis=1, keepdims=True), 1e-15)
    cap = -np.sign(d @ w)[:, None] * w
    return np.where(on_cap[:, None], cap, radial)


def _hit(kind, params, o, d):
    if kind == "sph":
        return _sphere_hit(o, d, params[0], params[1]), np.zeros(len(d), dtype=bool)
    return _cylinder_hit(o, d, *params)


def _check_backbone(backbone) -> np.ndarray:
    b = np.asarray(backbone, dtype=float)
    if b.ndim != 2 or b.shape[1] != 3 or len(b) < 2 or not np.all(np.isfinite(b)):
        raise InputError(f"backbone must be a finite (n, 3) array of n >= 2 points in m, got "
                         f"shape {b.shape}")
    return b


def _cylinder_hit_reference(o, d, a, e, r) -> float:
    """First hit of one ray with the solid cylinder a-e, surface by surface.

    Unlike the fast path (the ray's interval inside the infinite cylinder
    clipped by the slab between the end planes), this tries each surface on
    its own: the lateral surface where its hit lies between the end planes,
    and the two end discs where their hit lies within the radius.
    """
    L = float(np.linalg.norm(e - a))
    w = (e - a) / L
    hits = []
    oa = o - a
    dp = d - (d @ w) * w
    op = oa - (oa @ w) * w
    A, B, C = float(dp @ dp), 2.0 * float(dp @ op), float(op @ op) - r * r
    if A > 0:
        disc = B * B - 4 * A * C
        if disc >= 0:
            for t in ((-B - np.sqrt(disc)) / (2 * A), (-B + np.sqrt(disc)) / (2 * A)):
                s_along = float((oa + t * d) @ w)
                if t > 0 and 0.0 <= s_along <= L:
                    hits.append(t)
    for centre in (a, e):
        denom = float(d @ w)
        if denom != 0.0:
            t = float((centre - o) @ w) / denom
            if t > 0 and np.linalg.norm(o + t * d - centre) <= r:
                hits.append(t)
    return min(hits) if hits else np.inf


def first_hit_reference(camera: Camera, backbone, scene: Scene, uv) -> tuple[float, int]:
    """Distance (m) and material of the first surface hit through pixel ``uv``, one ray.

    The plain version of what :func:`render_view` does for every sub-pixel:
    every primitive is tried and the nearest entry kept. Material 0 is the
    background (distance inf), 1 the tube, 2 the marker.
    """
    b = _check_backbone(backbone)
    o = camera.center
    d = camera.rays(np.asarray(uv, dtype=float).reshape(1, 2))[0]
    best, mat = np.inf, _BG
    for kind, params, material, _ in _primitives(b, scene):
        if kind == "sph":
            c, rho = params
            oc = o - c
            bb = float(d @ oc)
            disc = bb * bb - float(oc @ oc - rho * rho)
            if disc < 0:
                continue
            t = -bb - np.sqrt(disc)
        else:
            t = _cylinder_hit_reference(o, d, *params)
        if 0 < t < best:
            best, mat = t, material
    return best, mat


# ----------------------------------------------------------------- images

def _bbox(camera: Camera, center, radius, margin=3):
    """Pixel box (u0, v0, u1, v1), exclusive ends, holding the projection of a ball."""
    w, h = camera.image_size
    corners = center + radius * np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1)
                                          for sz in (-1, 1)], dtype=float)
    if np.any(camera.to_camera(corners)[:, 2] <= 0):
        return 0, 0, w, h
    uv = camera.project(corners)
    u0 = int(np.clip(np.floor(uv[:, 0].min()) - margin, 0, w))
    u1 = int(np.clip(np.ceil(uv[:, 0].max()) + margin + 1, 0, w))
    v0 = int(np.clip(np.floor(uv[:, 1].min()) - margin, 0, h))
    v1 = int(np.clip(np.ceil(uv[:, 1].max()) + margin + 1, 0, h))
    return u0, v0, u1, v1


def _subpixel_rays(camera: Camera, box, ss: int) -> np.ndarray:
    """Unit rays (H*ss, W*ss, 3), base frame, through the sub-pixel centres of ``box``."""
    u0, v0, u1, v1 = box
    offs = (np.arange(ss) + 0.5) / ss - 0.5
    us = (np.arange(u0, u1)[:, None] + offs[None, :]).ravel()
    vs = (np.arange(v0, v1)[:, None] + offs[None, :]).ravel()
    uu, vv = np.meshgrid(us, vs)
    rays = camera.rays(np.stack([uu.ravel(), vv.ravel()], axis=1))
    return rays.reshape(len(vs), len(us), 3)


def _background(camera: Camera, scene: Scene) -> np.ndarray:
    w, h = camera.image_size
    ramp = 1.0 + scene.background_gradient * (np.arange(h, dtype=np.float32) / max(h - 1, 1)
                                              - 0.5)
    bg = np.empty((h, w, 3), dtype=np.float32)
    bg[:] = np.asarray(scene.background, dtype=np.float32)[None, None, :] * ramp[:, None, None]
    return bg


def _to_bgr8(img_rgb: np.ndarray, gain: float) -> np.ndarray:
    bgr = cv2.cvtColor(img_rgb.astype(np.float32, copy=False), cv2.COLOR_RGB2BGR)
    return cv2.convertScaleAbs(bgr, alpha=gain * 255.0)  # rounds and saturates to 0..255


def _cast(o, d, prims, candidates=None):
    """Nearest hit of each unit ray d (n, 3) from o: depth (m), normal, material.

    ``candidates`` (optional, one index array per primitive) limits the rays
    tried against each primitive, e.g. to those of its bounding box.
    """
    n = len(d)
    depth = np.full(n, np.inf)
    normal = np.zeros((n, 3))
    material = np.zeros(n, dtype=np.int8)
    for k, (kind, params, mat, (c, rho)) in enumerate(prims):
        # Cull by the primitive's bounding ball: only rays passing within rho of its centre.
        pool = None if candidates is None else candidates[k]
        dd = d if pool is None else d[pool]
        oc = c - o
        along = dd @ oc
        near = (along > 0) & (oc @ oc - along * along <= rho * rho)
        idx = np.flatnonzero(near) if pool is None else pool[near]
        if idx.size == 0:
            continue
        t, on_cap = _hit(kind, params, o, d[idx])
        closer = t < depth[idx]
        if not np.any(closer):
            continue
        idx, t, on_cap = idx[closer], t[closer], on_cap[closer]
        depth[idx] = t
        normal[idx] = _normals(kind, params, o + t[:, None] * d[idx], on_cap, d[idx])
        material[idx] = mat
    return depth, normal, material


def _shade(scene: Scene, normal, material, background) -> np.ndarray:
    light = np.asarray(scene.light_dir, dtype=float)
    light = light / np.linalg.norm(light)
    shade = scene.ambient + scene.diffuse * np.clip(normal @ light, 0.0, None)
    out = np.array(background, dtype=float, copy=True)
    for mat, colour in ((_TUBE, scene.tube_color), (_MARKER, scene.marker_color)):
        m = material == mat
        out[m] = np.asarray(colour)[None, :] * shade[m][:, None]
    return out


def render_view(camera: Camera, backbone, scene: Scene | None = None, *,
                supersample: int = 4) -> np.ndarray:
    """One camera's 8-bit BGR image of the end-effector around ``backbone`` (n, 3) m.

    Two passes: one ray through every pixel centre of the end-effector's
    bounding box, then ``supersample`` x ``supersample`` rays through each
    pixel on an edge (where the material or the depth changes), so silhouettes
    are anti-aliased at a fraction of the cost of supersampling everything.
    """
    scene = scene or Scene()
    pts = _check_backbone(backbone)
    if supersample < 1:
        raise InputError(f"supersample must be >= 1, got {supersample}")
    ss = int(supersample)
    img = _background(camera, scene)
    prims = _primitives(pts, scene)
    if not prims:
        return _to_bgr8(img, scene.gain)  # nothing to draw (no tube, the mark hidden)
    boxes = np.array([_bbox(camera, c, rho) for *_, (c, rho) in prims])
    u0, v0 = boxes[:, 0].min(), boxes[:, 1].min()
    u1, v1 = boxes[:, 2].max(), boxes[:, 3].max()
    if u1 <= u0 or v1 <= v0:
        return _to_bgr8(img, scene.gain)  # the end-effector is out of view
    o = camera.center
    rays = _subpixel_rays(camera, (u0, v0, u1, v1), 1)
    H, W = rays.shape[:2]
    grid = np.arange(H * W).reshape(H, W)
    pools = [grid[b0 - v0:b1 - v0, a0 - u0:a1 - u0].ravel() for a0, b0, a1, b1 in boxes]
    depth, normal, material = _cast(o, rays.reshape(-1, 3), prims, pools)
    bg = img[v0:v1, u0:u1].reshape(-1, 3)
    region = _shade(scene, normal, material, bg).reshape(H, W, 3)
    # Edge pixels: a neighbour has another material, or the surface jumps in depth.
    mat2 = material.reshape(H, W)
    dep2 = np.where(np.isfinite(depth), depth, 0.0).reshape(H, W)
    edge = np.zeros((H, W), dtype=bool)
    jump = scene.tube_radius
    for dv, du in ((0, 1), (1, 0), (1, 1), (1, -1)):
        a = (slice(0, H - dv), slice(max(0, -du), W - max(0, du)))
        b = (slice(dv, H), slice(max(0, du), W - max(0, -du) if du < 0 else W))
        diff = (mat2[a] != mat2[b]) | (np.abs(dep2[a] - dep2[b]) > jump)
        edge[a] |= diff
        edge[b] |= diff
    ev, eu = np.nonzero(edge)
    if ss > 1 and ev.size:
        offs = (np.arange(ss) + 0.5) / ss - 0.5
        du_, dv_ = np.meshgrid(offs, offs)
        su = (eu[:, None] + u0 + du_.ravel()[None, :]).ravel()
        sv = (ev[:, None] + v0 + dv_.ravel()[None, :]).ravel()
        sub_rays = camera.rays(np.stack([su, sv], axis=1))
        sd, sn, sm = _cast(o, sub_rays, prims)
        sbg = np.repeat(img[ev + v0, eu + u0], ss * ss, axis=0)
        cols = _shade(scene, sn, sm, sbg).reshape(len(ev), ss * ss, 3).mean(axis=1)
        region[ev, eu] = cols
    img[v0:v1, u0:u1] = region
    return _to_bgr8(img, scene.gain)


def degrade(image: np.ndarray, *, noise_sigma: float = 0.0, blur_sigma_px: float = 0.0,
            seed: int | None = None) -> np.ndarray:
    """What a camera adds: Gaussian blur (sigma, px), then sensor noise (sigma, 8-bit levels)."""
    if noise_sigma < 0 or blur_sigma_px < 0:
        raise InputError(f"noise_sigma ({noise_sigma}) and blur_sigma_px ({blur_sigma_px}) "
                         f"must be >= 0")
    out = image.astype(np.float32)
    if blur_sigma_px > 0:
        out = cv2.GaussianBlur(out, (0, 0), blur_sigma_px)
    if noise_sigma > 0:
        rng = np.random.default_rng(seed)
        out = out + rng.normal(0.0, noise_sigma, out.shape).astype(np.float32)
    return np.clip(np.round(out), 0, 255).astype(np.uint8)


def render_pair(rig: StereoRig, backbone, scene: Scene | None = None, *,
                supersample: int = 3, noise_sigma: float = 0.0, blur_sigma_px: float = 0.0,
                seed: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Left and right images of one pose, optionally blurred and noisy (:func:`degrade`)."""
    out = []
    for k, cam in enumerate((rig.left, rig.right)):
        img = render_view(cam, backbone, scene, supersample=supersample)
        if noise_sigma or blur_sigma_px:
            img = degrade(img, noise_sigma=noise_sigma, blur_sigma_px=blur_sigma_px,
                          seed=None if seed is None else seed + k)
        out.append(img)
    return out[0], out[1]


# ---------------------------------------------------------------- boards

@functools.lru_cache(maxsize=8)
def _undistortion_map(K_bytes: bytes, dist_bytes: bytes, size: tuple[int, int]):
    """Ideal-pixel coordinates (two float32 images) of every pixel of a camera, cached.

    Keyed by the camera's parameters, so a set of boards through one camera
    undistorts its pixels once.
    """
    K = np.frombuffer(K_bytes).reshape(3, 3)
    dist = np.frombuffer(dist_bytes)
    w, h = size
    uu, vv = np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float))
    cam = Camera(K=K, dist=dist, R=np.eye(3), t=np.zeros(3), image_size=size)
    und = cam.undistort_pixels(np.stack([uu.ravel(), vv.ravel()], axis=1))
    return (und[:, 0].reshape(h, w).astype(np.float32),
            und[:, 1].reshape(h, w).astype(np.float32))


def _board_texture(board: Board) -> tuple[np.ndarray, float]:
    """The printed sheet as a tiny image, one texel per square (values 0..1), and its origin.

    Texel (i, j) covers board x in [x0 + i s, x0 + (i+1) s) and likewise in y,
    with x0 = -(1 + margin) s the sheet's edge.
    """
    cols, rows = board.pattern
    m = board.margin
    if abs(m - round(m)) > 1e-9 or m < 0:
        raise InputError(f"board margin must be a whole number of squares, got {m:g}")
    m = int(round(m))
    tex = np.full((rows + 1 + 2 * m, cols + 1 + 2 * m), 0.92, dtype=np.float32)
    ky, kx = np.mgrid[0:rows + 1, 0:cols + 1]
    # Square (kx, ky) spans board x in [(kx - 1) s, kx s); dark where the sum is even,
    # as floor(x / s) + floor(y / s) of its points.
    dark = ((kx - 1) + (ky - 1)) % 2 == 0
    tex[m:m + rows + 1, m:m + cols + 1][dark] = 0.06
    return tex, -(1.0 + m) * board.square


def render_board_view(camera: Camera, board: Board, R_board, t_board, *,
                      supersample: int = 3, background: float = 0.30) -> np.ndarray:
    """8-bit BGR image of ``board`` placed at x_base = R_board x_board + t_board (m).

    The sheet is a homography of the ideal (undistorted) image, H = K [r1 r2 t];
    each of ``supersample``^2 samples per pixel looks the texture up (OpenCV's
    warpPerspective, or remap through the undistortion when the lens
    distorts), and the samples are averaged per pixel.
    """
    R_board = np.asarray(R_board, dtype=float)
    t_board = np.asarray(t_board, dtype=float)
    w, h = camera.image_size
    img = np.full((h, w), background, dtype=np.float32)
    outline = board.outline() @ R_board.T + t_board
    if np.any(camera.to_camera(outline)[:, 2] <= 0):
        raise InputError("the board is (partly) behind the camera")
    uv = camera.project(outline)
    u0 = int(np.clip(np.floor(uv[:, 0].min()) - 2, 0, w))
    u1 = int(np.clip(np.ceil(uv[:, 0].max()) + 3, 0, w))
    v0 = int(np.clip(np.floor(uv[:, 1].min()) - 2, 0, h))
    v1 = int(np.clip(np.ceil(uv[:, 1].max()) + 3, 0, h))
    if u1 > u0 and v1 > v0:
        ss = int(supersample)
        tex, x0 = _board_texture(board)
        s = board.square
        Rc = camera.R @ R_board
        H = camera.K @ np.stack([Rc[:, 0], Rc[:, 1], camera.R @ t_board + camera.t], axis=1)
        # ideal pixel -> texel coordinates (nearest lookup picks texel floor(x) when
        # the coordinate is shifted by half a texel, OpenCV's pixel-centre convention)
        to_tex = np.array([[1 / s, 0, -x0 / s - 0.5], [0, 1 / s, -x0 / s - 0.5], [0, 0, 1]])
        P = to_tex @ np.linalg.inv(H)
        W, Hh = (u1 - u0) * ss, (v1 - v0) * ss
        if not np.any(camera.dist):
            # sample (a, b) sits at pixel (u0 - 0.5 + (a + 0.5) / ss, ...)
            S = np.array([[1 / ss, 0, u0 - 0.5 + 0.5 / ss], [0, 1 / ss, v0 - 0.5 + 0.5 / ss],
                          [0, 0, 1]])
            sub = cv2.warpPerspective(tex, P @ S, (W, Hh),
                                      flags=cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP,
                                      borderMode=cv2.BORDER_CONSTANT, borderValue=background)
        else:
            map_u, map_v = _undistortion_map(camera.K.tobytes(), camera.dist.tobytes(),
                                             camera.image_size)
            # Distortion is smooth: the per-pixel map, interpolated to the samples
            # (resize's half-pixel alignment puts them where they belong).
            mu = cv2.resize(map_u[v0:v1, u0:u1], (W, Hh), interpolation=cv2.INTER_LINEAR)
            mv = cv2.resize(map_v[v0:v1, u0:u1], (W, Hh), interpolation=cv2.INTER_LINEAR)
            den = P[2, 0] * mu + P[2, 1] * mv + P[2, 2]
            tx = ((P[0, 0] * mu + P[0, 1] * mv + P[0, 2]) / den).astype(np.float32)
            ty = ((P[1, 0] * mu + P[1, 1] * mv + P[1, 2]) / den).astype(np.float32)
            sub = cv2.remap(tex, tx, ty, cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT,
                            borderValue=background)
        img[v0:v1, u0:u1] = cv2.resize(sub, (u1 - u0, v1 - v0), interpolation=cv2.INTER_AREA)
    g = np.clip(np.round(img * 255.0), 0, 255).astype(np.uint8)
    return cv2.cvtColor(g, cv2.COLOR_GRAY2BGR)


def _rot(axis: str, angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    if axis == "x":
        return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    if axis == "y":
        return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def board_pose_facing(rig: StereoRig, board: Board, center, tilt_x: float = 0.0,
                      tilt_y: float = 0.0, spin: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """A board pose (R, t) facing both cameras, centred at ``center`` (m), tilted (rad)."""
    fwd = np.asarray(center, dtype=float) - 0.5 * (rig.left.center + rig.right.center)
    fwd /= np.linalg.norm(fwd)
    right = np.cross(fwd, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    down = np.cross(fwd, right)
    R = np.stack([right, down, fwd], axis=1) @ _rot("x", tilt_x) @ _rot("y", tilt_y) @ _rot(
        "z", spin)
    t = np.asarray(center, dtype=float) - R @ board.center
    return R, t


def base_board_pose(board: Board, center=(0.0, 0.0, 0.0)) -> tuple[np.ndarray, np.ndarray]:
    """A board lying in the base plane z = 0, printed side up, centred at ``center`` (m).

    Its x axis is the base x axis, so the base frame that
    :func:`softcath.vision.calibrate.calibrate_stereo` builds from it (x along
    the board's long side, z the board normal toward the cameras) is the base
    frame itself, shifted by ``center``.
    """
    R = np.diag([1.0, -1.0, -1.0])
    t = np.asarray(center, dtype=float) - R @ board.center
    return R, t


def board_calibration_poses(rig: StereoRig, board: Board, count: int = 8, *,
                            center=(0.0, 0.0, 0.025), seed: int = 0
                            ) -> list[tuple[np.ndarray, np.ndarray]]:
    """``count`` varied board poses in front of both cameras (tilts up to about 35 deg).

    The turn about the board's vertical axis is kept small enough that
    neither camera sees the board at more than about 65 deg from its normal,
    where the corners can no longer be found.
    """
    rng = np.random.default_rng(seed)
    center = np.asarray(center, dtype=float)
    a, b = rig.left.center - center, rig.right.center - center
    half = 0.5 * np.degrees(np.arccos(a @ b / (np.linalg.norm(a) * np.linalg.norm(b))))
    ty_max = float(np.clip(65.0 - half, 10.0, 35.0))
    poses = []
    for k in range(count):
        # Alternate the tilt's sign so that few boards still span both axes.
        tx = np.radians((25 + 10 * rng.random()) * (1 if k % 2 else -1))
        ty = np.radians(ty_max * (0.5 + 0.5 * rng.random()) * (1 if (k // 2) % 2 else -1))
        spin = np.radians(rng.uniform(-12, 12))
        c = center + rng.uniform(-1, 1, 3) * np.array([0.012, 0.012, 0.012])
        poses.append(board_pose_facing(rig, board, c, tx, ty, spin))
    return poses
