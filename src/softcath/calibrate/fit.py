"""Fit a design's uncertain parameters to measurements (nonlinear least squares).

The paper fits one number itself — the bladder's Young's modulus, 0.35 MPa,
"by fitting the deformation data" (section 3.2) — and leaves others unstated
(the initial gap delta of eq. (3)-(4), the frustum growth kappa of section 3.2,
the offset a; docs/design-gaps.md). :func:`calibrate` fits any of them, and
the kinematic ones (a, EI, the muscle angles of section 4), to a user's own
prototype:

* residuals are model minus measurement, in metres: the MPAM's contraction
  for a :class:`~softcath.calibrate.data.MuscleTable` (eq. (1)-(7) or
  whichever model is chosen), the tip of forward kinematics (section 4,
  eq. (8)-(17)) for a :class:`~softcath.calibrate.data.TipTable`;
* :func:`scipy.optimize.least_squares` (trust-region reflective) within the
  physical bounds of :data:`~softcath.calibrate.params.FIT_BOUNDS`, on
  variables scaled to order one;
* confidence intervals from the Jacobian at the solution: covariance
  ``s^2 (J^T J)^-1`` with ``s^2`` the residual variance (sum of squares over
  the degrees of freedom) and Student's t quantile — the usual linearised
  (Wald) intervals, valid when the model is close to linear over the interval
  and the noise is independent with one variance.

The frustum growth is fitted as its reciprocal ``1/kappa`` (mm/N), so that
"no growth" (kappa = inf, the prototype's value) is the ordinary bound 0.

Every residual is computed twice in this module: :func:`residuals` (the
numpy path the fit uses) and :func:`residuals_reference` (one scalar model
call per point, plain loops); a test holds them together.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..design import EndEffectorDesign, save_design
from ..errors import InputError, check_choice, check_writable_path
from ..units import MM
from .data import Dataset, MuscleTable, TipTable, check_against_design
from .figures import FigureTable, predict_figure
from .params import (
    FIT_BOUNDS,
    PHYSICAL_BOUNDS,
    DesignParameter,
    resolve_fit_names,
    with_display_values,
)

__all__ = [
    "ParameterEstimate",
    "ResidualSummary",
    "CalibrationResult",
    "calibrate",
    "residuals",
    "residuals_reference",
    "resolve_model",
    "check_output_path",
    "write_calibrated_design",
    "MIN_ROWS",
    "MIN_DOF",
    "CONFIDENCE",
]

#: Fewest rows a data set must have.
MIN_ROWS = 3
#: Degrees of freedom (residuals minus parameters) a fit needs for its intervals.
MIN_DOF = 2
#: Two-sided level of the confidence intervals.
CONFIDENCE = 0.95
#: Relative step of the finite-difference Jacobian on the scaled variables. The
#: kinematics converges to 1e-9 m; a 1e-5 step changes a 20 mm tip by ~2e-4 mm,
#: far above that noise, and keeps the forward-difference error near 1e-5.
DIFF_STEP = 1e-5
#: A parameter whose effect on every residual is below this (m) cannot be fitted.
NO_EFFECT_M = 1e-12
_RECIPROCAL = "frustum_growth_n_per_mm"


@dataclass(frozen=True)
class ParameterEstimate:
    """One fitted parameter, in its display unit (``unit``).

    ``fitted_*`` are the quantity the fit actually varies (the parameter
    itself, or ``1/kappa`` in mm/N for the frustum growth), where the interval
    is symmetric: ``fitted_value +- t * fitted_std_error``.
    """

    name: str
    unit: str
    start: float
    value: float
    ci_low: float
    ci_high: float
    fitted_quantity: str
    fitted_unit: str
    fitted_value: float
    fitted_std_error: float
    at_bound: bool
    bounds: tuple[float, float]

    def contains(self, value: float) -> bool:
        """``value`` (display unit) lies within the confidence interval."""
        return self.ci_low <= value <= self.ci_high


@dataclass(frozen=True)
class ResidualSummary:
    """Model minus measurement for one data set (mm; in sigmas for stated figures).

    For a :class:`~softcath.calibrate.figures.FigureTable` the residuals are
    (model - value) / sigma, dimensionless, and ``unit`` is ``"sigma"``; the
    ``*_mm`` names are kept for the other kinds' sake.
    """

    source: str
    kind: str
    rows: int
    rms_mm: float
    max_mm: float
    residuals_mm: np.ndarray  #: (rows,) contraction residual, or (rows, 2|3) tip residual
    unit: str = "mm"


@dataclass(frozen=True)
class CalibrationResult:
    """The calibrated design and how well it fits (see :func:`calibrate`)."""

    design: EndEffectorDesign
    start_design: EndEffectorDesign
    model: str
    parameters: tuple[ParameterEstimate, ...]
    before: tuple[ResidualSummary, ...]
    after: tuple[ResidualSummary, ...]
    converged: bool
    message: str
    iterations: int          #: Jacobian evaluations (trust-region iterations)
    evaluations: int         #: residual evaluations (without the Jacobian's)
    residual_count: int
    dof: int
    sigma_mm: float          #: estimated noise, sqrt(sum r^2 / dof)
    correlation: np.ndarray  #: (k, k) of the fitted quantities
    identifiable: bool       #: J^T J was well conditioned
    kinematics_converged: bool
    elapsed_s: float
    warnings: tuple[str, ...] = field(default_factory=tuple)
    #: the MPAM model object the fit used (for plots and further predictions)
    muscle_model: object = field(default=None, repr=False, compare=False)

    @property
    def rms_before_mm(self) -> float:
        return _pooled_rms(self.before)

    @property
    def rms_after_mm(self) -> float:
        return _pooled_rms(self.after)

    def estimate(self, name: str) -> ParameterEstimate:
        """The estimate of parameter ``name`` (file name or short fit name)."""
        from .params import get_parameter

        key = get_parameter(name).name
        for p in self.parameters:
            if p.name == key:
                return p
        raise InputError(f"parameter {name!r} was not fitted")


def _pooled_rms(summaries) -> float:
    sq = sum(float(np.sum(s.residuals_mm ** 2)) for s in summaries)
    n = sum(int(s.residuals_mm.size) for s in summaries)
    return math.sqrt(sq / n) if n else math.nan


# --------------------------------------------------------------------------- models

def resolve_model(model):
    """``(name, MuscleModel)`` from a model name (:data:`softcath.mpam.MODELS`) or an object.

    ``None`` takes the kinematics' default (the paper's improved model when
    it is available); :func:`calibrate` passes the design's own law instead.
    """
    from .. import mpam
    from ..kinematics.equilibrium import default_model_name

    if model is None:
        model = default_model_name()
    if isinstance(model, str):
        check_choice("MPAM model", model, mpam.MODELS)
        return model, mpam.get_model(model)
    if not callable(getattr(model, "contraction", None)):
        raise InputError("model must be a model name or an object with "
                         "contraction(muscle, pressure_pa, force_n)")
    return getattr(model, "name", type(model).__name__), model


# --------------------------------------------------------------------------- residuals

def _muscle_for(design: EndEffectorDesign, length: float):
    if math.isnan(length) or length == design.muscle.length:
        return design.muscle
    return design.muscle.replace(length=float(length))


def _muscle_residual(design, model, table: MuscleTable) -> np.ndarray:
    out = np.empty(len(table))
    lengths = table.length
    keys = np.where(np.isnan(lengths), -1.0, lengths)
    for key in np.unique(keys):
        sel = keys == key
        muscle = _muscle_for(design, math.nan if key < 0 else float(key))
        pred = np.asarray(model.contraction(muscle, table.pressure[sel], table.force[sel]),
                          dtype=float)
        out[sel] = pred - table.contraction[sel]
    return out


def _tip_prediction(design, model, pressures: np.ndarray):
    from ..kinematics import solve_pose

    muscle = design.muscle

    def contraction(p, f):
        return model.contraction(muscle, p, f)

    res = solve_pose(design, pressures, contraction=contraction, polylines=False)
    return np.asarray(res.tip_m, dtype=float), np.asarray(res.converged, dtype=bool)


def _tip_residual(design, model, table: TipTable) -> tuple[np.ndarray, np.ndarray]:
    tip, conv = _tip_prediction(design, model, table.pressures)
    r = tip - table.tip
    return (r if table.has_z else r[:, :2]), conv


def _figure_residual(design, model, table: FigureTable) -> np.ndarray:
    """(model - value) / sigma for each stated figure (dimensionless)."""
    return np.array([(predict_figure(design, f, model) - f.value) / f.sigma
                     for f in table.figures])


def residuals(design: EndEffectorDesign, model, datasets) -> list[np.ndarray]:
    """Model minus measurement (m) for each data set: (N,) contractions or (N, 2|3) tips.

    Stated figures (:class:`FigureTable`) give (model - value) / sigma instead.
    """
    _, m = resolve_model(model)
    out = []
    for d in datasets:
        if isinstance(d, FigureTable):
            out.append(_figure_residual(design, m, d))
        elif isinstance(d, MuscleTable):
            out.append(_muscle_residual(design, m, d))
        else:
            out.append(_tip_residual(design, m, d)[0])
    return out


def residuals_reference(design: EndEffectorDesign, model, datasets) -> list[np.ndarray]:
    """:func:`residuals` one point at a time with scalar model calls (the reference)."""
    from ..kinematics import solve_pose

    _, m = resolve_model(model)
    out = []
    for d in datasets:
        if isinstance(d, FigureTable):  # one scalar model evaluation per figure already
            out.append(_figure_residual(design, m, d))
        elif isinstance(d, MuscleTable):
            r = []
            for k in range(len(d)):
                muscle = _muscle_for(design, float(d.length[k]))
                pred = float(m.contraction(muscle, float(d.pressure[k]), float(d.force[k])))
                r.append(pred - float(d.contraction[k]))
            out.append(np.array(r))
        else:
            muscle = design.muscle

            def contraction(p, f, muscle=muscle):
                return m.contraction(muscle, p, f)

            rows = []
            for k in range(len(d)):
                pose = solve_pose(design, [float(v) for v in d.pressures[k]],
                                  contraction=contraction)
                diff = [float(pose.tip_m[i]) - float(d.tip[k, i]) for i in range(3)]
                rows.append(diff if d.has_z else diff[:2])
            out.append(np.array(rows))
    return out


# --------------------------------------------------------------------------- the fit

class _Problem:
    """The scaled variables of a fit and the map to designs."""

    def __init__(self, design: EndEffectorDesign, params: list[DesignParameter],
                 datasets: list[Dataset], physical: bool = False) -> None:
        self.design = design
        self.params = params
        start, lo, hi = [], [], []
        for p in params:
            b_lo, b_hi = FIT_BOUNDS[p.name]
            if physical and p.name in PHYSICAL_BOUNDS:
                b_lo, b_hi = PHYSICAL_BOUNDS[p.name][:2]
            v = p.get_display(design)
            if p.name == _RECIPROCAL:
                v = 0.0 if math.isinf(v) else 1.0 / v
            if p.name == "frustum_length_mm":
                # The frustums must leave some muscle between them (design check).
                shortest = min([design.muscle.length] + [
                    float(np.nanmin(d.length)) for d in datasets
                    if isinstance(d, MuscleTable) and np.any(np.isfinite(d.length))])
                b_hi = min(b_hi, 0.5 * shortest / MM * (1 - 1e-6))
            if not b_lo <= v <= b_hi:
                shown = "1/kappa" if p.name == _RECIPROCAL else p.name
                raise InputError(f"start value {shown} = {v:.6g} {self.internal_unit(p)} is "
                                 f"outside the fit's bounds [{b_lo:g}, {b_hi:g}]; change it "
                                 "in the --design file")
            start.append(v)
            lo.append(b_lo)
            hi.append(b_hi)
        self.start = np.array(start)
        self.lo = np.array(lo)
        self.hi = np.array(hi)
        # Variables of order one: the start value, or a tenth of the range when it is 0.
        typical = np.where(self.start != 0, np.abs(self.start), (self.hi - self.lo) / 10)
        self.typical = np.where(np.isfinite(typical) & (typical > 0), typical, 1.0)

    @staticmethod
    def internal_unit(p: DesignParameter) -> str:
        return "mm/N" if p.name == _RECIPROCAL else p.unit

    def to_x(self, internal: np.ndarray) -> np.ndarray:
        return internal / self.typical

    def to_internal(self, x: np.ndarray) -> np.ndarray:
        return np.asarray(x, dtype=float) * self.typical

    def design_at(self, x: np.ndarray) -> EndEffectorDesign:
        internal = self.to_internal(x)
        values = []
        for p, v in zip(self.params, internal, strict=True):
            if p.name == _RECIPROCAL:
                values.append(math.inf if v <= 0 else 1.0 / v)
            else:
                values.append(float(v))
        return with_display_values(self.design, self.params, values)


def _summaries(datasets, res_list) -> tuple[ResidualSummary, ...]:
    out = []
    for d, r in zip(datasets, res_list, strict=True):
        figures = isinstance(d, FigureTable)
        mm = np.asarray(r) * (1.0 if figures else 1 / MM)
        per_row = np.abs(mm) if mm.ndim == 1 else np.linalg.norm(mm, axis=1)
        out.append(ResidualSummary(d.source, d.kind, len(d), float(np.sqrt(np.mean(mm ** 2))),
                                   float(np.max(per_row)), mm,
                                   "sigma" if figures else "mm"))
    return tuple(out)


def _check_datasets(datasets, design, nparams: int) -> list[Dataset]:
    if isinstance(datasets, (MuscleTable, TipTable, FigureTable)):
        datasets = [datasets]
    datasets = list(datasets)
    if not datasets:
        raise InputError("calibration needs at least one data set (--data FILE)")
    figures = [d for d in datasets if isinstance(d, FigureTable)]
    if figures:
        if len(figures) != len(datasets):
            raise InputError("stated figures (.toml) are fitted on their own: their residuals "
                             "count in sigmas, a table's in mm; give them in separate runs")
        count = sum(len(d) for d in datasets)
        if count < nparams:
            raise InputError(f"{count} stated figure(s) cannot fit {nparams} parameter(s); "
                             "give at least as many figures as parameters")
        return datasets
    for d in datasets:
        if not isinstance(d, (MuscleTable, TipTable)):
            raise InputError(f"unknown data set {d!r}; load files with "
                             "softcath.calibrate.load_data")
        if len(d) < MIN_ROWS:
            raise InputError(f"{d.source}: {len(d)} data row(s) are too few; a data set needs "
                             f"at least {MIN_ROWS}")
        check_against_design(d, design)
    count = sum(len(d) if isinstance(d, MuscleTable) else len(d) * (3 if d.has_z else 2)
                for d in datasets)
    if count - nparams < MIN_DOF:
        rows = sum(len(d) for d in datasets)
        raise InputError(f"{rows} data row(s) ({count} residuals) are too few to fit {nparams} "
                         f"parameter(s) with confidence intervals; give at least "
                         f"{nparams + MIN_DOF} residuals (one per muscle row, two or three "
                         "per tip)")
    return datasets


def _check_relevance(problem: _Problem, datasets, params, model, name: str) -> None:
    """Refuse parameters with no effect on any prediction of this data (J column = 0)."""
    kinds = {d.kind for d in datasets}
    if any(isinstance(d, FigureTable) and d.kinematic for d in datasets):
        kinds.add("tips")
    kinematic = {"muscle_offset_mm", "flexural_rigidity_n_mm2", "angle_r_deg", "angle_g_deg",
                 "angle_b_deg"}
    for p in params:
        if p.name in kinematic and "tips" not in kinds:
            raise InputError(f"{p.name} is a parameter of the end-effector; MPAM bench data "
                             "(pressure_kpa, contraction_mm) cannot fit it: give measured "
                             "tips or leave it out of --fit")
    x0 = problem.to_x(problem.start)
    base = np.concatenate([r.ravel() for r in residuals(problem.design_at(x0), model,
                                                        datasets)])
    for i, p in enumerate(params):
        x = x0.copy()
        step = 1e-3 * max(1.0, abs(x[i]))
        x[i] = x[i] + step if x[i] + step <= problem.hi[i] / problem.typical[i] else x[i] - step
        r = np.concatenate([v.ravel() for v in residuals(problem.design_at(x), model,
                                                         datasets)])
        if np.max(np.abs(r - base)) < NO_EFFECT_M:
            raise InputError(f"{p.name} has no effect on the {name!r} model's predictions "
                             "for this data; leave it out of --fit (or choose a model that "
                             "uses it)")


def calibrate(design: EndEffectorDesign, datasets, fit, *, model=None,
              max_evaluations: int = 200, bounds: str = "fit") -> CalibrationResult:
    """Fit the parameters named in ``fit`` to ``datasets``, starting from ``design``.

    Args:
        design: the start; every parameter not fitted keeps its value.
        datasets: one or several :class:`MuscleTable` / :class:`TipTable`, or
            :class:`FigureTable` s of stated figures (alone; residuals in sigmas,
            intervals from the stated sigmas rather than from the scatter).
        fit: parameter names (``"E,gap,kappa"`` or a list; short names or
            design-file names, :mod:`softcath.calibrate.params`).
        model: MPAM model name or object (default: the design's own law,
            ``design.muscle.law``); the calibrated design records it.
        max_evaluations: cap on residual evaluations of the trust-region solver.
        bounds: ``"fit"`` keeps each parameter in the wide :data:`FIT_BOUNDS`;
            ``"physical"`` in the paper device's :data:`PHYSICAL_BOUNDS` where it
            has one. Either way a fitted value outside the physical bounds is
            named in the warnings.
    """
    from scipy.optimize import least_squares
    from scipy.stats import t as student_t

    t0 = time.perf_counter()
    name, mobj = resolve_model(design.muscle.law if model is None else model)
    check_choice("bounds", bounds, ("fit", "physical"))
    params = resolve_fit_names(fit)
    datasets = _check_datasets(datasets, design, len(params))
    problem = _Problem(design, params, datasets, physical=bounds == "physical")
    _check_relevance(problem, datasets, params, mobj, name)
    before_list = residuals(design, mobj, datasets)
    before = _summaries(datasets, before_list)

    def fun(x):
        d = problem.design_at(x)
        return np.concatenate([r.ravel() for r in residuals(d, mobj, datasets)])

    x0 = problem.to_x(problem.start)
    lo, hi = problem.to_x(problem.lo), problem.to_x(problem.hi)
    sol = least_squares(fun, x0, bounds=(lo, hi), method="trf", x_scale=1.0,
                        diff_step=DIFF_STEP, xtol=1e-10, ftol=1e-10, gtol=1e-10,
                        max_nfev=max_evaluations)
    final = problem.design_at(sol.x)
    if isinstance(model, str) or model is None:
        final = final.replace(muscle=final.muscle.replace(law=name))
    after_list = residuals(final, mobj, datasets)
    after = _summaries(datasets, after_list)
    kin_ok = True
    for d in datasets:
        if isinstance(d, TipTable):
            kin_ok &= bool(np.all(_tip_prediction(final, mobj, d.pressures)[1]))

    m = sol.fun.size
    k = len(params)
    dof = m - k
    ssr = float(np.sum(sol.fun ** 2))
    # Stated figures carry their own sigma: the residuals are already in sigmas,
    # so the covariance is (J^T J)^-1 itself (known variance, normal quantile).
    stated = isinstance(datasets[0], FigureTable)
    s2 = 1.0 if stated else ssr / dof
    J = np.asarray(sol.jac, dtype=float)
    warnings: list[str] = []
    u, sv, vt = np.linalg.svd(J, full_matrices=False)
    identifiable = bool(sv.size == k and sv[-1] > sv[0] * 1e-10 and sv[-1] > 0)
    if identifiable:
        cov_x = (vt.T / sv**2) @ vt * s2
        std_x = np.sqrt(np.diag(cov_x))
        corr = cov_x / np.outer(std_x, std_x)
    else:
        std_x = np.full(k, np.inf)
        corr = np.full((k, k), np.nan)
        weak = vt[-1]
        pair = np.argsort(-np.abs(weak))[:2]
        warnings.append("the data cannot separate " + " and ".join(params[i].name for i in pair)
                        + "; their confidence intervals are unbounded")
    tq = float(student_t.ppf(0.5 + CONFIDENCE / 2, math.inf if stated else dof))
    internal = problem.to_internal(sol.x)
    std_internal = std_x * problem.typical
    active = np.asarray(sol.active_mask, dtype=int)
    estimates = []
    for i, p in enumerate(params):
        v, s = float(internal[i]), float(std_internal[i])
        lo_i, hi_i = v - tq * s, v + tq * s
        start = p.get_display(design)
        if p.name == _RECIPROCAL:
            # At the bound 1/kappa = 0 the fit says "no frustum growth": kappa = inf,
            # not the 1/(1e-10 mm/N) the solver's last step happens to hold.
            at_zero = active[i] != 0 and v <= problem.lo[i] + 1e-9 * problem.typical[i]
            value = math.inf if v <= 0 or at_zero else 1.0 / v
            ci = (1.0 / hi_i if hi_i > 0 else math.inf, 1.0 / lo_i if lo_i > 0 else math.inf)
            estimates.append(ParameterEstimate(
                p.name, p.unit, start, value, min(ci), max(ci), "1/kappa", "mm/N", v, s,
                bool(active[i] != 0), (float(problem.lo[i]), float(problem.hi[i]))))
        else:
            estimates.append(ParameterEstimate(
                p.name, p.unit, start, v, lo_i, hi_i, p.name, p.unit, v, s,
                bool(active[i] != 0), (float(problem.lo[i]), float(problem.hi[i]))))
        if active[i] != 0 and p.name == _RECIPROCAL:
            # Said in kappa's own unit (N/mm), as the table gives it.
            k_lo = 1.0 / problem.hi[i] if problem.hi[i] > 0 else math.inf
            k_hi = 1.0 / problem.lo[i] if problem.lo[i] > 0 else math.inf
            warnings.append(f"{p.name} ended at a bound of the fit ({k_lo:g} .. {k_hi:g} "
                            f"N/mm{'; inf: no frustum growth' if math.isinf(k_hi) else ''}); "
                            "its interval is not reliable")
        elif active[i] != 0:
            warnings.append(f"{p.name} ended at a bound of the fit "
                            f"({problem.lo[i]:g} .. {problem.hi[i]:g} "
                            f"{problem.internal_unit(p)}); its interval is not reliable")
    for e in estimates:
        if e.name in PHYSICAL_BOUNDS:
            p_lo, p_hi, why = PHYSICAL_BOUNDS[e.name]
            if not p_lo <= e.value <= p_hi:
                warnings.append(f"{e.name} = {e.value:.6g} {e.unit} is outside the paper "
                                f"device's physical range [{p_lo:g}, {p_hi:g}] {e.unit} "
                                f"({why})")
    if not kin_ok:
        warnings.append("forward kinematics did not converge at some measured pressures with "
                        "the fitted design")
    converged = bool(sol.status > 0)
    return CalibrationResult(
        design=final, start_design=design, model=name, parameters=tuple(estimates),
        before=before, after=after, converged=converged, message=str(sol.message),
        iterations=int(sol.njev or 0), evaluations=int(sol.nfev), residual_count=m, dof=dof,
        sigma_mm=math.nan if stated else math.sqrt(s2) / MM,
        correlation=corr, identifiable=identifiable,
        kinematics_converged=kin_ok, elapsed_s=time.perf_counter() - t0,
        warnings=tuple(warnings), muscle_model=mobj)


def check_output_path(path: str | Path) -> Path:
    """Refuse an output path that cannot be written, before any work is done."""
    return check_writable_path(path)


def write_calibrated_design(result: CalibrationResult, path: str | Path,
                            sources: list[str] | None = None) -> Path:
    """Save the calibrated design as TOML, with the fit and its intervals in the header."""
    p = check_output_path(path)
    lines = [f"Calibrated by softcath calibrate on {time.strftime('%Y-%m-%d')} "
             f"(MPAM model {result.model!r}).",
             f"Data: {', '.join(sources or [s.source for s in result.before])}.",
             f"RMS residual {result.rms_before_mm:.4g} mm before, "
             f"{result.rms_after_mm:.4g} mm after ({result.residual_count} residuals).",
             f"Fitted ({int(CONFIDENCE * 100)} % confidence intervals):"]
    for e in result.parameters:
        lines.append(f"  {e.name} = {e.value:.6g} [{e.ci_low:.6g}, {e.ci_high:.6g}] {e.unit}"
                     f" (start {e.start:.6g})")
    for w in result.warnings:
        lines.append(f"Warning: {w}")
    try:
        save_design(result.design, p, header="\n".join(lines))
    except OSError as exc:
        raise InputError(f"cannot write {str(p)!r}: {exc.strerror}") from None
    return p
