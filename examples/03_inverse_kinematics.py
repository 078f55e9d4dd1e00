"""Inverse kinematics: a point of the camera's front view -> muscle pressures.

Shows ``softcath.inverse.get_solver`` / ``IKSolver.solve`` with the paper's
method (section 5.1: the hexagon of Fig. 21, sector decomposition eq. (18),
look-up tables) and the model-based one (Newton on forward kinematics, the
remedy section 5.2 suggests), each answer checked by an independent
``solve_pose`` call; then a thumb-stick position (section 5.2, +-512 units)
and a target outside the workspace, moved onto its boundary (Fig. 25).
Prints mm and kPa; nothing is written to disk.

Run:  python examples/03_inverse_kinematics.py
"""

import numpy as np

from softcath import PAPER_PROTOTYPE
from softcath.control import StickMapping
from softcath.inverse import get_solver
from softcath.kinematics import solve_pose
from softcath.units import KPA, MM, UM  # x / MM: metres in mm; 6 * MM: 6 mm in metres

design = PAPER_PROTOTYPE
# Built once per design: samples forward kinematics for the tables (about a
# second), then kept in the user's cache directory ($SOFTCATH_CACHE_DIR).
solver = get_solver(design)


def report(label, target_m, method):
    res = solver.solve(target_m, method)
    # Check the answer with forward kinematics, independently of the solver.
    tip = solve_pose(design, res.pressures_pa).tip_m
    miss = float(np.linalg.norm(tip[:2] - res.reached_m))
    print(f"{label:<22}{method:<7}{res.sector_name:<5}"
          + "".join(f"{p / KPA:>8.1f}" for p in res.pressures_pa)
          + f"{tip[0] / MM:>8.3f}{tip[1] / MM:>8.3f}{miss / MM:>10.4f}  clamped={res.clamped}")
    return res


print(f"{'target':<22}{'method':<7}{'pair':<5}{'R_kPa':>8}{'G_kPa':>8}{'B_kPa':>8}"
      f"{'x_mm':>8}{'y_mm':>8}{'miss_mm':>10}")
target = np.array([6.0, -4.0]) * MM                     # (6, -4) mm, in metres
for method in ("paper", "model"):
    report("(6, -4) mm", target, method)

# A thumb-stick sample: one unit is the farthest hexagon vertex / 512 (section 5.2).
stick = StickMapping(solver.stick_scale_m())
stick_target = stick.target_m(200, -100)
print(f"\nstick (200, -100) -> target ({stick_target[0] / MM:.2f}, "
      f"{stick_target[1] / MM:.2f}) mm, {solver.stick_scale_m() / UM:.1f} um per unit")
report("stick (200, -100)", stick_target, "model")

# A corner of the stick's square lies outside the workspace: the target is
# moved onto the boundary along the line to the origin (Fig. 25).
res = report("stick (512, 512)", stick.target_m(512, 512), "model")
print(f"asked ({res.target_m[0] / MM:.2f}, {res.target_m[1] / MM:.2f}) mm, reached "
      f"({res.reached_m[0] / MM:.2f}, {res.reached_m[1] / MM:.2f}) mm")
