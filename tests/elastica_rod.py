"""The rod model's statics in PyElastica: an independent Cosserat-rod code for the tests.

PyElastica (M. Gazzola et al., "Forward and inverse problems in the
mechanics of soft filaments", R. Soc. Open Sci. 5, 2018) integrates the
dynamics of a Cosserat rod; with damping its end state is the static
equilibrium. The rod here has the design's EI, GJ and EA (set on the rod's
matrices directly; shear made stiff, the rod model being shear-free), clamped
at the base. Each muscle is a tendon: a polyline through points at the
offset ``a`` from the element centres (the outer spring's coils guide it),
anchored at the base and ending at the tip; its tension, the MPAM law's at
the polyline's current length, pulls every vertex along the two polyline
segments that meet there, and each vertex force goes to the rod as forces on
the element's two nodes and a couple about its centre. A tip force acts at
the catheter tip (a rigid link along the last element's tangent).

Only the tendon load is written here; the rod, its integrator and its
boundary condition are PyElastica's.
"""

from __future__ import annotations

import elastica as ea
import numpy as np

from softcath.kinematics.rod import rod_law


class _TendonForces(ea.NoForces):
    """Guided tendons with length-dependent tension, and a force on the catheter tip."""

    def __init__(self, offsets, law, lengths_scale, tip_force, link, ramp_time):
        super().__init__()
        self.offsets = np.asarray(offsets)      # (3, 3) material-frame offsets
        self.law = law                          # mpam lengths (3,) -> tensions (3,)
        self.scale = lengths_scale              # polyline length -> MPAM length
        self.tip_force = np.asarray(tip_force, dtype=float)
        self.link = link
        self.ramp = ramp_time
        self.torques = None
        self.tensions = np.zeros(3)
        self.fibre_lengths = np.zeros(3)

    def apply_forces(self, system, time=0.0):
        x = system.position_collection            # (3, n+1)
        q = system.director_collection            # (3, 3, n): rows d1, d2, d3
        n = q.shape[2]
        ramp = min(1.0, time / self.ramp) if self.ramp > 0 else 1.0
        levers, polylines = _polylines(x, q, self.offsets)
        seg = [np.diff(pts, axis=1) for pts in polylines]
        seg_len = [np.linalg.norm(d, axis=0) for d in seg]
        self.fibre_lengths = np.array([sl.sum() for sl in seg_len])
        # The tensions and the tip force are ramped in (no shock to settle out).
        self.tensions = ramp * self.law(self.fibre_lengths * self.scale)
        forces = np.zeros_like(x)
        torques = np.zeros((3, n))                # lab frame, converted below
        for i in range(3):
            unit = seg[i] / seg_len[i]
            tau = self.tensions[i]
            # Vertex forces: the tension toward both neighbours (the base anchor is ground).
            f_vert = np.zeros_like(polylines[i])
            f_vert[:, :-1] += tau * unit
            f_vert[:, 1:] -= tau * unit
            fe = f_vert[:, 1:-1]                   # at the element centres' tendon points
            forces[:, :-1] += 0.5 * fe
            forces[:, 1:] += 0.5 * fe
            torques += np.cross(levers[i], fe, axis=0)
            f_end = f_vert[:, -1]                  # the termination at the tip
            forces[:, -1] += f_end
            torques[:, -1] += np.cross(levers[i][:, -1], f_end)
        if np.any(self.tip_force):
            f = ramp * self.tip_force
            forces[:, -1] += f
            torques[:, -1] += np.cross(self.link * q[2, :, -1], f)
        system.external_forces += forces
        self.torques = torques

    def apply_torques(self, system, time=0.0):
        if self.torques is None:
            return
        q = system.director_collection
        system.external_torques += np.einsum("ijk,jk->ik", q, self.torques)


class _Sim(ea.BaseSystemCollection, ea.Constraints, ea.Forcing, ea.Damping):
    pass


def elastica_tip(design, pressures_pa, tip_force_n=(0.0, 0.0, 0.0), *, mpam_model="ideal",
                 elements=30, final_time=0.3, dt=6e-6, damping=200.0):
    """Catheter tip, guided tip and tensions of the PyElastica rod at rest (after damping).

    Returns ``(tip (3,), catheter_tip (3,), tensions (3,), fibre_lengths (3,), moved)``;
    ``moved`` is the tip's motion over the last tenth of the run (m), which says
    whether the rod had come to rest.
    """
    length = design.backbone_length
    ei, gj, ea_ = design.flexural_rigidity, design.torsional_rigidity, design.axial_rigidity
    # Mass and inertia only set how the rod gets to rest: a thick rod (5 mm) allows a
    # larger stable time step; its statics are the matrices set below.
    radius, density = 5e-3, 1000.0
    rod = ea.CosseratRod.straight_rod(elements, np.zeros(3), np.array([0.0, 0.0, 1.0]),
                                      np.array([1.0, 0.0, 0.0]), length, radius, density,
                                      youngs_modulus=1e6, shear_modulus=1e6 / 3)
    rod.bend_matrix[0, 0, :] = ei
    rod.bend_matrix[1, 1, :] = ei
    rod.bend_matrix[2, 2, :] = gj
    rod.shear_matrix[0, 0, :] = 10.0 * ea_
    rod.shear_matrix[1, 1, :] = 10.0 * ea_
    rod.shear_matrix[2, 2, :] = ea_
    sim = _Sim()
    sim.append(rod)
    sim.constrain(rod).using(ea.OneEndFixedBC, constrained_position_idx=(0,),
                             constrained_director_idx=(0,))
    ang = np.asarray(design.muscle_angles)
    offsets = design.muscle_offset * np.stack([np.cos(ang), np.sin(ang), np.zeros(3)], axis=-1)
    law = rod_law(design, mpam_model).at_pressures(np.asarray(pressures_pa, dtype=float))
    sim.add_forcing_to(rod).using(_TendonForces, offsets=offsets, law=law.tension,
                                  lengths_scale=design.muscle.length / length,
                                  tip_force=tip_force_n, link=design.tip_link_length,
                                  ramp_time=0.2 * final_time)
    # Damping (1/s) of about twice the first bending mode's frequency: overdamped.
    sim.dampen(rod).using(ea.AnalyticalLinearDamper, uniform_damping_constant=damping,
                          time_step=dt)
    sim.finalize()
    steps = int(round(final_time / dt))
    stepper = ea.PositionVerlet()
    first = int(0.9 * steps)
    ea.integrate(stepper, sim, first * dt, first, progress_bar=False)
    before = rod.position_collection[:, -1].copy()
    ea.integrate(stepper, sim, (steps - first) * dt, steps - first, restart_time=first * dt,
                 progress_bar=False)
    tip = rod.position_collection[:, -1].copy()
    cat = tip + design.tip_link_length * rod.director_collection[2, :, -1]
    lengths = np.array([np.linalg.norm(np.diff(pts, axis=1), axis=0).sum()
                        for pts in _polylines(rod.position_collection,
                                              rod.director_collection, offsets)[1]])
    tensions = law.tension(lengths * design.muscle.length / length)
    return tip, cat, tensions, lengths, float(np.linalg.norm(tip - before))


def _polylines(x, q, offsets):
    """Levers ``Q^T r`` (3, n) and tendon polylines (3, n+2) of the three muscles."""
    mid = 0.5 * (x[:, :-1] + x[:, 1:])
    levers, lines = [], []
    for r in offsets:
        lever = np.einsum("jik,j->ik", q, r)
        levers.append(lever)
        lines.append(np.concatenate([(x[:, 0] + r)[:, None], mid + lever,
                                     (x[:, -1] + lever[:, -1])[:, None]], axis=1))
    return levers, lines
