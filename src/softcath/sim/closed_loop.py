"""Closed-loop runs on a simulated device: a step to a target, a path at a speed.

:func:`run_loop` is the loop a real set-up runs, in simulated time: every
camera frame (``1 / fps``) the device delivers the frame exposed one period
earlier, the tracker (:class:`softcath.vision.track.TipTracker`) measures
the tip mark, the measurement becomes the front-view tip (endoscope: the
mark's ray at the model's tip height, :func:`softcath.vision.track.front_view_tip`;
stereo: the triangulated tip), the controller
(:class:`softcath.control.servo.ServoController`) answers with set-points,
and the pneumatics run until the next frame. The record keeps, per frame,
the target, the true tip (the device's ground truth, for the figures only),
the measured tip, the set-points and the controller's mode; and the wall
time the tracker and the controller took (the real-time budget).

:func:`servo_step` and :func:`servo_path` are the experiments of
docs/closed-loop.md; :func:`seeded_targets` the 12 targets across the
hexagon of the benchmark.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..control.servo import ServoController, ServoSettings
from ..design import EndEffectorDesign
from ..errors import InputError, check_range
from ..units import KPA, MM, MS
from ..vision.track import TipTracker, front_view_tip, stereo_tip
from .device import SimulatedDevice

__all__ = ["LoopRecord", "run_loop", "servo_step", "servo_path", "StepResult", "PathResult",
           "seeded_targets", "path_schedule", "SETTLE_BAND", "make_device", "servo_settings",
           "settings_for", "PLANT_LAG_S"]

#: Settling band of a step: 2 % of the step (the usual control-engineering criterion).
SETTLE_BAND = 0.02

#: How far the firmware's pressure controller (``pneumatics="plant"``) lags the controller's
#: rate-limited set-points, s: one camera frame at 60 fps. Measured on the simavr plant: a
#: set-point moving 67 kPa a frame (4000 kPa/s) is met within 3 kPa by the next frame
#: (docs/closed-loop.md), where the ``"lag"`` back-end's 50 ms would leave it a third behind.
PLANT_LAG_S = 1.0 / 60.0


def servo_settings(pneumatics: str, lag_tau_s: float = 0.05, **changes) -> ServoSettings:
    """The controller's settings for the pneumatics it drives: the predictor's lag and the
    lead are the pneumatics' own (``"plant"``: :data:`PLANT_LAG_S`; ``"lag"``: its tau)."""
    lag = PLANT_LAG_S if pneumatics == "plant" else float(lag_tau_s)
    return ServoSettings(lag_s=lag, lead_s=lag).replace(**changes)


def settings_for(device: SimulatedDevice, settings: ServoSettings | None = None
                 ) -> ServoSettings:
    """``settings``, or else :func:`servo_settings` of the device's pneumatics."""
    return settings if settings is not None else servo_settings(device.pneumatics,
                                                                device.lag_tau_s)


@dataclass
class LoopRecord:
    """Per-frame arrays of one run (SI; rows are camera frames)."""

    time_s: np.ndarray
    target_m: np.ndarray       #: (n, 2)
    tip_m: np.ndarray          #: (n, 3) true tip at the frame time (ground truth)
    measured_m: np.ndarray     #: (n, 2) measured front-view tip (NaN when lost)
    measured_3d_m: np.ndarray  #: (n, 3) stereo: the triangulated tip (NaN otherwise)
    setpoints_pa: np.ndarray   #: (n, 3)
    mode: list
    flags: list
    track_ms: np.ndarray       #: wall time of the tracker per frame
    control_ms: np.ndarray     #: wall time of the measurement-to-set-point step per frame
    measured_pa: np.ndarray | None = None  #: (n, 3) the transducers' readings at the frame

    @property
    def error_m(self) -> np.ndarray:
        """Front-view distance of the true tip from the target, per frame."""
        return np.linalg.norm(self.tip_m[:, :2] - self.target_m, axis=1)

    @property
    def lost_frames(self) -> int:
        return int(np.sum(np.isnan(self.measured_m[:, 0])))


def make_device(design: EndEffectorDesign, **kw) -> SimulatedDevice:
    return SimulatedDevice(design, **kw)


def run_loop(device: SimulatedDevice, controller: ServoController,
             schedule: Callable[[float], np.ndarray], duration_s: float, *,
             start_s: float = 0.0) -> LoopRecord:
    """Run the camera-rate loop for ``duration_s`` with the target ``schedule(t)`` (m)."""
    check_range("duration", duration_s, "s", 0.0, 3600.0, low_open=True)
    period = 1.0 / device.fps
    n = int(math.floor(duration_s / period + 1e-9))
    stereo = device.camera_kind == "stereo"
    trackers = [TipTracker(cam, device.scene.marker_radius) for cam in device.cameras]
    rows = {k: [] for k in ("t", "target", "tip", "meas", "m3", "set", "mode", "flags",
                            "trk", "ctl", "mpa")}
    t0 = device.time_s
    for k in range(n + 1):
        t = t0 + k * period
        device.advance_to(t)
        frame = device.capture()
        rows["mpa"].append(device.measured_pa)
        c0 = time.perf_counter()
        meas = None
        meas3 = np.full(3, np.nan)
        exposed = None
        if frame is not None:
            exposed = frame.exposed_s - t0
            obs = [tr.update(img) for tr, img in zip(trackers, frame.images, strict=True)]
            trk = (time.perf_counter() - c0) / MS
            if all(o is not None for o in obs):
                if stereo:
                    meas3 = stereo_tip(device.rig, obs[0], obs[1])
                    meas = meas3[:2]
                else:
                    meas = front_view_tip(obs[0], device.cameras[0], controller.height_at)
        else:
            trk = 0.0
        target = np.asarray(schedule(t - t0), float)
        controller.set_target(target, t - t0)
        cmd = controller.update(t - t0, meas, exposed)
        ctl = (time.perf_counter() - c0) / MS
        device.set_pressures(cmd.pressures_pa)
        tip, _ = device.pose()
        rows["t"].append(t - t0)
        rows["target"].append(target)
        rows["tip"].append(tip.copy())
        rows["meas"].append(np.full(2, np.nan) if meas is None else meas)
        rows["m3"].append(meas3)
        rows["set"].append(cmd.pressures_pa)
        rows["mode"].append(cmd.mode)
        rows["flags"].append(cmd.flags)
        rows["trk"].append(trk)
        rows["ctl"].append(ctl)
    return LoopRecord(np.array(rows["t"]), np.array(rows["target"]), np.array(rows["tip"]),
                      np.array(rows["meas"]), np.array(rows["m3"]), np.array(rows["set"]),
                      rows["mode"], rows["flags"], np.array(rows["trk"]), np.array(rows["ctl"]),
                      np.array(rows["mpa"]))


# ------------------------------------------------------------------ a step

@dataclass
class StepResult:
    """A step from rest to a target, closed loop, and the same device open loop."""

    target_m: np.ndarray
    reachable: bool                 #: inside the device's own workspace
    open_loop_tip_m: np.ndarray     #: the device's tip at the model's pressures
    open_loop_error_m: float
    open_loop_angle_deg: float      #: angle between target and open-loop tip, front view
    closed_loop_error_m: float      #: steady state: mean over the last 0.25 s
    settling_s: float               #: to within 2 % of the step, for good (NaN: never)
    overshoot_m: float              #: farthest the tip went past the target along the step
    pressures_pa: np.ndarray        #: the last set-points
    tracking_lost_frames: int
    record: LoopRecord
    step_start_s: float

    def summary(self) -> dict:
        def mm(v):
            return None if v is None or not np.isfinite(v) else round(float(v) / MM, 4)
        return {
            "target_mm": [round(float(v) / MM, 4) for v in self.target_m],
            "reachable": self.reachable,
            "open_loop_error_mm": mm(self.open_loop_error_m),
            "open_loop_angle_deg": round(self.open_loop_angle_deg, 3),
            "open_loop_tip_mm": [round(float(v) / MM, 4) for v in self.open_loop_tip_m[:2]],
            "closed_loop_error_mm": mm(self.closed_loop_error_m),
            "settling_ms": None if not np.isfinite(self.settling_s)
            else round(self.settling_s / MS, 1),
            "overshoot_mm": mm(self.overshoot_m),
            "pressures_kpa": [round(float(p) / KPA, 3) for p in self.pressures_pa],
            "tracking_lost_frames": self.tracking_lost_frames,
            "track_ms_per_frame": round(float(np.median(self.record.track_ms[1:])), 3),
            "loop_compute_ms_per_frame": round(float(np.median(self.record.control_ms[1:])),
                                               3),
        }


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    na, nb = np.linalg.norm(a), np.linalg.norm(b)
    if na == 0 or nb == 0:
        return float("nan")
    return math.degrees(math.acos(float(np.clip(a @ b / (na * nb), -1, 1))))


def device_reachable(device_design: EndEffectorDesign, target_m, model: str = "paper") -> bool:
    """Whether the device's own model-based inverse kinematics (of its backbone ``model``)
    reaches the target unclamped."""
    from ..inverse import IKSolver
    from ..inverse.forward import KinematicsForward

    key = (id(device_design), model)
    solver = _DEVICE_SOLVERS.get(key)
    if solver is None or solver.design is not device_design:
        forward = None if model == "paper" else KinematicsForward(device_design, model=model)
        solver = IKSolver(device_design, forward, use_cache=False)
        _DEVICE_SOLVERS.clear()
        _DEVICE_SOLVERS[key] = solver
    res = solver.solve(np.asarray(target_m, float), "model", predict="none")
    return bool(not res.clamped and res.converged)


_DEVICE_SOLVERS: dict = {}


def servo_step(nominal: EndEffectorDesign, device: SimulatedDevice, target_m, *,
               settings: ServoSettings | None = None, rest_s: float = 0.1,
               duration_s: float = 1.5, hide=None, solver=None) -> StepResult:
    """From rest, step to ``target_m`` at ``rest_s`` and hold it to ``duration_s``.

    ``settings`` default: :func:`servo_settings` of the device's pneumatics.
    ``hide=(start_s, end_s)`` hides the tip mark from the camera meanwhile
    (times from the run's start). ``solver``: the inverse kinematics the
    controller inverts (default the paper model's).
    """
    target = np.asarray(target_m, float).reshape(2)
    ctl = ServoController(nominal, settings_for(device, settings), solver=solver)
    t0 = device.time_s
    if hide is not None:
        device.hide_marker(t0 + hide[0], t0 + hide[1])
    rec = run_loop(device, ctl, lambda t: target if t >= rest_s - 1e-9 else np.zeros(2),
                   duration_s)
    # open loop: the model's pressures on the same device, at the pneumatics' steady state
    ff = ctl.solver.solve(target, "model", predict="none")
    ol_tip, _ = device.pose(np.asarray(ff.pressures_pa, float))
    ol_err = float(np.linalg.norm(ol_tip[:2] - target))
    err = rec.error_m
    tail = rec.time_s >= rec.time_s[-1] - 0.25
    after = rec.time_s >= rest_s
    band = max(SETTLE_BAND * np.linalg.norm(target), 1e-5)
    outside = np.flatnonzero(after & (err > band))
    if outside.size == 0:
        settling = 0.0
    elif outside[-1] == len(err) - 1:
        settling = float("nan")
    else:
        settling = float(rec.time_s[outside[-1] + 1] - rest_s)
    u = target / max(np.linalg.norm(target), 1e-12)
    along = (rec.tip_m[after, :2] - target) @ u
    overshoot = float(max(0.0, along.max())) if along.size else 0.0
    reachable = device_reachable(device.design, target, device.model)
    return StepResult(target, reachable, ol_tip, ol_err,
                      _angle_deg(target, ol_tip[:2]), float(err[tail].mean()), settling,
                      overshoot, rec.setpoints_pa[-1], rec.lost_frames, rec, rest_s)


def seeded_targets(workspace, count: int = 12, seed: int = 0, low: float = 0.3,
                   high: float = 0.9) -> np.ndarray:
    """``count`` targets across the hexagon: one per ``360 / count`` deg sector of direction
    (jittered by a third of it), at a seeded share in [low, high] of the way to its boundary."""
    if not (isinstance(count, int) and count >= 1):
        raise InputError(f"count = {count!r} must be a whole number >= 1")
    rng = np.random.default_rng(seed)
    step = 2 * math.pi / count
    out = []
    for k in range(count):
        ang = k * step + rng.uniform(-step / 3, step / 3)
        share = rng.uniform(low, high) if k else high  # one at the farthest share
        out.append(share * workspace.boundary_point(ang))
    return np.array(out)


# ------------------------------------------------------------------ a path

def path_schedule(points_m: np.ndarray, speed_m_s: float, closed: bool
                  ) -> tuple[Callable[[float], np.ndarray], float]:
    """Target as a function of time along the polyline at ``speed_m_s``, and its duration."""
    pts = np.asarray(points_m, float)
    if closed:
        pts = np.vstack([pts, pts[:1]])
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    total = float(s[-1])
    check_range("speed", speed_m_s / MM, "mm/s", 0.0, 100.0, low_open=True)

    def at(t: float) -> np.ndarray:
        d = min(max(t * speed_m_s, 0.0), total)
        return np.array([np.interp(d, s, pts[:, 0]), np.interp(d, s, pts[:, 1])])

    return at, total / speed_m_s


@dataclass
class PathResult:
    """A path followed closed loop and open loop on the same device."""

    shape: str
    speed_m_s: float
    rms_error_m: float
    max_error_m: float
    open_loop_rms_error_m: float
    open_loop_max_error_m: float
    tracking_lost_frames: int
    closed: LoopRecord
    open: LoopRecord
    moving: np.ndarray  #: rows of the records while the target moves

    def summary(self) -> dict:
        return {
            "shape": self.shape,
            "speed_mm_per_s": round(self.speed_m_s / MM, 3),
            "rms_error_mm": round(self.rms_error_m / MM, 4),
            "max_error_mm": round(self.max_error_m / MM, 4),
            "open_loop_rms_error_mm": round(self.open_loop_rms_error_m / MM, 4),
            "open_loop_max_error_mm": round(self.open_loop_max_error_m / MM, 4),
            "tracking_lost_frames": self.tracking_lost_frames,
            "frames": int(self.moving.sum()),
        }


def servo_path(nominal: EndEffectorDesign, make: Callable[[], SimulatedDevice],
               points_m, shape: str, *, speed_m_s: float = 5 * MM, closed: bool,
               settings: ServoSettings | None = None, approach_s: float = 1.0,
               solver=None) -> PathResult:
    """Follow the path at ``speed_m_s``, closed loop and open loop, each on a fresh device
    (``settings`` default: :func:`servo_settings` of the device's pneumatics; ``solver``
    the inverse kinematics the controller inverts, default the paper model's).

    Each run first holds the path's start for ``approach_s`` (so both start
    from the tip at rest there), then moves; the errors are over the moving part.
    """
    along, duration = path_schedule(points_m, speed_m_s, closed)

    def schedule(t: float) -> np.ndarray:
        return along(t - approach_s)

    recs = []
    for loop_closed in (True, False):
        with make() as dev:
            ctl = ServoController(nominal, settings_for(dev, settings),
                                  closed_loop=loop_closed, solver=solver)
            recs.append(run_loop(dev, ctl, schedule, approach_s + duration))
    rec_c, rec_o = recs
    moving = rec_c.time_s >= approach_s
    ec, eo = rec_c.error_m[moving], rec_o.error_m[moving]
    return PathResult(shape, speed_m_s, float(np.sqrt(np.mean(ec**2))), float(ec.max()),
                      float(np.sqrt(np.mean(eo**2))), float(eo.max()),
                      int(np.sum(np.isnan(rec_c.measured_m[moving, 0]))), rec_c, rec_o, moving)
