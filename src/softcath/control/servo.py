"""Closed-loop tip control: the model's inverse kinematics, corrected by what a camera sees.

The paper's inverse kinematics is open loop (section 5.1): the model's
pressures go to the valves and whatever the model gets wrong stays wrong -
about 9 deg at the farthest reach on its prototype (section 5.3). Section 6
names the remedy, "model-based control strategies". :class:`ServoController`
is one:

* **Reference**: a new target is approached along a straight line at no
  more than ``max_speed_m_s`` (60 mm/s): what a mismatched model gets wrong
  about the motion still under way (speed times the pneumatics' lag) is what
  overshoots, so the speed bounds the overshoot. A path slower than that is
  followed as it is.
* **Feed-forward**: the model-based inverse kinematics of the *nominal*
  design (:class:`softcath.inverse.IKSolver`) at the reference, led by its
  velocity times ``lead_s`` (the pneumatics' lag).
* **Feedback**: the measured front-view error ``e = reference - predicted``
  moves the *aim point* of the inverse kinematics. ``predicted`` is the
  measurement plus the model's motion still to come (a Smith predictor:
  the model's tip at the set-points sent, minus the model's tip at the
  set-points through a ``lag_s`` first-order lag at the moment the frame was
  exposed), so the camera's frame of latency and the pneumatics' lag do not
  make the loop push on what is already under way:
  ``aim = reference + b + kp e`` with the integral ``b += ki e dt``. The inverse
  kinematics turns the aim into pressures, so a correction ``da`` costs
  ``dp = J^-1 da``, J the model's Jacobian (front-view mm per kPa of the
  sector's two pressures, :meth:`ServoController.jacobian_mm_per_kpa`) - the
  inverse kinematics is that Jacobian's large-signal form, and it also keeps
  the sector switches and the minimum working pressure (section 5.1) right.
* **Bounds and anti-windup**: the inverse kinematics keeps every pressure
  within [first working pressure, design maximum] and moves an aim outside
  the model's workspace onto its boundary (Fig. 25); the integral is then
  pulled back so that target + integral sits on that boundary, so a
  target the device cannot reach converges to the clamped point and a later
  reachable target is not delayed by a wound-up integral. Pressures are
  clipped to [0, ``design.max_pressure``] (827 kPa) once more at the end.
* **Rate limit**: no set-point moves faster than ``max_rate_kpa_per_s``; the
  integral stands still on a frame whose step was limited.
* **Lost tracking**: a frame without a measurement leaves everything as it
  was; after more than ``lost_frames`` in a row the controller holds the last
  pressures it sent while it still saw the tip (``mode == "hold"``), and if
  the target moves meanwhile it follows it open loop on the feed-forward
  alone (``"open_loop_fallback"``). Both are flagged ``tracking_lost``. The
  integral is kept and used again when the tip is seen again.
* **The muscles' onset** (``correction="onset"``, the default): the model's
  MPAM curve is flat up to its first working pressure (142 kPa) and steep
  just above it, and that low end is where a device differs most - its
  initial gap (eq. 3-4) sets the pressure at which its muscles begin to
  pull, 100-260 kPa on 15 % devices against the model's 142 kPa. There the
  two sides of a muscle's ray do not meet: the inverse kinematics switches
  the neighbouring muscle from its first working pressure to off and the
  other from off to its first working pressure, which the model sees as no
  motion and such a device as a jump of a millimetre or more, so the loop
  chatters between the two pairs; and a step from rest overshoots while the
  device's curve runs ahead of the model's. The controller estimates one
  pressure shift ``s`` (the device's muscles at ``p`` bend the backbone as
  the model's do at ``p + s``; started at 0, the design) from every
  measurement: the measured tip is inverted for the shift that explains it
  at the set-points of its exposure (through the assumed lag), and fused with
  the estimate as a Kalman filter would, with the measurement's spread
  ``onset_noise_mm`` over the corrected curve's slope, a prior of
  ``onset_prior_kpa`` and ``onset_drift_kpa`` of freedom a measurement (one
  shift is not the whole difference of two MPAM curves). The set-points are
  the inverse kinematics' pressures less ``s`` (so a muscle may be sent
  less than the model's first working pressure: the device's begins lower),
  and the predictor uses the corrected model. The first motion of a step
  already gives it; it needs the pneumatics' lag ``lag_s`` to be right
  (the lag it assumes otherwise reads as a shift).
* **Online affine correction** (``correction="rls"``, optional): recursive
  least squares (forgetting factor ``rls_forgetting``) of an affine map from
  the model's front-view tip to the measured one, ``y = M y_model + c``,
  started at the identity (the design), refitted on every measurement. The
  feed-forward then inverts the corrected model: it aims where the model
  must point for the device to land on the target, so the integral has
  less to do when the target moves.

All in SI (m, Pa, s); the settings read in the units their names carry.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from ..design import EndEffectorDesign
from ..errors import InputError, check_choice, check_finite, check_range
from ..units import KPA, MM

__all__ = ["ServoSettings", "ServoCommand", "ServoController", "SERVO_MODES", "CORRECTIONS"]

#: What the controller is doing (:attr:`ServoCommand.mode`).
SERVO_MODES = ("closed_loop", "open_loop", "hold", "open_loop_fallback")
#: Online model corrections.
CORRECTIONS = ("none", "rls", "onset")


@dataclass(frozen=True)
class ServoSettings:
    """Gains and limits of :class:`ServoController`."""

    #: share of the measured error added to the aim at once (1)
    kp: float = 0.1
    #: integral gain, 1/s (the error's share added per second)
    ki_per_s: float = 8.0
    #: the fastest a set-point may move, kPa/s (0 -> 827 kPa in about 0.2 s)
    max_rate_kpa_per_s: float = 4000.0
    #: frames without a measurement before the controller holds and falls back
    lost_frames: int = 3
    #: the target is led by its velocity times this (the pneumatics' lag), s
    lead_s: float = 0.05
    #: the tip is led to a new target no faster than this, m/s: the model's error
    #: on the motion still under way (pneumatic lag times speed) is what overshoots
    max_speed_m_s: float = 0.06
    #: targets moving faster than this are steps, not paths: no lead, m/s
    max_lead_speed_m_s: float = 0.07
    #: a target this close to the axis is rest: every muscle vented (as the
    #: thumb-stick's dead zone, section 5.2), the integral left alone, m
    rest_radius_m: float = 0.2e-3
    #: predict where the tip is going (a Smith predictor): the measurement plus the
    #: model's motion still to come from the set-points already sent, through a
    #: first-order lag of ``lag_s`` for the pneumatics
    predictor: bool = True
    #: the pneumatics' time constant the predictor assumes, s (a first-order lag, docs/
    #: hardware.md: ~50 ms; the firmware's pressure controller follows the rate-limited
    #: set-points within a frame: softcath.sim.closed_loop.servo_settings)
    lag_s: float = 0.05
    #: "none", "rls" or "onset" (module docstring)
    correction: str = "onset"
    #: RLS forgetting factor per measurement
    rls_forgetting: float = 0.995
    #: onset correction: the prior spread of the muscles' pressure shift, kPa (a 15 %
    #: device's MPAM curve sits 60-120 kPa from the design's, docs/closed-loop.md)
    onset_prior_kpa: float = 60.0
    #: onset correction: the largest shift believed, kPa (a larger one would put the
    #: corrected first working pressure below zero or the whole curve past the maximum)
    onset_limit_kpa: float = 130.0
    #: onset correction: what a measurement is trusted to, mm (the tracker's noise plus
    #: the model's other errors, which the shift is not meant to absorb)
    onset_noise_mm: float = 0.3
    #: onset correction: how far the shift may move between measurements, kPa (one shift
    #: is not the whole difference of two MPAM curves: what it stands for changes along
    #: the curve, and the estimate follows)
    onset_drift_kpa: float = 5.0

    def __post_init__(self) -> None:
        check_range("kp", self.kp, "", 0.0, 2.0)
        check_range("ki_per_s", self.ki_per_s, "1/s", 0.0, 200.0)
        check_range("max_rate_kpa_per_s", self.max_rate_kpa_per_s, "kPa/s", 0.0, 1e6,
                    low_open=True)
        if not (isinstance(self.lost_frames, int) and 0 <= self.lost_frames <= 1000):
            raise InputError(f"lost_frames = {self.lost_frames!r} must be a whole number "
                             "in [0, 1000]")
        check_range("lead_s", self.lead_s, "s", 0.0, 1.0)
        check_range("max_speed_m_s", self.max_speed_m_s, "m/s", 0.0, 10.0, low_open=True)
        check_range("max_lead_speed_m_s", self.max_lead_speed_m_s, "m/s", 0.0, 10.0)
        check_range("rest_radius_m", self.rest_radius_m, "m", 0.0, 5e-3)
        check_range("lag_s", self.lag_s, "s", 0.0, 1.0, low_open=True)
        check_choice("correction", self.correction, CORRECTIONS)
        check_range("rls_forgetting", self.rls_forgetting, "", 0.9, 1.0)
        check_range("onset_prior_kpa", self.onset_prior_kpa, "kPa", 0.0, 500.0, low_open=True)
        check_range("onset_limit_kpa", self.onset_limit_kpa, "kPa", 0.0, 500.0)
        check_range("onset_noise_mm", self.onset_noise_mm, "mm", 0.0, 10.0, low_open=True)
        check_range("onset_drift_kpa", self.onset_drift_kpa, "kPa", 0.0, 500.0)

    def replace(self, **changes) -> ServoSettings:
        return replace(self, **changes)


@dataclass(frozen=True)
class ServoCommand:
    """One update's answer.

    Attributes:
        time_s: when it was computed.
        target_m: the target (x, y), m, front view.
        aim_m: where the inverse kinematics was asked to point (x, y), m.
        reached_m: the aim as the model's workspace allows it (the clamped point).
        pressures_pa: the set-points (R, G, B), Pa, within [0, max_pressure].
        mode: one of :data:`SERVO_MODES`.
        measured_m: the measurement used (x, y), m, or None.
        error_m: target minus measurement (x, y), m, or None.
        clamped: the aim was outside the model's workspace (anti-windup acted).
        rate_limited: a set-point step was cut by the rate limit.
        lost_frames: frames in a row without a measurement.
        flags: ``tracking_lost``, ``clamped``, ``rate_limited``, ``no_measurement``.
        onset_shift_pa: the onset correction's estimate then (0 without it), Pa.
    """

    time_s: float
    target_m: np.ndarray
    aim_m: np.ndarray
    reached_m: np.ndarray
    pressures_pa: np.ndarray
    mode: str
    measured_m: np.ndarray | None
    error_m: np.ndarray | None
    clamped: bool
    rate_limited: bool
    lost_frames: int
    flags: tuple = field(default_factory=tuple)
    onset_shift_pa: float = 0.0


class _AffineRLS:
    """Recursive least squares of y = M x + c (x, y in the front view, m)."""

    def __init__(self, forgetting: float) -> None:
        self.lam = forgetting
        self.theta = np.array([[1.0, 0.0], [0.0, 1.0], [0.0, 0.0]])  # rows: M^T, then c
        self.P = np.diag([1e2, 1e2, 1e-2])  # x in m ~ 1e-2, c ~ 1e-3: scaled priors
        self.count = 0

    def update(self, x: np.ndarray, y: np.ndarray) -> None:
        phi = np.array([x[0], x[1], 1.0])
        Pphi = self.P @ phi
        gain = Pphi / (self.lam + phi @ Pphi)
        self.theta += np.outer(gain, y - phi @ self.theta)
        self.P = (self.P - np.outer(gain, Pphi)) / self.lam
        self.count += 1

    def predict(self, x: np.ndarray) -> np.ndarray:
        return np.array([x[0], x[1], 1.0]) @ self.theta

    def invert(self, y: np.ndarray) -> np.ndarray | None:
        """The model point x that the map sends to y (None if the map is degenerate)."""
        M = self.theta[:2].T
        if abs(np.linalg.det(M)) < 0.25:  # a sane correction does not shrink a mm below 0.5 mm
            return None
        return np.linalg.solve(M, y - self.theta[2])


class _OnsetShift:
    """One pressure shift ``s`` (Pa), estimated: the device's muscles at ``p`` bend the
    backbone as the model's do at ``p + s``. Started at 0 (the design) with a prior spread.

    Each measurement is inverted for the shift that explains it (a search along the
    shift: the model's curve is flat below its first working pressure, where a
    linearisation at the estimate sees nothing), with the spread the measurement's
    noise over the curve's slope there; the two are fused as a Kalman filter does.
    """

    def __init__(self, prior_pa: float, limit_pa: float, noise_m: float,
                 drift_pa: float) -> None:
        self.shift_pa = 0.0
        self.var = prior_pa**2
        self.limit = limit_pa
        self.noise_m = noise_m
        self.drift_var = drift_pa**2
        self.grid = np.linspace(-limit_pa, limit_pa, 27)
        self.count = 0

    def update(self, measured_m: np.ndarray,
               expected: Callable[[np.ndarray], np.ndarray]) -> None:
        """One measurement of the tip, and the model's tips (n, 2) at n shifts (n,)."""
        miss = np.linalg.norm(expected(self.grid) - measured_m, axis=1)
        k = int(np.argmin(miss))
        if k in (0, len(self.grid) - 1):
            best = float(self.grid[k])
        else:  # the parabola through the three nearest
            a, b, c = miss[k - 1], miss[k], miss[k + 1]
            den = a - 2 * b + c
            step = self.grid[1] - self.grid[0]
            best = float(self.grid[k] + (0.5 * (a - c) / den * step if den > 0 else 0.0))
        h = 5e3
        up, down = expected(np.array([best + h, best - h]))
        slope = np.linalg.norm(up - down) / (2 * h)  # m/Pa
        if slope * h < 1e-6:
            return  # no muscle where its curve bends: the measurement says nothing of s
        self.var += self.drift_var
        var_meas = (self.noise_m / slope) ** 2
        gain = self.var / (self.var + var_meas)
        self.shift_pa = float(np.clip(self.shift_pa + gain * (best - self.shift_pa),
                                      -self.limit, self.limit))
        self.var *= var_meas / (self.var + var_meas)
        self.count += 1


class ServoController:
    """Closed-loop front-view tip control on the nominal design (module docstring).

    Args:
        design: the nominal design (all the controller knows of the device).
        settings: :class:`ServoSettings`.
        solver: the inverse kinematics to use (default ``get_solver(design)``).
        closed_loop: start closed loop (False: feed-forward only, for comparison).
    """

    def __init__(self, design: EndEffectorDesign, settings: ServoSettings | None = None, *,
                 solver=None, closed_loop: bool = True) -> None:
        if solver is None:
            from ..inverse import get_solver

            solver = get_solver(design)
        self.design = design
        self.solver = solver
        self.settings = settings or ServoSettings()
        self.closed_loop = bool(closed_loop)
        st = self.settings
        self._rls = _AffineRLS(st.rls_forgetting) if st.correction == "rls" else None
        self._onset = (_OnsetShift(st.onset_prior_kpa * KPA, st.onset_limit_kpa * KPA,
                                   st.onset_noise_mm * MM, st.onset_drift_kpa * KPA)
                       if st.correction == "onset" else None)
        self.reset()

    def reset(self) -> None:
        """Back to rest: target at the centre, all muscles vented, integral cleared."""
        self.target = np.zeros(2)
        self.reference = np.zeros(2)  # the target as the tip is led to it (max_speed_m_s)
        self.integral = np.zeros(2)
        self.pressures = np.zeros(3)
        self.safe_pressures = np.zeros(3)
        self.lost = 0
        self._time: float | None = None
        self._targets: deque = deque(maxlen=64)  # (time, target) for delayed measurements
        self._target_at_loss: np.ndarray | None = None
        self._velocity = np.zeros(2)
        self._lagged = np.zeros(3)            # the set-points through the assumed lag
        self._lag_history: deque = deque(maxlen=64)  # (time, _lagged)
        self._clamped = False

    # ------------------------------------------------------------ inputs
    def set_target(self, target_m, time_s: float | None = None) -> None:
        """The front-view target (x, y), m. ``time_s`` is accepted for the record only."""
        t = check_finite("target", target_m, "m").reshape(-1)
        if t.shape != (2,):
            raise InputError(f"a target is (x, y) in mm; got {t.size} numbers")
        self.target = t.astype(float)

    def set_closed_loop(self, on: bool) -> None:
        self.closed_loop = bool(on)

    def start_from(self, pressures_pa, target_m) -> None:
        """Take over a device already held at ``pressures_pa`` with the tip led to ``target_m``.

        For closing the loop on a running device (the teleoperation page's
        toggle): the controller starts from rest (:meth:`reset`) but with the
        set-points it takes over, so its first update holds them and the rate
        limit counts from them. The reference starts where the model puts the
        tip at those set-points (at the target, for the model's own pressures
        of it) and is led from there to the target as any new target is: after
        a vent it starts at the centre, never at a target set before the vent.
        """
        self.reset()
        p = np.clip(check_finite("pressures", pressures_pa, "Pa").reshape(3), 0.0,
                    self.design.max_pressure)
        self.pressures = p.copy()
        self.safe_pressures = p.copy()
        self._lagged = p.copy()
        self.set_target(target_m)
        self.reference = np.asarray(self.model_xy(p), float).reshape(2).copy() \
            if np.any(p > 0) else np.zeros(2)

    def target_at(self, time_s: float | None) -> np.ndarray:
        """The reference in force at ``time_s`` (for a measurement of a frame exposed then)."""
        if time_s is None or not self._targets:
            return self.reference
        best = self._targets[0][1]
        for t, x in self._targets:
            if t <= time_s + 1e-9:
                best = x
            else:
                break
        return best

    # ------------------------------------------------------------ model
    def _ik(self, aim: np.ndarray):
        return self.solver.solve(aim, "model", predict="tables")

    def height_at(self, xy) -> float:
        """The model's tip height (m) at the front-view point ``xy`` (for the camera)."""
        res = self._ik(np.asarray(xy, float))
        return float(res.predicted_tip_m[2])

    def model_xy(self, pressures_pa) -> np.ndarray:
        """The model's front-view tip at the pressures (its pair tables where they cover
        the pressures: at most two muscles on, each at least at its first working pressure;
        the forward model itself elsewhere, as in a rate-limited change of sector)."""
        p = np.asarray(pressures_pa, float)
        surface = self.solver.surface
        on = p > 0
        if on.sum() <= 2 and np.all(p[on] >= surface.low_pa[on]):
            return np.asarray(surface.tip_one(p))[:2]
        return np.asarray(self.solver.forward.tips(p.reshape(1, 3)))[0, :2]

    @property
    def onset_shift_pa(self) -> float:
        """The estimated pressure shift of the device's muscles (Pa; 0 without the onset
        correction): set-points are the model's pressures minus it."""
        return 0.0 if self._onset is None else self._onset.shift_pa

    def _to_device(self, model_pa: np.ndarray, shift_pa: float | None = None) -> np.ndarray:
        """Set-points for the model's pressures: each muscle that is on, less the shift."""
        s = self.onset_shift_pa if shift_pa is None else shift_pa
        p = np.asarray(model_pa, float)
        return np.where(p > 0, np.clip(p - s, 0.0, self.design.max_pressure), 0.0)

    def corrected_xy(self, pressures_pa, shift_pa: float | None = None) -> np.ndarray:
        """The front-view tip the corrected model expects of the device at the set-points:
        the model's at each muscle's pressure plus the shift (below the model's first
        working pressure its curve is flat, and the muscle is taken as off)."""
        s = self.onset_shift_pa if shift_pa is None else shift_pa
        p = np.asarray(pressures_pa, float)
        if s == 0.0:
            return self.model_xy(p)
        q = np.where(p > 0, np.minimum(p + s, self.design.max_pressure), 0.0)
        q = np.where(q >= self.solver.surface.low_pa, q, 0.0)
        return self.model_xy(q)

    def _corrected_many(self, pressures_pa, shifts_pa: np.ndarray) -> np.ndarray:
        """:meth:`corrected_xy` at one set of pressures for many shifts, (n, 2), in one call
        of the pair tables."""
        p = np.asarray(pressures_pa, float)
        q = np.where(p > 0, np.minimum(p + np.asarray(shifts_pa, float)[:, None],
                                       self.design.max_pressure), 0.0)
        q = np.where(q >= self.solver.surface.low_pa, q, 0.0)
        if np.any(np.count_nonzero(q, axis=1) > 2):  # beyond the tables: one by one
            return np.array([self.model_xy(row) for row in q])
        return np.asarray(self.solver.surface.tips(q))[:, :2]

    def _learn_onset(self, measured: np.ndarray, seen_at: float) -> None:
        """One step of the onset filter on a measurement of a frame exposed at ``seen_at``."""
        then = self._lagged_at(seen_at)
        self._onset.update(measured, lambda shifts: self._corrected_many(then, shifts))

    def jacobian_mm_per_kpa(self, pressures_pa) -> np.ndarray | None:
        """d(front-view tip, mm) / d(pressure, kPa) of the model's two active muscles (2x2).

        Columns follow the muscles in R, G, B order; None when fewer than two
        muscles are on (one muscle moves the tip along its ray only).
        """
        p = np.asarray(pressures_pa, float)
        on = np.flatnonzero(p > 0)
        if on.size != 2:
            return None
        i, j = int(on[0]), int(on[1])
        J = np.empty((2, 2))
        for col, k in enumerate((i, j)):
            h = 2e3
            up, down = p.copy(), p.copy()
            up[k] = min(p[k] + h, self.design.max_pressure)
            down[k] = max(p[k] - h, 1.0)
            J[:, col] = (self.model_xy(up) - self.model_xy(down)) / ((up[k] - down[k]) / KPA)
        return J / MM

    def _move_reference(self, dt: float) -> None:
        """Lead the reference toward the target at no more than ``max_speed_m_s``."""
        s = self.settings
        before = self.reference
        step = self.target - before
        dist = float(np.linalg.norm(step))
        reach = s.max_speed_m_s * dt
        self.reference = self.target.copy() if dist <= reach else before + step * (reach / dist)
        v = (self.reference - before) / dt if dt > 0 else np.zeros(2)
        # a path is led by its velocity; a jump (a step, a click) is not a path
        self._velocity = v if np.linalg.norm(v) <= s.max_lead_speed_m_s else np.zeros(2)

    def _lagged_at(self, time_s: float) -> np.ndarray:
        """The set-points through the assumed lag at ``time_s`` (from the history)."""
        then = self._lag_history[0][1] if self._lag_history else self._lagged
        for t, p in self._lag_history:
            if t <= time_s + 1e-9:
                then = p
            else:
                break
        return then

    def _predicted(self, measured: np.ndarray, seen_at: float) -> np.ndarray:
        """Where the measured tip is going: plus the model's motion still to come."""
        if not self.settings.predictor or not self._lag_history:
            return measured
        then = self.corrected_xy(self._lagged_at(seen_at))
        return measured + (self.corrected_xy(self.pressures) - then)

    # ------------------------------------------------------------ the update
    def update(self, time_s: float, measured_m=None, measured_at_s: float | None = None
               ) -> ServoCommand:
        """One control step at ``time_s`` with the latest measurement (or None).

        ``measured_at_s`` is when the measured frame was exposed (it is
        compared with the target of that moment); default ``time_s``.
        """
        s = self.settings
        dt = 0.0 if self._time is None else max(0.0, time_s - self._time)
        self._time = time_s
        flags = []
        self._move_reference(dt)
        self._targets.append((time_s, self.reference.copy()))
        y = None
        if measured_m is not None:
            y = check_finite("measured tip", measured_m, "m").reshape(2)
        if s.predictor or self._onset is not None:
            if dt > 0:
                self._lagged += (self.pressures - self._lagged) * (1 - math.exp(-dt / s.lag_s))
            self._lag_history.append((time_s, self._lagged.copy()))
        err = None
        if y is None:
            self.lost += 1
            flags.append("no_measurement")
        else:
            self.lost = 0
            self._target_at_loss = None
            seen_at = measured_at_s if measured_at_s is not None else time_s
            if self._onset is not None and self.closed_loop and not self._clamped:
                # (at the workspace's boundary a device that falls short reads as a shift
                # without end: the estimate stands still there, as the integral does)
                self._learn_onset(y, seen_at)
            err = self.target_at(seen_at) - self._predicted(y, seen_at)
            if self._rls is not None:
                self._rls.update(self.model_xy(self.pressures), y)
        lost = self.lost > s.lost_frames
        if lost and self._target_at_loss is None:
            self._target_at_loss = self.target.copy()
        lead = self.reference + self._velocity * s.lead_s
        if not self.closed_loop:
            mode = "open_loop"
        elif lost:
            moved = np.linalg.norm(self.target - self._target_at_loss) > 1e-6
            mode = "open_loop_fallback" if moved else "hold"
            flags.append("tracking_lost")
        else:
            mode = "closed_loop"
        integral_before = self.integral.copy()
        if mode == "closed_loop" and err is not None:
            self.integral = self.integral + s.ki_per_s * dt * err
            aim = lead + self.integral + s.kp * err
        elif mode == "closed_loop":
            aim = lead + self.integral  # between measurements: the last correction
        else:
            aim = lead  # feed-forward alone
        if self._rls is not None and mode == "closed_loop" and self._rls.count >= 8:
            model_aim = self._rls.invert(aim)
            if model_aim is not None:
                aim = model_aim
        at_rest = float(np.linalg.norm(self.reference)) <= s.rest_radius_m
        if at_rest:
            self.integral = integral_before
            wanted, reached, clamped = np.zeros(3), np.zeros(2), False
            aim = self.reference.copy()
        elif mode == "hold":
            wanted = self.safe_pressures.copy()
            reached = aim
            clamped = False
        else:
            res = self._ik(aim)
            wanted = self._to_device(res.pressures_pa)
            reached = np.asarray(res.reached_m, float)
            clamped = bool(res.clamped)
        if clamped and mode == "closed_loop":
            # anti-windup: the integral may carry the aim to the workspace's boundary, not
            # beyond (the proportional part is not state and is left out)
            held = self._ik(lead + self.integral)
            if held.clamped:
                self.integral = np.asarray(held.reached_m, float) - lead
            flags.append("clamped")
        step_max = s.max_rate_kpa_per_s * KPA * dt  # the first update (dt = 0) holds
        step = np.clip(wanted - self.pressures, -step_max, step_max)
        rate_limited = bool(np.any(np.abs(wanted - self.pressures) > step_max + 1e-9))
        if rate_limited:
            flags.append("rate_limited")
            if mode == "closed_loop" and not clamped:
                self.integral = integral_before  # conditional integration
        p = np.clip(self.pressures + step, 0.0, self.design.max_pressure)
        self.pressures = p
        self._clamped = clamped
        if mode == "closed_loop" and err is not None:
            self.safe_pressures = p.copy()
        return ServoCommand(time_s, self.target.copy(), aim.copy(), reached.copy(), p.copy(),
                            mode, y, err, clamped, rate_limited, self.lost, tuple(flags),
                            self.onset_shift_pa)
