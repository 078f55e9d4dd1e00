"""The rod model against PyElastica: the same rod and loads, solved by code softcath did not write.

softcath's :func:`~softcath.kinematics.solve_rod` (statics, solved directly) is
held to PyElastica's Cosserat rod relaxed to rest under damping
(``tests/support/elastica.py`` says how the two are made the same rod): one
muscle, two muscles and a tip force, with PyElastica's guided tendons pulling
with the tensions softcath's solve found (for a length-dependent law a
prescribed tension equal to the equilibrium's gives the same equilibrium).
The cases are ``support.elastica.CASES`` on the prototype's design (the
braid-energy law, a = 3.45 mm, EA = 38.3 N): R at 689.4 kPa, R 413 + G
689.4 kPa, and 0.05 N across the catheter tip of the unpressurised rod (whose
bend stretches the passive muscles: their bladders' small tensions are
prescribed too).

Reference values and where they come from:

* PyElastica's rest state at 10, 20 and 40 elements (its discretisation is
  the midpoint rule with the matched clamp: second order, so the error falls
  by 4 per halving, and Richardson's extrapolation ``T_2n + (T_2n - T_n)/3``
  removes it);
* the target: the tip within 1 % of the deflection (the issue's figure);
* the closed-form arc of guided tendons parallel to the backbone (Rucker &
  Webster, IEEE Trans. Robotics 27(6), 2011): curvature
  ``a |sum tau_i e_i| / EI`` per unit of unstrained length toward
  ``sum tau_i e_i``, the arc shortened by the factor ``1 - sum tau_i / EA``;
* PyElastica's own clamp (first node and first director) leaves half an
  element at each end without a bending spring: first order, the error
  halves per halving.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from softcath import PAPER_PROTOTYPE
from softcath.kinematics import blocked_tip_force, solve_rod
from support.extras import need

need("test", "elastica")

from support.elastica import CASES, extrapolate, halving_ratio, relax  # noqa: E402

D = PAPER_PROTOTYPE
TOP = np.array([0.0, 0.0, D.backbone_length])           # the un-actuated guided tip
CATHETER_TOP = TOP + [0.0, 0.0, D.tip_link_length]      # and catheter tip

def arc_tip(design, tensions, shortened=True):
    """Guided tip of the closed-form arc for tendon tensions (3,) (module docstring).

    The bending angle is ``a |b| L / EI`` (curvature per unit of unstrained length,
    the law of both rods) and the shortening scales the arc: ``(1 + eps)`` times the
    unshortened one, ``eps = -sum tau / EA``.
    """
    ang = np.asarray(design.muscle_angles)
    b = np.asarray(tensions) @ np.stack([np.cos(ang), np.sin(ang)], axis=-1)
    kappa = design.muscle_offset * np.linalg.norm(b) / design.flexural_rigidity
    theta = kappa * design.backbone_length
    stretch = 1.0 - shortened * np.sum(tensions) / design.axial_rigidity
    d = b / np.linalg.norm(b)
    lateral = (1.0 - math.cos(theta)) / kappa
    return stretch * np.array([d[0] * lateral, d[1] * lateral, math.sin(theta) / kappa])


@pytest.fixture(scope="module")
def ours():
    out = {}
    for name, (p, f) in CASES.items():
        out[name] = solve_rod(D, np.array(p), tip_force_n=np.array(f) if any(f) else None)
    return out


@pytest.fixture(scope="module")
def runs(ours):
    """PyElastica at rest, by (case, clamp, elements), computed once."""
    cache = {}

    def run(name, elements, clamp="matched"):
        key = (name, clamp, elements)
        if key not in cache:
            cache[key] = relax(D, tensions=ours[name].forces_n, tip_force_n=CASES[name][1],
                               elements=elements, clamp=clamp)
            # At rest: the tip moved < 0.1 um in the last time constant of the first
            # bending mode (~40 ms), and no node is faster than 10 um/s.
            assert cache[key].at_rest, cache[key]
            assert cache[key].tip_speed_m_per_s < 1e-5, cache[key]
        return cache[key]

    return run


def _error(tip, ref):
    """Tip distance as a fraction of the reference's deflection."""
    return float(np.linalg.norm(tip - ref) / np.linalg.norm(ref - TOP))


def test_one_muscle_converges_to_the_rod_at_second_order(ours, runs):
    ref = ours["one muscle"].tip_m
    tips = [runs("one muscle", n).tip_m for n in (10, 20, 40)]
    errors = [_error(t, ref) for t in tips]
    assert errors[-1] < 0.01                     # the target
    assert errors[0] > errors[1] > errors[2]
    assert 3.5 < halving_ratio(*tips) < 4.5   # 2**2 per halving
    # With the h^2 term removed PyElastica and softcath agree far inside the target.
    assert _error(extrapolate(tips[1], tips[2]), ref) < 1e-3


def test_one_muscle_is_the_guided_arc(ours, runs):
    """The rod is the closed-form arc of its tensions (curvature a|F|/EI, length shortened
    by sum F / EA); PyElastica's rod under those tensions is too."""
    tau = ours["one muscle"].forces_n
    arc = arc_tip(D, tau)
    assert _error(ours["one muscle"].tip_m, arc) < 1e-6
    elastica = extrapolate(runs("one muscle", 20).tip_m, runs("one muscle", 40).tip_m)
    assert _error(elastica, arc) < 1e-3
    # The shortening is part of it: the arc of the unshortened length is further off.
    unshortened = arc_tip(D, tau, shortened=False)
    assert _error(unshortened, arc) > 0.01


def test_two_muscles_match(ours, runs):
    ref = ours["two muscles"].tip_m
    assert np.count_nonzero(ours["two muscles"].forces_n > 0.1) == 2
    tips = [runs("two muscles", n).tip_m for n in (20, 40)]
    assert _error(tips[1], ref) < 0.01
    assert _error(tips[1], ref) < _error(tips[0], ref)
    assert _error(extrapolate(*tips), ref) < 1e-3
    assert _error(ref, arc_tip(D, ours["two muscles"].forces_n)) < 1e-6


def test_tip_force_matches(ours, runs):
    pose = ours["tip force"]
    tips = [runs("tip force", n) for n in (10, 20)]
    assert _error(tips[1].tip_m, pose.tip_m) < 0.01
    assert _error(extrapolate(tips[0].tip_m, tips[1].tip_m), pose.tip_m) < 1e-3
    # The catheter tip (the rigid link's end, where the force acts) as well.
    cat = extrapolate(tips[0].catheter_tip_m, tips[1].catheter_tip_m)
    assert float(np.linalg.norm(cat - pose.catheter_tip_m)
                 / np.linalg.norm(pose.catheter_tip_m - CATHETER_TOP)) < 1e-3


def test_pyelastica_own_clamp_is_first_order(ours, runs):
    """Clamped at its first node PyElastica's rod lacks half an element of bending at
    each end: its error halves (not quarters) per halving, which is why a rod of 30
    elements comes to rest several per cent short of the deflection."""
    ref = ours["tip force"].tip_m
    e10, e20 = (_error(runs("tip force", n, clamp="node").tip_m, ref) for n in (10, 20))
    m20 = _error(runs("tip force", 20).tip_m, ref)
    assert 1.6 < e10 / e20 < 2.4
    assert e20 > 10 * m20


def test_blocked_tip_force_holds_pyelastica_on_the_axis(runs):
    """Section 5.3's contact: R at 827 kPa and the lateral force softcath finds holding the
    catheter tip on the axis. PyElastica's rod under that force and those tensions
    puts the catheter tip where softcath's does, within 1 % of the free tip's
    distance from the axis (24.7 mm: within 0.25 mm; measured 0.02 mm)."""
    held = blocked_tip_force(D, np.array([827e3, 0.0, 0.0]))
    assert held.converged
    free = float(np.hypot(*held.free.catheter_tip_m[:2]))
    for n in (20, 40):
        rest = relax(D, tensions=held.blocked.forces_n, tip_force_n=held.blocked_force_vector_n,
                     elements=n)
        assert rest.at_rest and rest.tip_speed_m_per_s < 1e-5, rest
        cat = held.blocked.catheter_tip_m
        assert float(np.linalg.norm(rest.catheter_tip_m - cat)) < 0.01 * free
        assert float(np.linalg.norm(rest.tip_m - held.blocked.tip_m)) < 0.01 * free
