"""A closed-form stand-in for forward kinematics, for testing the inverse's mechanics.

It is not a model of the device: it has the shapes the inverse must cope with
(a single-muscle curve that dips below zero at low pressure, then rises
monotonically; a two-muscle tip that is *not* the sum of the single-muscle
deflections, but that sum turned by an angle growing with both deflections,
about 9 degrees at the farthest reach like the paper's measured error). Every
answer it gives is exact, so round trips through it test the inverse alone.
The tests against the real forward model are in tests/test_inverse_fk.py.
"""

from __future__ import annotations

import math

import numpy as np

from softcath import PAPER_PROTOTYPE

__all__ = ["FakeForward", "fake_solver"]


class FakeForward:
    """tip_xy = Rot(kappa * (d_R d_G + d_G d_B + d_B d_R)) @ sum_i d_i(p_i) e_i, z on a sphere."""

    def __init__(self, design=PAPER_PROTOTYPE, reach_mm=(25.0, 23.0, 24.0),
                 critical_kpa=120.0, kappa_rad_per_mm2=2.5e-4):
        self.design = design
        self.reach = np.asarray(reach_mm) * 1e-3
        self.pc = critical_kpa * 1e3
        self.kappa = kappa_rad_per_mm2 * 1e6
        a = np.asarray(design.muscle_angles)
        self.units = np.stack([np.cos(a), np.sin(a)], axis=1)
        self.length = design.backbone_length
        self.model_id = f"fake:{reach_mm}:{critical_kpa}:{kappa_rad_per_mm2}"
        self.calls = 0

    def deflection(self, p):
        """Single-muscle deflection along e_i for pressures p (..., 3), m."""
        p = np.asarray(p, float)
        pmax = self.design.max_pressure
        s = np.clip((p - self.pc) / (pmax - self.pc), 0.0, None) ** 1.3
        # A small dip below the critical pressure (the muscle elongates first).
        dip = -0.3e-3 * np.sin(np.pi * np.clip(p / self.pc, 0.0, 1.0))
        return np.where(p < self.pc, dip, s * self.reach)

    def tips(self, pressures_pa):
        self.calls += 1
        p = np.asarray(pressures_pa, float).reshape(-1, 3)
        d = self.deflection(p)
        xy = d @ self.units
        g = self.kappa * (d[:, 0] * d[:, 1] + d[:, 1] * d[:, 2] + d[:, 2] * d[:, 0])
        c, s = np.cos(g), np.sin(g)
        x = c * xy[:, 0] - s * xy[:, 1]
        y = s * xy[:, 0] + c * xy[:, 1]
        r2 = np.minimum(x * x + y * y, self.length**2)
        z = np.sqrt(self.length**2 - r2)
        return np.stack([x, y, z], axis=1)

    def pose(self, pressures_pa):
        tip = self.tips(np.asarray(pressures_pa, float).reshape(1, 3))[0]
        n = self.design.segments
        backbone = np.linspace(0.0, 1.0, n + 1)[:, None] * tip[None, :]
        return tip, backbone


def fake_solver(**kwargs):
    from softcath.inverse import IKSolver

    return IKSolver(PAPER_PROTOTYPE, forward=FakeForward(**kwargs), use_cache=False)


def test_fake_single_muscle_is_along_its_direction():
    # Closed form: with one muscle, the rotation angle is 0 and the tip is d_i e_i.
    f = FakeForward()
    tip = f.tips([[827e3, 0, 0]])[0]
    np.testing.assert_allclose(tip[:2], 25e-3 * f.units[0], atol=1e-15)
    assert math.isclose(np.hypot(*tip[:2]), 25e-3)
