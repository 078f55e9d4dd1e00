"""The tracked tip against the rendered one, with no image noise: no constant offset.

The simulated endoscope (softcath.sim.device: ``endoscope_camera``, ``Scene(tube=False)``,
2 x 2 supersampling) renders the tip mark at known positions, and the tracker's front-view
tip at the true height must land on them. The bounds are fractions of a pixel at the tip's
depth (a pixel of the front view at height z is z / f wide, f the focal length in px):

* each tip within 1/8 px: the renderer supersamples an edge pixel 2 x 2, so its value
  places the edge within +-1/8 px;
* their mean, the constant part, within 1/20 px (0.013-0.020 mm at the 30-45 mm the tips
  are at): a session fit turns a constant front-view offset into muscle angles, and their
  95 % intervals (+-0.25 deg, tests/test_calibrate_session_fit.py) span 0.026 mm at the
  6 mm the tours reach least.
"""

from __future__ import annotations

import math

import numpy as np

from softcath.sim.device import endoscope_camera
from softcath.units import MM
from softcath.vision.render import Scene, render_view
from softcath.vision.track import TipTracker, fit_edges, front_view_tip

# tip positions (mm): on the axis, off it along x, y and both, near and far
TIPS_MM = [(0, 0, 45), (6, 0, 42), (0, 6, 42), (-8, 6, 38), (10, -8, 35), (1.3, 2.7, 44),
           (-14, -10, 32), (18, 12, 30)]


def _errors_px(scene: Scene) -> np.ndarray:
    """The tracked minus the true front-view tip (x, y), in pixels at each tip's height."""
    cam = endoscope_camera()
    out = []
    for tip in np.array(TIPS_MM, float) * MM:
        image = render_view(cam, np.array([[0.0, 0.0, 0.0], tip]), scene, supersample=2)
        obs = TipTracker(cam, scene.marker_radius).update(image)
        assert obs is not None, tip
        pixel_m = tip[2] / cam.K[0, 0]
        out.append((front_view_tip(obs, cam, tip[2]) - tip[:2]) / pixel_m)
    return np.array(out)


def _check(err_px: np.ndarray) -> None:
    per_tip = np.linalg.norm(err_px, axis=1)
    assert np.all(per_tip <= 1 / 8), dict(zip(TIPS_MM, per_tip.round(3), strict=True))
    mean = err_px.mean(axis=0)
    assert np.linalg.norm(mean) <= 1 / 20, mean


def test_the_lamp_lit_mark_is_tracked_without_an_offset():
    # the simulated device's scene: the mark lit by ambient light and a lamp from one side
    # (-x, -y), which makes its rim brighter there than a few pixels inside
    _check(_errors_px(Scene(tube=False)))


def test_the_evenly_lit_mark_is_tracked_without_an_offset():
    # no shading: what is left is the two modules' pixel conventions (both put pixel (i, j)'s
    # centre at the coordinates (i, j): rays through whole coordinates, OpenCV's remap and
    # centroids), which a half-pixel mismatch would miss by 0.5 px
    _check(_errors_px(Scene(tube=False, ambient=1.0, diffuse=0.0)))


def _blurred_sloped_step(r, edge, inside, slope, background, sigma):
    """A profile's values at ``r``: the step at ``edge`` with a straight inside (``inside`` at
    the edge, ``slope`` per px inward), blurred by a Gaussian - by numerical convolution."""
    fine = np.arange(edge - 12.0, edge + 12.0, 0.001)
    sharp = np.where(fine < edge, inside + slope * (edge - fine), background)
    kernel = np.exp(-0.5 * ((r[:, None] - fine[None, :]) / sigma) ** 2)
    return (kernel * sharp).sum(axis=1) / kernel.sum(axis=1)


def test_fit_edges_finds_a_sloped_blurred_edge_where_the_half_level_does_not():
    r = np.arange(-4.0, 4.01, 0.25) + 12.0
    edges = np.array([11.8, 12.0, 12.3])
    # the rim brighter, equal and darker than the inside, blurred by 1.3 px
    slopes = np.array([-25.0, 0.0, 15.0])
    prof = np.array([_blurred_sloped_step(r, e, 160.0, g, 2.0, 1.3)
                     for e, g in zip(edges, slopes, strict=True)])
    # the half level between the profile 3-4 px inside and outside, as the first estimate
    level = 0.5 * (prof[:, :4].mean(axis=1) + prof[:, -4:].mean(axis=1))
    crossing = np.array([np.interp(-lv, -p, r) for lv, p in zip(level, prof, strict=True)])
    radius, ok = fit_edges(prof, r, crossing)
    assert ok.all()
    # the model is the sloped step's convolution in closed form: the edge to 0.01 px
    assert np.allclose(radius, edges, atol=0.01), radius
    # the half level is right only where the rim is as bright as the inside 3-4 px in:
    # outward where the rim is brighter, inward where it is darker (here by 0.3-0.9 px)
    assert math.isclose(crossing[1], edges[1], abs_tol=0.01)
    assert crossing[0] - edges[0] > 0.25 and edges[2] - crossing[2] > 0.25, crossing
