"""solve_pose's two routes for a batch give the same poses.

Batches of up to ``softcath.kinematics.pose.SCALAR_ROWS`` rows are solved row by
row on the scalar path, larger ones by the vectorised batch path. Both
compute the same model, so the reference is the model itself by the other
route: every field must agree to rounding (1e-12 m), and so must the flags.
"""

import numpy as np
import pytest

from softcath import PAPER_PROTOTYPE
from softcath.kinematics import solve_pose
from softcath.kinematics.pose import SCALAR_ROWS


def _pressures(n, seed):
    rng = np.random.default_rng(seed)
    p = rng.uniform(142.4e3, 827e3, (n, 3))
    # pairs (the inverse kinematics' case), single muscles, all off, and full triples
    for k in range(n):
        if k % 4 < 3:
            p[k, k % 3] = 0.0
        if k % 7 == 0:
            p[k, (k + 1) % 3] = 0.0
    p[0] = 0.0
    p[1] = [689.4e3, 0.0, 0.0]
    return p


@pytest.mark.parametrize("combine", ["moment", "paper"])
def test_small_batches_match_the_batch_path(combine):
    p = _pressures(SCALAR_ROWS + 8, seed=5)
    big = solve_pose(PAPER_PROTOTYPE, p, combine=combine)  # the vectorised path
    for start in range(0, len(p), SCALAR_ROWS):  # the same rows, on the scalar path
        rows = p[start:start + SCALAR_ROWS]
        small = solve_pose(PAPER_PROTOTYPE, rows, combine=combine)
        part = slice(start, start + len(rows))
        for name in ("tip_m", "tangent", "deflection_m", "backbone_m", "muscles_m",
                     "contractions_m"):
            np.testing.assert_allclose(getattr(small, name), getattr(big, name)[part],
                                       rtol=0, atol=1e-12, err_msg=name)
        np.testing.assert_allclose(small.forces_n, big.forces_n[part], rtol=1e-9, atol=1e-12)
        np.testing.assert_array_equal(small.converged, big.converged[part])
        assert small.is_batch and small.tip_m.shape == (len(rows), 3)
    # the poses do bend: the comparison is not of zeros
    assert np.abs(big.tip_m[1:, :2]).max() > 1e-3


def test_small_batch_options():
    p = _pressures(3, seed=2)
    tips_only = solve_pose(PAPER_PROTOTYPE, p, polylines=False)
    assert tips_only.backbone_m is None and tips_only.muscles_m is None
    no_muscles = solve_pose(PAPER_PROTOTYPE, p, muscles=False)
    assert no_muscles.backbone_m.shape == (3, PAPER_PROTOTYPE.segments + 1, 3)
    assert no_muscles.muscles_m is None
    np.testing.assert_allclose(tips_only.tip_m, no_muscles.tip_m, rtol=0, atol=0)
