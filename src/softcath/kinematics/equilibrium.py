"""Muscle-beam equilibrium of one pressurised muscle (section 4, steps 1-5; Table 1).

The iteration of the paper:

1. contraction ``Delta`` of the MPAM at the current axial load ``F`` (zero at
   first) from the MPAM model;
2. the pose for muscle length ``l_a`` from the segment solver (eq. (10) or
   (13));
3. the tip displacement ``delta_e`` from the un-actuated tip;
4. the cantilever moment that gives the same displacement,
   ``delta_e = M L^2 / 3 EI``, and the muscle force ``F* = M / a``;
5. repeat with ``F = F*`` until ``delta_e`` changes by less than a tolerance.

So ``F* = c delta_e`` with ``c = 3 EI / (L^2 a)`` (:func:`beam_gain`). The MPAM
model is injected as ``contraction(pressure_pa, force_n) -> contraction_m``
(numpy-broadcasting), by default :func:`softcath.mpam.fast_contraction` of
the design's muscle ("improved" model); the geometry comes from
:mod:`softcath.kinematics.segments`.

Speed. The paper's scheme is a fixed-point iteration ``F <- c delta_e(Delta(p, F))``.
After the paper's first two steps (kept as they are, so the iterations read
like Table 1) the solver takes secant steps on ``F* - F`` kept inside a
bracket, which reach 1e-6 mm in two more steps for Table 1's case instead of
eight, and converge where the plain iteration diverges. Inside the
iteration ``delta_e(l_a)`` comes from a per-design cubic Hermite table built
once from the exact closed form (:class:`DeflectionTable`, accurate to better
than 1e-12 m); the final pose is always the exact closed form at the
converged length.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from ..design import EndEffectorDesign
from ..errors import InputError, SoftcathError
from ..units import KPA, MM
from . import segments as seg

__all__ = [
    "ContractionFn",
    "EquilibriumStep",
    "MuscleEquilibrium",
    "beam_gain",
    "muscle_length",
    "default_contraction",
    "default_model_name",
    "solve_equilibrium",
    "solve_equilibrium_batch",
    "DeflectionTable",
    "deflection_table",
    "deflection_fn",
    "scalar_deflection_fn",
    "DEFAULT_TOLERANCE",
    "DEFAULT_MAX_ITERATIONS",
]

#: ``contraction(pressure_pa, force_n) -> contraction_m`` (positive = shortening).
ContractionFn = Callable[[object, object], object]

#: Stop when the tip displacement changes by less than this between iterations (m).
DEFAULT_TOLERANCE = 1e-9
DEFAULT_MAX_ITERATIONS = 60


@dataclass(slots=True)
class EquilibriumStep:
    """One row of Table 1: load in, contraction, tip displacement, load out (SI)."""

    force_n: float        #: axial load F on the MPAM for this step (N)
    contraction_m: float  #: MPAM contraction Delta under that load (m)
    deflection_m: float   #: tip displacement delta_e of the resulting pose (m)
    force_star_n: float   #: F* = 3 EI delta_e / (L^2 a), the load that pose needs (N)


@dataclass(eq=False)
class MuscleEquilibrium:
    """The converged state of one pressurised muscle and how it got there.

    (Not frozen, like :class:`EquilibriumStep`: building frozen dataclasses
    costs microseconds the real-time path cannot spare. Treat as read-only.)
    """

    pressure_pa: float              #: Pa
    force_n: float                  #: equilibrium axial load (N), the last F*
    contraction_m: float            #: m, under that load
    muscle_length_m: float          #: l_a used by the segment solver (m)
    deflection_m: float             #: tip displacement delta_e (m)
    converged: bool
    iterations: tuple[EquilibriumStep, ...] = field(default_factory=tuple)
    residual: float = math.nan      #: |F* - F| of the last step (N)

    @property
    def n_iterations(self) -> int:
        return len(self.iterations)


def beam_gain(design: EndEffectorDesign) -> float:
    """``c`` in ``F* = c delta_e``: ``3 EI / (L^2 a)`` (N/m), section 4 step 4."""
    return 3.0 * design.flexural_rigidity / (design.beam_length**2 * design.muscle_offset)


def muscle_length(design: EndEffectorDesign, contraction):
    """``l_a`` over the backbone for an MPAM contraction (m): ``l0 (1 - Delta / l_m)``.

    For the paper's prototype muscle and backbone are both 45 mm, so this is
    the paper's ``l_a = l_0 - Delta`` (37.4 mm for 7.6 mm, section 4.1). A
    muscle of another length is taken to span the backbone with the same
    strain.
    """
    return design.backbone_length * (1.0 - contraction / design.muscle.length)


def default_model_name(design: EndEffectorDesign | None = None) -> str:
    """The MPAM model the kinematics uses: the design's own law (``design.muscle.law``).

    Without a design, the paper's "improved" one when available.
    """
    from .. import mpam

    if design is not None:
        return design.muscle.law
    models = getattr(mpam, "MODELS", ())
    return "improved" if "improved" in models else getattr(mpam, "DEFAULT_MODEL", "improved")


def default_contraction(design: EndEffectorDesign, method: str = "fast",
                        model: str | None = None) -> ContractionFn:
    """The MPAM model the kinematics uses unless told otherwise.

    ``model`` defaults to the design's law (:func:`default_model_name`). ``method="fast"`` takes
    :func:`softcath.mpam.fast_contraction`; the other methods take the model's
    own (reference) ``contraction``. Cached per design, since a fast model
    may build tables when it is made.
    """
    fast = method == "fast"
    # Keyed on the design object first: hashing a design costs microseconds.
    hit = _BY_ID.get((id(design), fast, model))
    if hit is not None and hit[0] is design:
        return hit[1]
    try:
        name = default_model_name(design) if model is None else model
    except ImportError as exc:  # pragma: no cover - the tree's state
        raise SoftcathError("the MPAM statics (softcath.mpam) are not available; "
                            "pass contraction=... to the kinematics") from exc
    fn = _default_contraction(design, fast, name)
    if len(_BY_ID) > 64:
        _BY_ID.clear()
    _BY_ID[(id(design), fast, model)] = (design, fn)
    return fn


_BY_ID: dict = {}


@lru_cache(maxsize=16)
def _default_contraction(design: EndEffectorDesign, fast: bool, model: str) -> ContractionFn:
    try:
        from .. import mpam

        get_model = mpam.get_model
    except (ImportError, AttributeError) as exc:  # pragma: no cover - the tree's state
        raise SoftcathError("the MPAM statics (softcath.mpam.get_model) are not available; "
                            "pass contraction=... to the kinematics") from exc
    muscle = design.muscle
    if fast and hasattr(mpam, "fast_contraction"):
        return mpam.fast_contraction(muscle, model=model)
    m = get_model(model)
    return lambda p, f: m.contraction(muscle, p, f)


# --------------------------------------------------------------------------- deflection table

class DeflectionTable:
    """``delta_e`` as a function of ``u = l_a / l0``: cubic Hermite on a fine grid.

    Built from the exact closed form of eq. (10): Chebyshev interpolation on
    two pieces, ``[u_lo, 1]`` (contraction) and ``[1, u_hi]`` (elongation) —
    ``delta_e`` has a corner at ``u = 1`` — then tabulated with first
    derivatives so that evaluating it is O(1) for a scalar and a batch alike.
    :attr:`max_error` is the largest difference from the closed form found at
    check points between the grid nodes (m).
    """

    def __init__(self, n: int, l0: float, a: float, *, u_lo: float = 0.5, u_hi: float = 1.1,
                 degree: int = 60, intervals: int = 1024, max_error: float = 1e-11) -> None:
        self.n, self.l0, self.a = n, l0, a
        # Only where no segment is clamped is delta_e smooth (analytic): keep the
        # table to the unclamped interval around u = 1 within [u_lo, u_hi].
        grid = np.linspace(u_lo, u_hi, 4097)
        _, clamped = seg.profile_numpy(n, l0, a, grid * l0, nodes=False)
        ok = clamped == 0
        one = int(np.argmin(np.abs(grid - 1.0)))
        lo_i = one
        while lo_i > 0 and ok[lo_i - 1]:
            lo_i -= 1
        hi_i = one
        while hi_i < grid.size - 1 and ok[hi_i + 1]:
            hi_i += 1
        # Near a clamped point delta_e has a square-root branch point (the
        # triangle of eq. (10) flattens): stay well inside, where the Chebyshev
        # series converges fast.
        u_lo = grid[lo_i] if lo_i == 0 else 1.0 - 0.8 * (1.0 - grid[lo_i])
        u_hi = grid[hi_i] if hi_i == grid.size - 1 else 1.0 + 0.8 * (grid[hi_i] - 1.0)
        self.u_lo, self.u_hi = float(u_lo), float(u_hi)
        self.pieces = []
        errs = []
        for lo, hi in ((self.u_lo, 1.0), (1.0, self.u_hi)):
            cheb = np.polynomial.chebyshev.Chebyshev.interpolate(
                lambda u: self.exact(u), degree, domain=[lo, hi])
            der = cheb.deriv()
            grid = np.linspace(lo, hi, intervals + 1)
            self.pieces.append((lo, hi, (hi - lo) / intervals, cheb(grid), der(grid)))
            check = lo + (np.arange(intervals) + 0.37) * (hi - lo) / intervals
            errs.append(np.max(np.abs(self(check) - self.exact(check))))
        self.max_error = float(max(errs))
        if not (self.max_error <= max_error and self.u_lo < 1.0 < self.u_hi):
            # Not accurate enough to stand in for the closed form: never used.
            self.u_lo, self.u_hi = 1.0, 1.0
        # Plain-float copies for the scalar path (no numpy per call).
        self._py = [(lo, hi, h, y.tolist(), d.tolist()) for lo, hi, h, y, d in self.pieces]

    def exact(self, u) -> np.ndarray:
        """``delta_e`` by the closed form (no table), for an array of ``u``."""
        u = np.asarray(u, dtype=float).reshape(-1)
        tips, clamped = seg.profile_numpy(self.n, self.l0, self.a, u * self.l0, nodes=False)
        return np.hypot(tips[:, 0], tips[:, 1] - self.l0)

    def contains(self, u) -> np.ndarray:
        return (np.asarray(u) >= self.u_lo) & (np.asarray(u) <= self.u_hi) & (
            self.u_lo < self.u_hi)

    def __call__(self, u) -> np.ndarray:
        """Table value for an array of ``u`` inside ``[u_lo, u_hi]``."""
        u = np.asarray(u, dtype=float)
        out = np.empty(u.shape)
        for k, (lo, hi, h, y, d) in enumerate(self.pieces):
            sel = (u <= hi) & (u >= lo) if k == 0 else (u > lo) & (u <= hi)
            if not sel.any():
                continue
            x = (u[sel] - lo) / h
            i = np.minimum(x.astype(np.int64), len(y) - 2)
            t = x - i
            out[sel] = _hermite(t, y[i], y[i + 1], d[i] * h, d[i + 1] * h)
        return out

    def scalar(self, u: float) -> float:
        """Table value for one float, in plain Python (the scalar hot path)."""
        lo, hi, h, y, d = self._py[0] if u <= 1.0 else self._py[1]
        x = (u - lo) / h
        i = int(x)
        if i >= len(y) - 1:
            i = len(y) - 2
        t = x - i
        t2 = t * t
        t3 = t2 * t
        return ((2 * t3 - 3 * t2 + 1) * y[i] + (t3 - 2 * t2 + t) * d[i] * h
                + (-2 * t3 + 3 * t2) * y[i + 1] + (t3 - t2) * d[i + 1] * h)


def _hermite(t, y0, y1, m0, m1):
    t2 = t * t
    t3 = t2 * t
    return (2 * t3 - 3 * t2 + 1) * y0 + (t3 - 2 * t2 + t) * m0 + (-2 * t3 + 3 * t2) * y1 \
        + (t3 - t2) * m1


@lru_cache(maxsize=32)
def deflection_table(n: int, l0: float, a: float) -> DeflectionTable:
    """The (cached) :class:`DeflectionTable` of a geometry."""
    return DeflectionTable(n, l0, a)


#: A table costs about as much to build as this many closed-form evaluations of
#: delta_e (~15 ms against ~7 us). Whether a caller uses it is its explicit
#: choice (``table=`` of :func:`solve_equilibrium` and ``solve_pose``): a sweep
#: over many one-off designs passes ``table=False`` and never builds one.
TABLE_BREAK_EVEN = 2000


def table_for(n: int, l0: float, a: float, table: bool) -> DeflectionTable | None:
    """The geometry's (cached) table when ``table`` is asked for, else None (closed form)."""
    return deflection_table(n, l0, a) if table else None


def _exact_scalar(n: int, l0: float, a: float, u: float) -> float:
    back, _, _ = seg.profile_math(n, l0, a, u * l0)
    return math.hypot(back[-2], back[-1] - l0)


# --------------------------------------------------------------------------- geometry callables

def deflection_fn(design: EndEffectorDesign, method: str, table: bool = True):
    """``u -> delta_e`` for an array of ``u = l_a / l0`` with the chosen segment method.

    With ``table`` the fast method reads the geometry's cached table
    (:func:`deflection_table`, built on first use), else the closed form.
    """
    n, l0, a = design.segments, design.backbone_length, design.muscle_offset
    if method == "fast":
        tab = table_for(n, l0, a, table)

        def fast(u):
            u = np.asarray(u, dtype=float)
            if tab is None:
                tips, _ = seg.profile_numpy(n, l0, a, u.reshape(-1) * l0, nodes=False)
                return np.hypot(tips[:, 0], tips[:, 1] - l0).reshape(u.shape)
            out = np.empty(u.shape)
            inside = tab.contains(u)
            if inside.any():
                out[inside] = tab(u[inside])
            if (~inside).any():
                out[~inside] = tab.exact(u[~inside])
            return out
        return fast

    def other(u):
        u = np.asarray(u, dtype=float)
        prof = seg.planar_profile(n, l0, a, u * l0, method)
        tip = prof.tip
        return np.hypot(tip[..., 0], tip[..., 1] - l0)
    return other


def scalar_deflection_fn(design: EndEffectorDesign, method: str, table: bool = True):
    """``u -> delta_e`` for one float (the scalar hot paths), like :func:`deflection_fn`.

    With ``table`` the fast method reads the geometry's table in plain Python
    inside its range and the closed form elsewhere.
    """
    n, l0, a = design.segments, design.backbone_length, design.muscle_offset
    if method == "fast":
        tab = table_for(n, l0, a, table)

        if tab is None:
            def deflect(u: float) -> float:
                return _exact_scalar(n, l0, a, u)
        else:
            def deflect(u: float) -> float:
                if tab.u_lo <= u <= tab.u_hi and tab.u_lo < tab.u_hi:
                    return tab.scalar(u)
                return _exact_scalar(n, l0, a, u)
        return deflect
    fn = deflection_fn(design, method)

    def other(u: float) -> float:
        return float(fn(u))
    return other


def _check_pressure(design: EndEffectorDesign, p) -> None:
    if not (isinstance(p, (int, float)) and math.isfinite(p)):
        raise InputError(f"pressure must be a finite number of kPa, got {p!r}")
    if p < 0 or p > design.max_pressure:
        raise InputError(f"pressure = {p / KPA:.6g} kPa is out of range; allowed "
                         f"[0, {design.max_pressure / KPA:.6g}] kPa")


def _next_force(f: float, g: float, f_prev: float, g_prev: float, lo: float, hi: float,
                accelerate: bool, k: int) -> float:
    """The load for the next step.

    ``g = F* - F`` is positive below the equilibrium load and negative above
    it (more load, less contraction, less deflection), so every step narrows a
    bracket ``[lo, hi]``. The paper's plain step ``F <- F*`` is taken for the
    first two steps (the rows of Table 1) and whenever ``accelerate`` is off;
    afterwards a secant step, kept inside the bracket, or the bracket's midpoint.
    The plain iteration alone diverges when a muscle's contraction falls
    steeply with load (rate ``|dF*/dF| > 1``); the bracketed steps cannot.
    """
    plain = max(f + g, 0.0)  # the MPAM models take tensile loads only
    if not accelerate or k < 1:
        return plain
    if g != g_prev:
        step = f - g * (f - f_prev) / (g - g_prev)
        if lo < step < hi and math.isfinite(step):
            return step
    if math.isfinite(hi):
        return 0.5 * (lo + hi)
    return plain


def solve_equilibrium(design: EndEffectorDesign, pressure_pa: float,
                      contraction: ContractionFn | None = None, *, method: str = "fast",
                      tolerance: float = DEFAULT_TOLERANCE,
                      max_iterations: int = DEFAULT_MAX_ITERATIONS,
                      accelerate: bool = True, table: bool = True) -> MuscleEquilibrium:
    """Equilibrium of one muscle at ``pressure_pa`` (section 4 steps 1-5, Table 1).

    ``contraction`` is the MPAM model (see :data:`ContractionFn`); ``method``
    the segment solver (``"fast"``, ``"optimization"``, ``"four-bar"``). The
    first two steps are the paper's (``F = 0``, then ``F = F*``), so the first
    rows read like Table 1; with ``accelerate`` (default) the later steps are
    bracketed secant steps (:func:`_next_force`), without it the paper's plain
    fixed point. It has converged when ``|F* - F|`` is below the load that
    changes ``delta_e`` by ``tolerance`` (m). Every step is returned in
    :attr:`MuscleEquilibrium.iterations`. ``table``: read ``delta_e`` from the
    geometry's cached table (:func:`deflection_table`, built once, ~15 ms)
    instead of the closed form; ``False`` for a one-off design.
    """
    seg.check_choice("segment method", method, seg.SEGMENT_METHODS)
    pressure_pa = float(pressure_pa)
    _check_pressure(design, pressure_pa)
    if contraction is None:
        contraction = default_contraction(design, method)
    c = beam_gain(design)
    l0 = design.backbone_length
    lm = design.muscle.length
    deflect = scalar_deflection_fn(design, method, table)

    rows: list[EquilibriumStep] = []
    force = 0.0
    f_prev = g_prev = math.nan
    lo, hi = 0.0, math.inf
    g_tol = c * tolerance
    converged = False
    for k in range(max_iterations):
        delta = float(contraction(pressure_pa, force))
        if not math.isfinite(delta):
            break
        u = 1.0 - delta / lm
        if u <= 0.0:
            raise InputError(f"contraction {delta / MM:.6g} mm at {pressure_pa / KPA:.6g} kPa "
                             "leaves no muscle length")
        d = deflect(u)
        f_star = c * d
        rows.append(EquilibriumStep(force, delta, d, f_star))
        g = f_star - force
        if abs(g) <= g_tol:
            converged = True
            break
        if g > 0:
            lo = max(lo, force)
        else:
            hi = min(hi, force)
        nxt = _next_force(force, g, f_prev, g_prev, lo, hi, accelerate, k)
        f_prev, g_prev, force = force, g, nxt
    last = rows[-1] if rows else EquilibriumStep(0.0, math.nan, math.nan, math.nan)
    return MuscleEquilibrium(
        pressure_pa=pressure_pa, force_n=last.force_star_n, contraction_m=last.contraction_m,
        muscle_length_m=l0 * (1.0 - last.contraction_m / lm), deflection_m=last.deflection_m,
        converged=converged, iterations=tuple(rows),
        residual=abs(last.force_star_n - last.force_n))


@dataclass(frozen=True)
class BatchEquilibrium:
    """Equilibria of one muscle for a batch of pressures (arrays of shape ``(N,)``)."""

    pressure_pa: np.ndarray
    force_n: np.ndarray
    contraction_m: np.ndarray
    muscle_length_m: np.ndarray
    deflection_m: np.ndarray
    converged: np.ndarray
    iterations: np.ndarray
    residual: np.ndarray


def solve_equilibrium_batch(design: EndEffectorDesign, pressures_pa,
                            contraction: ContractionFn | None = None, *, method: str = "fast",
                            tolerance: float = DEFAULT_TOLERANCE,
                            max_iterations: int = DEFAULT_MAX_ITERATIONS,
                            accelerate: bool = True, table: bool = True) -> BatchEquilibrium:
    """:func:`solve_equilibrium` for a 1-D array of pressures, vectorised.

    Every element takes the same steps as the scalar solver, so a batch equals
    the scalar calls; elements that have converged drop out of the iteration.
    """
    seg.check_choice("segment method", method, seg.SEGMENT_METHODS)
    p = np.asarray(pressures_pa, dtype=float).reshape(-1)
    if contraction is None:
        contraction = default_contraction(design, method)
    c = beam_gain(design)
    l0 = design.backbone_length
    lm = design.muscle.length
    deflect = deflection_fn(design, method, table)
    m = p.shape[0]
    force = np.zeros(m)
    f_prev = np.full(m, np.nan)
    g_prev = np.full(m, np.nan)
    lo = np.zeros(m)
    hi = np.full(m, np.inf)
    out_f = np.full(m, np.nan)
    out_c = np.full(m, np.nan)
    out_d = np.full(m, np.nan)
    out_r = np.full(m, np.nan)
    iters = np.zeros(m, dtype=np.int64)
    done = np.zeros(m, dtype=bool)
    active = np.arange(m)
    g_tol = c * tolerance
    for k in range(max_iterations):
        if active.size == 0:
            break
        fa = force[active]
        delta = np.asarray(contraction(p[active], fa), dtype=float) * np.ones(active.size)
        u = 1.0 - delta / lm
        if np.any(u <= 0.0):
            raise InputError("an MPAM contraction leaves no muscle length")
        d = deflect(u)
        f_star = c * d
        g = f_star - fa
        iters[active] += 1
        out_f[active] = f_star
        out_c[active] = delta
        out_d[active] = d
        out_r[active] = np.abs(g)
        fin = np.abs(g) <= g_tol
        done[active[fin]] = True
        la, ha = lo[active], hi[active]
        la = np.where(g > 0, np.maximum(la, fa), la)
        ha = np.where(g > 0, ha, np.minimum(ha, fa))
        # Next load, as in _next_force.
        nxt = np.maximum(fa + g, 0.0)
        if accelerate and k >= 1:
            f0, g0 = f_prev[active], g_prev[active]
            with np.errstate(divide="ignore", invalid="ignore"):
                step = fa - g * (fa - f0) / (g - g0)
            ok = (g != g0) & np.isfinite(step) & (step > la) & (step < ha)
            mid = np.where(np.isfinite(ha), 0.5 * (la + ha), nxt)
            nxt = np.where(ok, step, mid)
        lo[active], hi[active] = la, ha
        f_prev[active] = fa
        g_prev[active] = g
        force[active] = nxt
        active = active[~fin]
    return BatchEquilibrium(p, out_f, out_c, l0 * (1.0 - out_c / lm), out_d, done, iters, out_r)
