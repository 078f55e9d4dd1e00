"""Forward kinematics: pressures in R, G, B -> tip position, with the paper's Table 1.

Shows ``softcath.kinematics.solve_pose`` (section 4 of the paper): one muscle
at 689.4 kPa and the muscle-beam equilibrium iterations of Table 1 (paper:
22.8 mm on the first pass, 20.4 mm converged), a two-muscle pose (eq. (14)-(15),
resultant moment), and a batch of pressure triples through the same call.
Prints lengths in mm and pressures in kPa; nothing is written to disk.

Run:  python examples/02_forward_kinematics.py
"""

import numpy as np

from softcath import PAPER_SCHEME
from softcath.kinematics import solve_pose
from softcath.paper import paper
from softcath.units import KPA, MM  # x / MM: metres in mm; x / KPA: Pa in kPa

# The paper's scheme (eq. (10), section 4) with the values that reproduce Table 1.
design = PAPER_SCHEME

# 1. Table 1: muscle R alone at 689.4 kPa (pressures are Pa, order R, G, B).
pose = solve_pose(design, [689.4 * KPA, 0.0, 0.0])
eq = pose.equilibria[0]                  # R's muscle-beam equilibrium (None for unused muscles)
print("Table 1, R at 689.4 kPa (paper: 22.8 mm first pass, "
      f"{paper('table1.final.deflection').value} mm converged)")
print(f"{'step':>4}{'F_N':>8}{'contraction_mm':>16}{'delta_e_mm':>12}{'F*_N':>8}")
for k, step in enumerate(eq.iterations, start=1):
    print(f"{k:>4}{step.force_n:>8.3f}{step.contraction_m / MM:>16.3f}"
          f"{step.deflection_m / MM:>12.3f}{step.force_star_n:>8.3f}")
print(f"converged={eq.converged} after {eq.n_iterations} steps, |F*-F| = {eq.residual:.1e} N")
print(f"tip_mm = {np.round(pose.tip_m / MM, 2)}, "
      f"deflection_mm = {float(pose.deflection_m) / MM:.2f}")

# 2. Two muscles: G at 413 kPa and B at 689.4 kPa. Their moments add as vectors
#    (eq. (14)); the resultant sets the bending plane (eq. (15)).
pair = solve_pose(design, [0.0, 413 * KPA, 689.4 * KPA])
print(f"\nG 413 kPa + B 689.4 kPa: tip_mm = {np.round(pair.tip_m / MM, 2)}, "
      f"equivalent force {float(pair.equivalent_force_n):.3f} N, converged={bool(pair.converged)}")

# 3. A batch: (N, 3) pressures in one call; polylines=False keeps only the tips.
levels = np.linspace(0.0, design.max_pressure, 4)              # 0 .. 827 kPa
r, g = np.meshgrid(levels, levels, indexing="ij")
batch = np.column_stack([r.ravel(), g.ravel(), np.zeros(r.size)])
tips = solve_pose(design, batch, polylines=False)
print(f"\nbatch of {len(batch)} (R, G) pairs, all converged: {bool(tips.converged.all())}")
print(f"{'R_kPa':>7}{'G_kPa':>7}{'x_mm':>8}{'y_mm':>8}{'z_mm':>8}")
for p, tip in zip(batch, tips.tip_m, strict=True):
    print(f"{p[0] / KPA:>7.0f}{p[1] / KPA:>7.0f}" + "".join(f"{c / MM:>8.2f}" for c in tip))
