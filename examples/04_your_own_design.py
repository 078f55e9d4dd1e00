"""Your own design: start from the paper's prototype, change it, save it, compare workspaces.

Shows ``PAPER_SCHEME.replace`` / ``MuscleGeometry.replace`` (frozen SI
dataclasses, validated again on every change), ``save_design`` and
``load_design`` (TOML in mm, kPa and degrees), and ``workspace`` (section 5.1:
the tip's reach over all muscle pairs and the hexagon of Fig. 21) for the
paper's device and a variant with a shorter muscle, a steeper braid and a
larger muscle offset. Writes ``04_my_design.toml`` and ``04_workspaces.png``.

Run:  python examples/04_your_own_design.py [OUTPUT_DIR]
Files go to OUTPUT_DIR, else $SOFTCATH_EXAMPLES_OUT, else out/examples/.
"""

import os
import sys
from pathlib import Path

import numpy as np

from softcath import PAPER_SCHEME
from softcath.design import design_to_dict, load_design, save_design
from softcath.kinematics import workspace
from softcath.plotting import legend_below, pyplot, save_figure
from softcath.units import DEG, MM  # x / MM: metres in mm; 30 * DEG: degrees in radians

out_dir = Path(sys.argv[1] if len(sys.argv) > 1
               else os.environ.get("SOFTCATH_EXAMPLES_OUT", "out/examples"))

# Fields are SI: 40 * MM is 0.040 m, 30 * DEG is 30 degrees in radians. A value out of range
# (say a braid angle at or above the 54.7 deg locking angle) raises InputError.
muscle = PAPER_SCHEME.muscle.replace(length=40 * MM, braid_angle=30 * DEG)
mine = PAPER_SCHEME.replace(muscle=muscle, muscle_offset=5.0 * MM)

path = out_dir / "04_my_design.toml"
path.parent.mkdir(parents=True, exist_ok=True)
save_design(mine, path, header="A variant of the paper's prototype (examples/04).")
loaded = load_design(path)                 # the file speaks mm, kPa and degrees
# Equal in the file's units (the file rounds to 15 significant digits).
same = design_to_dict(loaded) == design_to_dict(mine)
print(f"saved {path}; read back the same: {same}")

plt = pyplot()
fig, ax = plt.subplots(figsize=(5.5, 5.5))
print(f"{'design':<10}{'A_R_mm':>8}{'max_radial_mm':>15}{'max_deflection_mm':>19}  converged")
for label, design in (("paper", PAPER_SCHEME), ("mine", loaded)):
    # 25 x 25 pressures per muscle pair (the command line's default is 58).
    ws = workspace(design, samples=25)
    print(f"{label:<10}{ws.A_m[0] / MM:>8.2f}{ws.max_radial_m / MM:>15.2f}"
          f"{ws.max_deflection_m / MM:>19.2f}  {ws.converged}")
    hexagon = np.vstack([ws.hexagon_m, ws.hexagon_m[:1]]) / MM      # close the outline
    line, = ax.plot(hexagon[:, 0], hexagon[:, 1], label=f"{label}: hexagon (Fig. 21)")
    ax.plot(ws.projected_m[:, 0] / MM, ws.projected_m[:, 1] / MM, ".", ms=1,
            color=line.get_color(), alpha=0.3)
ax.set(xlabel="x (mm)", ylabel="y (mm)", aspect="equal", title="front-view workspace")
ax.grid(alpha=0.3)
legend_below(ax)  # under the axes: inside it would hide a hexagon corner
fig.tight_layout()
print("plot:", save_figure(fig, out_dir / "04_workspaces.png"))
