"""Calibration: fit a design's uncertain parameters to a user's own measurements.

* :mod:`.data` — the measurement files (CSV, JSON, recordings, closed-loop
  sessions' measured tips) and their checks;
* :mod:`.params` — the parameters by name (shared with :mod:`softcath.sweep`);
* :mod:`.fit` — :func:`calibrate` (scipy's ``least_squares`` with bounds, and
  the parameters' confidence intervals) and :func:`write_calibrated_design`.

docs/calibration.md describes the file layouts and the method.

>>> from softcath import PAPER_PROTOTYPE
>>> from softcath.calibrate import calibrate, load_data
>>> result = calibrate(PAPER_PROTOTYPE, [load_data("bench.csv")], "E,gap")  # doctest: +SKIP
"""

from .data import (
    MUSCLE_COLUMNS,
    TIP_COLUMNS,
    MuscleTable,
    SessionTable,
    TipTable,
    load_csv,
    load_data,
    load_recording,
    load_session,
    load_tips_json,
)
from .fit import (
    CONFIDENCE,
    CalibrationResult,
    ParameterEstimate,
    ResidualSummary,
    calibrate,
    check_output_path,
    residuals,
    residuals_reference,
    write_calibrated_design,
)
from .params import FIT_ALIASES, FIT_BOUNDS, PARAMETERS, DesignParameter, get_parameter

__all__ = [
    "calibrate",
    "CalibrationResult",
    "ParameterEstimate",
    "ResidualSummary",
    "residuals",
    "residuals_reference",
    "write_calibrated_design",
    "check_output_path",
    "CONFIDENCE",
    "load_data",
    "load_csv",
    "load_tips_json",
    "load_recording",
    "load_session",
    "MuscleTable",
    "SessionTable",
    "TipTable",
    "MUSCLE_COLUMNS",
    "TIP_COLUMNS",
    "PARAMETERS",
    "FIT_ALIASES",
    "FIT_BOUNDS",
    "DesignParameter",
    "get_parameter",
]
