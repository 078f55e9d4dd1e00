"""softcath: models, kinematics, control and teleoperation for MPAM-driven soft end-effectors.

The layers, each importing only those above it (docs/architecture.md):
``design`` -> ``mpam`` -> ``kinematics`` -> ``inverse`` -> ``control`` ->
``hardware`` -> ``vision`` / ``store`` -> ``app`` / ``cli``.
The core (``design``, ``mpam``, ``kinematics``, ``inverse``, ``control``) needs
only numpy and scipy; the rest are extras.
"""

from importlib.metadata import PackageNotFoundError, version

from .design import (
    PAPER_PROTOTYPE,
    PAPER_SCHEME,
    EndEffectorDesign,
    MuscleGeometry,
    load_design,
    save_design,
)
from .errors import ConvergenceError, InputError, SoftcathError

try:
    __version__ = version("softcath")
except PackageNotFoundError:  # running from a source tree without installing
    __version__ = "0.0.0"

__all__ = [
    "PAPER_PROTOTYPE",
    "PAPER_SCHEME",
    "EndEffectorDesign",
    "MuscleGeometry",
    "load_design",
    "save_design",
    "InputError",
    "ConvergenceError",
    "SoftcathError",
    "__version__",
]
