"""The four MPAM models for the paper's 45 mm muscle: contraction against pressure.

Shows ``softcath.mpam.get_model`` and a model's ``contraction`` and ``state``
(section 3 of the paper; Figs. 6-7 are this kind of curve, Table 1 gives the
two reference points at 689.4 kPa: 7.6 mm free and 6.9 mm under 1.69 N).

Run:  python examples/01_mpam_curves.py [OUTPUT_DIR]
The plot goes to OUTPUT_DIR, else $SOFTCATH_EXAMPLES_OUT, else out/examples/.
"""

import os
import sys
from pathlib import Path

import numpy as np

from softcath import PAPER_SCHEME
from softcath.mpam import MODELS, get_model
from softcath.paper import condition, paper
from softcath.plotting import pyplot, save_figure
from softcath.units import KPA, MM

out_dir = Path(sys.argv[1] if len(sys.argv) > 1
               else os.environ.get("SOFTCATH_EXAMPLES_OUT", "out/examples"))
# The paper-scheme reproduction's muscle: the values with which the section 3.1
# model gives Table 1 (the physical default, PAPER_PROTOTYPE, uses braid-energy).
muscle = PAPER_SCHEME.muscle                 # SI: metres, pascals
p = condition("p_100psi") * KPA                # 689.4 kPa -> Pa (Table 1's pressure)
load = condition("load_table1")                 # 1.69 N, Table 1's first load

print(f"45 mm MPAM at {p / KPA:.1f} kPa (paper: {paper('mpam.free_contraction').value} mm "
      f"free, {paper('mpam.loaded_contraction').value} mm under {load} N)")
print(f"{'model':<10}{'free_mm':>9}{'loaded_mm':>11}{'phase':>13}{'critical_kPa':>14}")
for name in MODELS:
    model = get_model(name)
    free = float(model.contraction(muscle, p))          # no axial load
    state = model.state(muscle, p, load)                # the full solution under load
    if not state.converged:                             # a solver that fails says so
        raise SystemExit(f"{name}: the model did not converge at {p / KPA} kPa")
    print(f"{name:<10}{free / MM:>9.3f}{float(state.contraction_m) / MM:>11.3f}"
          f"{str(state.phase):>13}{float(state.critical_pressure_pa) / KPA:>14.1f}")

# Every model takes arrays: one call gives the whole curve.
pressures = np.linspace(0.0, PAPER_SCHEME.max_pressure, 120)
plt = pyplot()                                          # matplotlib on Agg (headless)
fig, ax = plt.subplots(figsize=(6.5, 4.2))
for name in MODELS:
    ax.plot(pressures / KPA, get_model(name).contraction(muscle, pressures) / MM, label=name)
ax.plot([p / KPA], [paper("mpam.free_contraction").value], "ks", label="paper, free (Table 1)")
ax.set(xlabel="pressure (kPa)", ylabel="free contraction (mm)",
       title="45 mm MPAM: the four models")
ax.grid(alpha=0.3)
ax.legend()
print("plot:", save_figure(fig, out_dir / "01_mpam_curves.png"))
