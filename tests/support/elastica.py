"""The rod model's backbone rebuilt in PyElastica: the same rod and loads, relaxed to rest.

PyElastica (M. Gazzola, L. H. Dudte, A. G. McCormick, L. Mahadevan, "Forward
and inverse problems in the mechanics of soft filaments", R. Soc. Open Sci.
5, 2018; GazzolaLab/PyElastica) integrates the Cosserat rod's dynamics; its
rest state under damping is the rod's statics, an independent solution of the
problem :func:`softcath.kinematics.solve_rod` solves. Four things have to be
the same for the comparison to mean anything:

* **The constitutive law.** PyElastica's rod is incompressible: its internal
  force is ``Q^T S sigma / e`` and its couple ``B kappa / e^3`` (``e`` the
  dilatation, ``sigma`` and ``kappa`` per reference length). softcath's rod is
  linear in the same strains (``n_3 = EA eps``, ``m = EI u``). With the
  muscles' 1-1.5 N on EA = 38 N the backbone shortens by 2.6-3.9 %, so the
  two laws differ by ``e^3`` (8-13 %) in bending. :class:`LinearLaw` gives
  PyElastica's rod softcath's law by setting ``S = S_0 e`` and
  ``B = B_0 e^3`` from the current dilatations every step (a lag of one step;
  at rest the law is exact). Shear, which softcath's rod neglects, is made
  stiff (``shear_rigidity``, 1000 N by default): at rest the tendons pull
  along the tangent and carry no shear, and a tip force F adds ``F L / GA``,
  0.002 mm for 0.05 N (0.03 % of its deflection).
* **The clamp.** PyElastica clamps a node and the first element's director,
  and bends at the nodes between elements (each spring standing for one
  element length). Clamped at its first node the rod has bending springs
  over ``[dl/2, L - dl/2]`` only: first order in the element length, a few
  per cent of the deflection at 30-50 elements. ``clamp="matched"`` puts the
  first node ``dl/2`` below the base and adds an element, so the ``n``
  springs sit at the midpoints ``dl/2, 3dl/2, ..., L - dl/2`` of ``n``
  elements of ``[0, L]`` (the midpoint rule: second order), and the guided
  tip is the midpoint of the last element; the half of the clamped element
  below the base is made rigid in stretch and shear (its stiffness doubled,
  so the physical half keeps the rod's compliance). ``clamp="node"`` is
  PyElastica's own placement, kept to show the first-order error.
* **The tendons.** Each muscle is a tendon of prescribed tension ``tau`` at
  the offset ``r_i`` in the cross-section, threaded through a guide on every
  element (at the element's midpoint, ``x_c + Q^T r_i``) and attached at the
  guided tip; the base anchor is on the ground. :class:`GuidedTendons`
  recomputes the path from the current configuration every step: a straight
  run between consecutive guides pulls each guide along its two runs,
  ``tau (t_k - t_{k-1})``, and the tip attachment back along the last run,
  ``-tau t_last``; each guide's force acts at its offset point, so the
  element gets the force (half on each node) and its moment about the
  element's centre. These are the tendon loads of Rucker & Webster's statics
  (IEEE Trans. Robotics 27(6), 2011) for a discretised path, and they are the
  gradient of ``tau x (path length)``: a conservative, self-equilibrated
  load, not a compressive tip force (which would make a follower column).
* **The tip wrench.** A force on the catheter tip, a rigid link of
  ``design.tip_link_length`` along the last element's axis: the force at the
  guided tip plus its moment about it, ``(l d_3) x F``, from the current
  director (:class:`TipLoad`).

Dynamics only serve to reach rest. Masses and inertias are chosen for that:
the rotational inertia of an element is raised to that of a rod as thick as
the element is long, so that no rotational mode is stiffer than the
translational ones, and the uniform damping (``AnalyticalLinearDamper``) is
twice the first bending mode's frequency (critical for the slowest mode).
:func:`relax` runs until the tip moves less than ``rest_tolerance`` over one
time constant of that mode and reports the velocities it stopped at.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np
from elastica import (
    AnalyticalLinearDamper,
    BaseSystemCollection,
    Constraints,
    CosseratRod,
    Damping,
    Forcing,
    NoForces,
    OneEndFixedBC,
    PositionVerlet,
)

from softcath.design import EndEffectorDesign

__all__ = ["ElasticaRest", "relax", "GuidedTendons", "LinearLaw", "TipLoad", "extrapolate",
           "halving_ratio", "CASES", "study"]

#: The compared loads: name -> pressures (Pa, R G B), force on the catheter tip (N, base
#: frame). Table 1's pressure; Fig. 18's pair; a lateral tip force of the size of
#: section 4's "0.1 N at the tip gives about 15 mm".
CASES = {
    "one muscle": ((689.4e3, 0.0, 0.0), (0.0, 0.0, 0.0)),
    "two muscles": ((413e3, 689.4e3, 0.0), (0.0, 0.0, 0.0)),
    "tip force": ((0.0, 0.0, 0.0), (0.0, 0.05, 0.0)),
}

#: Mass per unit length (kg/m): arbitrary, the rest state does not depend on it.
_LINE_DENSITY = 1.0


class _Rod(BaseSystemCollection, Constraints, Forcing, Damping):
    """A PyElastica simulator with constraints, forcing and damping."""


def _element_frame(rod: CosseratRod, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Centre (3,) and directors Q (3, 3) (rows d1, d2, d3 in the lab) of element ``k``."""
    x = rod.position_collection
    return 0.5 * (x[:, k] + x[:, k + 1]), rod.director_collection[:, :, k]


@numba.njit(cache=True)
def _point_loads(x, q, ks, points, forces, ext_f, ext_t):
    """Add forces (3, m) acting at ``points`` (3, m) of elements ``ks`` (m,): half of each
    on the element's two nodes, and its moment about the element's centre as a torque
    in the element's frame (PyElastica's torques are body-frame)."""
    for j in range(ks.shape[0]):
        k = ks[j]
        arm0 = points[0, j] - 0.5 * (x[0, k] + x[0, k + 1])
        arm1 = points[1, j] - 0.5 * (x[1, k] + x[1, k + 1])
        arm2 = points[2, j] - 0.5 * (x[2, k] + x[2, k + 1])
        f0, f1, f2 = forces[0, j], forces[1, j], forces[2, j]
        c0 = arm1 * f2 - arm2 * f1
        c1 = arm2 * f0 - arm0 * f2
        c2 = arm0 * f1 - arm1 * f0
        for i in range(3):
            ext_f[i, k] += 0.5 * forces[i, j]
            ext_f[i, k + 1] += 0.5 * forces[i, j]
            ext_t[i, k] += q[i, 0, k] * c0 + q[i, 1, k] * c1 + q[i, 2, k] * c2


def _point_load(rod: CosseratRod, k: int, point: np.ndarray, force: np.ndarray) -> None:
    """One force (3,) at ``point`` of element ``k`` (:func:`_point_loads`)."""
    _point_loads(rod.position_collection, rod.director_collection, np.array([k]),
                 point.reshape(3, 1), force.reshape(3, 1), rod.external_forces,
                 rod.external_torques)


@numba.njit(cache=True)
def _tendon_loads(x, q, ks, tip_offset, offsets, tensions, ext_f, ext_t):
    """The guided tendons' loads (:class:`GuidedTendons`) for path elements ``ks``."""
    m = ks.shape[0]
    pts = np.empty((3, m + 1))
    forces = np.empty((3, m))
    runs = np.empty((3, m))
    for t in range(tensions.shape[0]):
        tau = tensions[t]
        if tau == 0.0:
            continue
        r0, r1 = offsets[0, t], offsets[1, t]
        # The anchor on the ground: the clamped element's centre, or with PyElastica's
        # own clamp (tip_offset > 0, ks[0] == 0) its first node; both at the base.
        for i in range(3):
            base = x[i, 0] if tip_offset > 0.0 else 0.5 * (x[i, 0] + x[i, 1])
            pts[i, 0] = base + r0 * q[0, i, 0] + r1 * q[1, i, 0]
        for j in range(m):
            k = ks[j]
            shift = tip_offset if (j == m - 1 and tip_offset > 0.0) else 0.0
            for i in range(3):
                pts[i, j + 1] = (0.5 * (x[i, k] + x[i, k + 1]) + shift * q[2, i, k]
                                 + r0 * q[0, i, k] + r1 * q[1, i, k])
        for j in range(m):
            n2 = 0.0
            for i in range(3):
                runs[i, j] = pts[i, j + 1] - pts[i, j]
                n2 += runs[i, j] ** 2
            inv = 1.0 / math.sqrt(n2)
            for i in range(3):
                runs[i, j] *= inv
        # Guide j is pulled along both of its runs, the tip attachment back along
        # the last; the anchor's pull goes to the ground.
        for j in range(m):
            for i in range(3):
                ahead = runs[i, j + 1] if j + 1 < m else 0.0
                forces[i, j] = tau * (ahead - runs[i, j])
        _point_loads(x, q, ks, pts[:, 1:], forces, ext_f, ext_t)


@dataclass(frozen=True)
class _Layout:
    """Where the guided part lies on the PyElastica rod's elements."""

    elements: int          #: PyElastica elements
    first_guide: int       #: element of the first guide after the base anchor
    tip_element: int       #: element carrying the guided tip
    tip_offset: float      #: axial position of the guided tip from that element's centre (m)
    element_length: float  #: m


def _layout(design: EndEffectorDesign, elements: int, clamp: str) -> tuple[_Layout, float]:
    """The PyElastica rod for ``elements`` over the guided length; and its base's z (m)."""
    dl = design.backbone_length / elements
    if clamp == "matched":
        return _Layout(elements + 1, 1, elements, 0.0, dl), -0.5 * dl
    if clamp == "node":
        return _Layout(elements, 0, elements - 1, 0.5 * dl, dl), 0.0
    raise ValueError(f"clamp must be 'matched' or 'node', got {clamp!r}")


def _guided_tip(rod: CosseratRod, lay: _Layout) -> tuple[np.ndarray, np.ndarray]:
    """Guided tip (3,) and its tangent d3 (3,)."""
    centre, q = _element_frame(rod, lay.tip_element)
    return centre + lay.tip_offset * q[2], q[2]


class GuidedTendons(NoForces):
    """Tendons of fixed tensions guided along the rod at body-frame offsets (module doc).

    ``offsets`` (3, m): each column a tendon's offset in the cross-section
    (d1, d2 components, m); ``tensions`` (m,) N.
    """

    def __init__(self, tensions, offsets, layout: _Layout):
        super().__init__()
        self.tensions = np.asarray(tensions, dtype=float)
        self.offsets = np.asarray(offsets, dtype=float)
        self.layout = layout
        # The path's elements: a guide at the centre of each, then (PyElastica's own
        # clamp) the attachment on the last node, carried by the last element.
        ks = list(range(layout.first_guide, layout.tip_element + 1))
        self.elements = np.array(ks + ([layout.tip_element] if layout.tip_offset else []))

    def apply_forces(self, system, time=0.0):
        _tendon_loads(system.position_collection, system.director_collection, self.elements,
                      self.layout.tip_offset, self.offsets, self.tensions,
                      system.external_forces, system.external_torques)

    def apply_torques(self, system, time=0.0):
        """Torques are added with the forces (:func:`_point_load`)."""


class TipLoad(NoForces):
    """A force (N, lab) on the catheter tip: the guided tip's force and the link's moment."""

    def __init__(self, force, link_length: float, layout: _Layout):
        super().__init__()
        self.force = np.asarray(force, dtype=float)
        self.link = float(link_length)
        self.layout = layout

    def apply_forces(self, system, time=0.0):
        tip, d3 = _guided_tip(system, self.layout)
        _point_load(system, self.layout.tip_element, tip + self.link * d3, self.force)

    def apply_torques(self, system, time=0.0):
        """Torques are added with the forces (:func:`_point_load`)."""


@numba.njit(cache=True)
def _scale_law(shear0, bend0, dilatation, voronoi_dilatation, shear, bend):
    """``S = S_0 e`` per element and ``B = B_0 e^3`` per Voronoi domain, in place."""
    for k in range(dilatation.shape[0]):
        for i in range(3):
            shear[i, i, k] = shear0[i, i, k] * dilatation[k]
    for k in range(voronoi_dilatation.shape[0]):
        e3 = voronoi_dilatation[k] ** 3
        for i in range(3):
            bend[i, i, k] = bend0[i, i, k] * e3


class LinearLaw(NoForces):
    """softcath's constitutive law on PyElastica's rod: ``S = S_0 e``, ``B = B_0 e^3``."""

    def __init__(self, shear0: np.ndarray, bend0: np.ndarray):
        super().__init__()
        self.shear0 = shear0
        self.bend0 = bend0

    def apply_forces(self, system, time=0.0):
        _scale_law(self.shear0, self.bend0, system.dilatation, system.voronoi_dilatation,
                   system.shear_matrix, system.bend_matrix)

    def apply_torques(self, system, time=0.0):
        """The law is set with the forces."""


@dataclass(frozen=True)
class ElasticaRest:
    """PyElastica's rod at rest."""

    tip_m: np.ndarray            #: (3,) end of the guided part
    catheter_tip_m: np.ndarray   #: (3,) end of the rigid link
    elements: int                #: over the guided length
    clamp: str
    steps: int
    simulated_s: float           #: simulated time
    tip_speed_m_per_s: float     #: fastest node at the end
    last_tip_motion_m: float     #: over the last time constant
    at_rest: bool


def relax(design: EndEffectorDesign, *, tensions=(0.0, 0.0, 0.0), tip_force_n=(0.0, 0.0, 0.0),
          elements: int = 40, clamp: str = "matched", shear_rigidity: float = 1000.0,
          rest_tolerance: float = 1e-7, max_time_constants: float = 200.0,
          cfl: float = 0.4, linear_law: bool = True) -> ElasticaRest:
    """Relax PyElastica's rod under prescribed tendon tensions (N, R G B) and a tip force.

    ``rest_tolerance`` (m): at rest when the guided tip moves less than this over
    one time constant of the first bending mode; at most ``max_time_constants``
    of them are simulated. ``linear_law=False`` keeps PyElastica's own
    (incompressible) law, for the study of what the law changes.
    """
    lay, z0 = _layout(design, elements, clamp)
    dl = lay.element_length
    length = lay.elements * dl
    ei, gj, ea = design.flexural_rigidity, design.torsional_rigidity, design.axial_rigidity
    # Any radius and density: the law, masses and inertias are set below.
    radius = 1e-3
    area = math.pi * radius ** 2
    rod = CosseratRod.straight_rod(
        lay.elements, np.array([0.0, 0.0, z0]), np.array([0.0, 0.0, 1.0]),
        np.array([1.0, 0.0, 0.0]), length, radius, _LINE_DENSITY / area,
        youngs_modulus=ei / (area * radius ** 2 / 4.0), shear_modulus=gj / (area * radius ** 2))
    shear0 = np.zeros((3, 3, lay.elements))
    shear0[0, 0] = shear0[1, 1] = shear_rigidity
    shear0[2, 2] = ea
    if clamp == "matched":
        shear0[..., 0] *= 2.0          # only the upper half of the clamped element is rod
    bend0 = np.zeros((3, 3, lay.elements - 1))
    bend0[0, 0] = bend0[1, 1] = ei
    bend0[2, 2] = gj
    rod.shear_matrix[:] = shear0
    rod.bend_matrix[:] = bend0
    m_el = _LINE_DENSITY * dl
    inertia = m_el * dl ** 2 / 4.0     # a rod as thick as its element is long
    rod.mass_second_moment_of_inertia[:] = 0.0
    rod.inv_mass_second_moment_of_inertia[:] = 0.0
    for i in range(3):
        rod.mass_second_moment_of_inertia[i, i] = inertia
        rod.inv_mass_second_moment_of_inertia[i, i] = 1.0 / inertia

    stiff = max(shear_rigidity, 2.0 * ea)
    dt = cfl * dl * math.sqrt(_LINE_DENSITY / stiff)
    omega1 = (1.875 / design.backbone_length) ** 2 * math.sqrt(ei / _LINE_DENSITY)
    sim = _Rod()
    sim.append(rod)
    sim.constrain(rod).using(OneEndFixedBC, constrained_position_idx=(0,),
                             constrained_director_idx=(0,))
    if linear_law:
        sim.add_forcing_to(rod).using(LinearLaw, shear0=shear0, bend0=bend0)
    if np.any(np.asarray(tensions)):
        ang = np.asarray(design.muscle_angles)
        offsets = design.muscle_offset * np.stack([np.cos(ang), np.sin(ang), np.zeros(3)])
        sim.add_forcing_to(rod).using(GuidedTendons, tensions=tensions, offsets=offsets,
                                      layout=lay)
    if np.any(np.asarray(tip_force_n)):
        sim.add_forcing_to(rod).using(TipLoad, force=tip_force_n,
                                      link_length=design.tip_link_length, layout=lay)
    sim.dampen(rod).using(AnalyticalLinearDamper, uniform_damping_constant=2.0 * omega1,
                          time_step=dt)
    sim.finalize()
    stepper = PositionVerlet()
    window = max(1, int(round(1.0 / (omega1 * dt))))
    time = np.float64(0.0)
    last = _guided_tip(rod, lay)[0].copy()
    steps, motion, at_rest = 0, math.inf, False
    while steps < max_time_constants * window:
        for _ in range(window):
            time = stepper.step(sim, time, np.float64(dt))
        steps += window
        tip = _guided_tip(rod, lay)[0]
        if not np.all(np.isfinite(tip)):
            break
        motion = float(np.linalg.norm(tip - last))
        last = tip.copy()
        if motion < rest_tolerance:
            at_rest = True
            break
    tip, d3 = _guided_tip(rod, lay)
    speed = float(np.max(np.linalg.norm(rod.velocity_collection, axis=0)))
    return ElasticaRest(tip_m=tip.copy(), catheter_tip_m=tip + design.tip_link_length * d3,
                        elements=elements, clamp=clamp, steps=steps, simulated_s=float(time),
                        tip_speed_m_per_s=speed, last_tip_motion_m=motion, at_rest=at_rest)


def extrapolate(coarse: np.ndarray, fine: np.ndarray, order: int = 2) -> np.ndarray:
    """Richardson's extrapolation of results at ``n`` and ``2n`` elements of error ``h^order``."""
    return fine + (fine - coarse) / (2.0 ** order - 1.0)


def halving_ratio(t1: np.ndarray, t2: np.ndarray, t3: np.ndarray) -> float:
    """``|t1 - t2| / |t2 - t3|`` for results at n, 2n, 4n elements (2^order)."""
    return float(np.linalg.norm(t1 - t2) / np.linalg.norm(t2 - t3))


def study(design: EndEffectorDesign | None = None, elements=(10, 20, 40, 80), out=print) -> dict:
    """The agreement and convergence tables of docs/kinematics.md, as markdown through ``out``.

    Run from ``tests/``: ``PYTHONPATH=../src python -m support.elastica`` (minutes).
    """
    import time

    from softcath import PAPER_PROTOTYPE
    from softcath.kinematics import solve_rod

    design = PAPER_PROTOTYPE if design is None else design
    top = np.array([0.0, 0.0, design.backbone_length])
    rows = {}
    for name, (p, f) in CASES.items():
        ours = solve_rod(design, np.array(p), tip_force_n=np.array(f) if any(f) else None)
        defl = float(np.linalg.norm(ours.tip_m - top))
        row = {"ours_mm": defl * 1e3, "forces_n": [float(t) for t in ours.forces_n]}
        for clamp in ("matched", "node"):
            for law in (True, False):
                if not law and clamp == "node":
                    continue
                ns = elements if law else elements[-2:-1]
                tips = []
                for n in ns:
                    t0 = time.process_time()
                    r = relax(design, tensions=ours.forces_n, tip_force_n=f, elements=n,
                              clamp=clamp, linear_law=law)
                    tips.append(r.tip_m)
                    err = float(np.linalg.norm(r.tip_m - ours.tip_m)) / defl
                    key = f"{clamp}{'' if law else '-own-law'}"
                    row.setdefault(key, []).append(
                        {"elements": n, "deflection_mm": float(np.linalg.norm(r.tip_m - top)) * 1e3,
                         "error_pct": 100 * err, "at_rest": r.at_rest, "steps": r.steps,
                         "cpu_s": time.process_time() - t0})
                    out(f"  {name} {key} n={n}: {row[key][-1]}")
                if law and len(tips) >= 2:
                    order = 2 if clamp == "matched" else 1
                    ext = extrapolate(tips[-2], tips[-1], order)
                    row[f"{clamp}-extrapolated"] = {
                        "deflection_mm": float(np.linalg.norm(ext - top)) * 1e3,
                        "error_pct": 100 * float(np.linalg.norm(ext - ours.tip_m)) / defl}
        rows[name] = row
    out("\n| case | softcath (mm) | PyElastica, " + f"{elements[-1]} el. (mm) | difference "
        "| extrapolated (mm) | difference |\n|---|---|---|---|---|---|")
    for name, row in rows.items():
        last, ext = row["matched"][-1], row["matched-extrapolated"]
        out(f"| {name} | {row['ours_mm']:.3f} | {last['deflection_mm']:.3f} | "
            f"{last['error_pct']:.3f} % | {ext['deflection_mm']:.3f} | {ext['error_pct']:.4f} % |")
    out("\n| elements | " + " | ".join(f"{n}: matched / node clamp" for n in CASES) + " |")
    out("|---|" + "---|" * len(CASES))
    for i, n in enumerate(elements):
        cells = [f"{rows[c]['matched'][i]['error_pct']:.3f} % / "
                 f"{rows[c]['node'][i]['error_pct']:.2f} %" for c in CASES]
        out(f"| {n} | " + " | ".join(cells) + " |")
    return rows


if __name__ == "__main__":
    import json
    import sys

    result = study()
    if "--json" in sys.argv:
        print(json.dumps(result, indent=1))
