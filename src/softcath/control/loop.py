"""The fixed-rate control loop: stick sample -> inverse kinematics -> set-points -> back-end.

This is the real-time chain of section 5.2 (the paper ran it on an ATmega2560
with a thumb-stick). Each tick of :class:`ControlLoop`:

1. takes the latest input: a stick sample (:meth:`ControlLoop.set_stick`, mapped
   by :class:`~softcath.control.stick.StickMapping`) or a target in metres
   (:meth:`ControlLoop.set_target`);
2. solves inverse kinematics for it (``"model"`` or ``"paper"``; the answer is
   reused while the input does not change);
3. sends the pressures to the back-end (which clamps them again) unless the
   loop is E-stopped, and tells the back-end the loop is alive (a back-end
   with a device watchdog feeds it only from these calls, so a stalled loop
   lets the device vent);
4. reads the measured pressures; :attr:`StepRecord.tip_m` and
   :attr:`StepRecord.backbone_m` are forward kinematics (``solve_pose``, the
   model itself) at *measured* pressures: where the end-effector is now, not
   where it is going (:attr:`StepRecord.predicted_tip_m` is where the
   set-points take it, from the pair tables of the inverse);
5. stores the :class:`StepRecord`, calls ``on_step(record)`` and accounts for
   the deadline.

A full forward-kinematics pose can cost more than a tick can spare (about
0.15 ms with the default ``combine="moment"``, about 1.1 ms for a pair with
``combine="paper"``, against a 2 ms tick at 500 Hz; docs/inverse.md), so a
scheduled tick never waits for it. With ``pose="process"`` (the default) a
child process (:class:`~softcath.control.pose_worker.PoseProcess`) computes the
pose at the latest measured pressures, at most ``pose_rate_hz`` times a
second; the loop posts pressures and picks up finished poses without waiting.
(A thread would share the interpreter lock with the loop; measured when a
pose cost 2-5 ms, that tripled the missed deadlines.) With ``pose="slack"`` the loop computes the
pose itself after a tick when the time left before the next one is enough,
or anyway once the pose is older than ``max_pose_age_s`` (deterministic, for
a fake clock); so does a run until its pose process is ready (or if it fails
to start; :meth:`ControlLoop.prepare` starts it ahead of a run). Each
record carries the latest pose and the measured pressures
it belongs to (:attr:`StepRecord.pose_pressures_pa`). A tick run by
:meth:`ControlLoop.step`, and the first tick of a run, compute it at once.

Ticks are scheduled at ``t0 + k / rate_hz`` on the injected ``clock``; a tick
misses its deadline when its work ends after the next tick is due. A tick
that is late by more than a whole period is skipped (the loop never runs
bursts to catch up) and counted as missed. :meth:`ControlLoop.stats` gives the
counts and the percentiles of the start jitter (how late each tick started)
and of the work per tick.
"""

from __future__ import annotations

import math
import os
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..design import EndEffectorDesign
from ..errors import BackendError, InputError, check_choice, is_finite_number
from ..hardware.backend import PressureBackend
from ..inverse.hexagon import SECTOR_NAMES
from ..inverse.solve import METHODS, IKSolver, get_solver
from ..units import MS
from .pose_worker import PoseProcess
from .stick import StickMapping, check_stick

__all__ = ["ControlLoop", "StepRecord", "LoopStats", "DEFAULT_RATE_HZ"]

#: The loop rate unless told otherwise, Hz.
DEFAULT_RATE_HZ = 200.0
#: Pressure resolution of the displayed pose's cache, Pa.
_POSE_QUANTUM_PA = 100.0
#: Timing samples kept for the percentiles (a ring; 4.4 min at 500 Hz).
_TIMING_SAMPLES = 1 << 17


@dataclass(frozen=True)
class StepRecord:
    """One tick of the loop. SI units; pressures in order R, G, B.

    Attributes:
        index: tick number since the loop was made (0, 1, ...).
        time_s: when the tick started, seconds on the loop's clock since the loop was made.
        stick: the stick sample (x, y) in stick units, or None when driven by set_target.
        target_m: (2,) the target asked for, m.
        reached_m: (2,) the target after clamping onto the workspace, m.
        clamped: the target was outside the workspace.
        sector: muscle pair used, 0: R-G, 1: G-B, 2: B-R.
        sector_name: ``"R-G"``, ``"G-B"`` or ``"B-R"``.
        setpoints_pa: (3,) the set-points sent (zeros while E-stopped), Pa.
        measured_pa: (3,) the pressures the back-end measured, Pa.
        tip_m: (3,) forward kinematics at the measured pressures, m.
        backbone_m: (n+1, 3) backbone points at the measured pressures, m.
        predicted_tip_m: (3,) forward kinematics at the set-points, m.
        estop: the loop (or the back-end) is E-stopped.
        link_ok: the back-end's link is up.
        flags: short words for anything unusual: ``clamped``, ``estop``,
            ``ik_not_converged``, ``link_lost``, ``backend_error`` and the
            back-end's own faults (a tick's lateness is in ``lateness_s``).
        compute_s: the tick's work, s.
        lateness_s: how late the tick started against its schedule, s (0 for
            a tick run by :meth:`ControlLoop.step` directly).
        pose_pressures_pa: (3,) the measured pressures tip_m and backbone_m
            were computed at (the latest pose; see the module docstring), Pa.
        reported_setpoints_pa: (3,) the set-points the back-end reports it holds
            (for a board or simavr, the firmware's own), Pa; NaN when the read
            failed; None for a record made without it.
        reported_estop: the back-end reports that it is E-stopped (vented); None
            when the read failed or the record was made without it.
        measured_tip_m: (2,) the front-view tip a camera measured, m, while a
            closed loop (:meth:`ControlLoop.set_feedback`) chose the set-points;
            NaN when not measured (open loop, tracking lost); None for a record
            made without it. The recorder stores it (:mod:`softcath.store.schema`,
            version 2).
    """

    index: int
    time_s: float
    stick: tuple[int, int] | None
    target_m: np.ndarray
    reached_m: np.ndarray
    clamped: bool
    sector: int
    sector_name: str
    setpoints_pa: np.ndarray
    measured_pa: np.ndarray
    tip_m: np.ndarray
    backbone_m: np.ndarray
    predicted_tip_m: np.ndarray
    estop: bool
    link_ok: bool
    flags: tuple[str, ...]
    compute_s: float
    lateness_s: float
    pose_pressures_pa: np.ndarray
    reported_setpoints_pa: np.ndarray | None = None
    reported_estop: bool | None = None
    measured_tip_m: np.ndarray | None = None


#: The measured tip of a step no camera measured.
_NOT_MEASURED = np.full(2, np.nan)
_NOT_MEASURED.flags.writeable = False


@dataclass(frozen=True)
class LoopStats:
    """Timing of the scheduled ticks (those run by start()/run_for()).

    Attributes:
        rate_hz: the loop rate, Hz.
        ticks: ticks due so far (steps run plus ticks skipped).
        steps: ticks that ran.
        missed: ticks that finished after their deadline, plus skipped ticks.
        missed_fraction: missed / ticks (0 when no tick was due).
        jitter_p50_ms, jitter_p99_ms, jitter_max_ms: start lateness percentiles, ms.
        compute_p50_ms, compute_p99_ms, compute_max_ms: work per tick, ms.
        realtime: the last run had SCHED_FIFO (``realtime_priority``).
    """

    rate_hz: float
    ticks: int
    steps: int
    missed: int
    missed_fraction: float
    jitter_p50_ms: float
    jitter_p99_ms: float
    jitter_max_ms: float
    compute_p50_ms: float
    compute_p99_ms: float
    compute_max_ms: float
    realtime: bool = False


class ControlLoop:
    """Stick or target in, pressure set-points out, at a fixed rate.

    Args:
        design: the end-effector.
        backend: where set-points go (``softcath.hardware.FirstOrderBackend`` to
            simulate; a board or simavr for real).
        rate_hz: ticks per second (default 200 Hz).
        method: inverse kinematics, ``"model"`` or ``"paper"``.
        clock: seconds, monotonic (tests pass a fake one).
        sleep: sleeps for a number of seconds on ``clock``'s time base.
        on_step: called with each :class:`StepRecord`, in the loop's thread.
        solver: the inverse kinematics to use (default: the design's, built once).
        model: the backbone model the default solver inverts (``"paper"`` or ``"rod"``).
        dead_zone: thumb-stick dead zone radius, stick units.
        pose: ``"process"`` or ``"slack"``: where the displayed pose is computed
            (module docstring). ``"process"`` needs a picklable forward model.
        pose_rate_hz: the most poses a second the pose process computes (a
            display needs no more than its frame rate).
        max_pose_age_s: with ``pose="slack"``, compute the pose even without
            slack once it is this old, s.
        realtime_priority: if given (1-99), the thread running the schedule asks
            Linux for ``SCHED_FIFO`` at this priority while it runs, so that other
            processes cannot delay its ticks (needs root or CAP_SYS_NICE; if
            refused, the loop runs normally and :attr:`realtime_error` says why).
            A tick only runs for a fraction of its period, so it leaves the
            processor to others between ticks.
    """

    def __init__(self, design: EndEffectorDesign, backend: PressureBackend, *,
                 rate_hz: float = DEFAULT_RATE_HZ, method: str = "model",
                 clock: Callable[[], float] = time.perf_counter,
                 sleep: Callable[[float], None] = time.sleep,
                 on_step: Callable[[StepRecord], None] | None = None,
                 solver: IKSolver | None = None, dead_zone: float = 8.0,
                 pose: str = "process", pose_rate_hz: float = 30.0,
                 max_pose_age_s: float = 0.25, realtime_priority: int | None = None,
                 model: str = "paper") -> None:
        if not (is_finite_number(rate_hz) and 0 < rate_hz <= 10_000):
            raise InputError(f"rate = {rate_hz!r} Hz is out of range; allowed (0, 10000] Hz")
        check_choice("method", method, METHODS)
        check_choice("pose", pose, ("process", "slack"))
        if not (is_finite_number(pose_rate_hz) and pose_rate_hz > 0):
            raise InputError(f"pose rate = {pose_rate_hz!r} Hz must be > 0 Hz")
        if realtime_priority is not None and (
                isinstance(realtime_priority, bool) or not isinstance(realtime_priority, int)
                or not 1 <= realtime_priority <= 99):
            raise InputError(f"realtime priority = {realtime_priority!r} is out of range; "
                             "allowed whole numbers [1, 99]")
        self.realtime_priority = realtime_priority
        self.realtime_error: str | None = None
        self._realtime = False
        self.pose_mode = pose
        self.pose_rate_hz = float(pose_rate_hz)
        self.design = design
        self.backend = backend
        self.rate_hz = float(rate_hz)
        self.period_s = 1.0 / self.rate_hz
        self.method = method
        self.clock = clock
        self.sleep = sleep
        self.on_step = on_step
        self.solver = solver if solver is not None else get_solver(design, model)
        self.stick_mapping = StickMapping(self.solver.stick_scale_m(), dead_zone)
        self._input_lock = threading.Lock()
        self._latest_lock = threading.Lock()
        self._stick: tuple[int, int] | None = None
        self._target = np.zeros(2)
        self._estop = False
        self._feedback: Callable | None = None
        self._sent = np.zeros(3)  # the set-points the last tick sent (zeros while E-stopped)
        self._t_origin = clock()
        self._index = 0
        self._latest: StepRecord | None = None
        # IK is reused while the target does not change; FK while the measured
        # pressures do not (a settled plant reads the same values every tick).
        self._ik_key: tuple[float, float] | None = None
        self._ik = None
        self._fk_key: bytes | None = None
        self._fk: tuple[np.ndarray, np.ndarray] | None = None
        self._fk_p = np.zeros(3)
        self._fk_time = -math.inf
        self._fk_cost = 0.0  # the slowest pose computation seen, s
        self._pose_wanted: np.ndarray | None = None
        self.max_pose_age_s = float(max_pose_age_s)
        self._pose_lock = threading.Lock()
        self._pose_proc: PoseProcess | None = None
        self._pose_posted: bytes | None = None
        # Timing of scheduled ticks.
        self._jitter = np.zeros(_TIMING_SAMPLES)
        self._compute = np.zeros(_TIMING_SAMPLES)
        self._n_timed = 0
        self._ticks = 0
        self._missed = 0
        self._thread: threading.Thread | None = None
        self._stop_event = threading.Event()
        self.error: BaseException | None = None

    # ------------------------------------------------------------------ inputs

    def set_stick(self, x: int, y: int) -> None:
        """Drive by thumb-stick: x, y in stick units, whole numbers in [-512, 512]."""
        sx, sy = check_stick(x, y)
        target = self.stick_mapping.target_m(sx, sy)
        with self._input_lock:
            self._stick = (sx, sy)
            self._target = target

    def set_target(self, x_m: float, y_m: float) -> None:
        """Drive to a front-view point (m); outside the workspace it is moved onto it."""
        for name, value in (("target x", x_m), ("target y", y_m)):
            if not is_finite_number(value):
                raise InputError(f"{name} must be a finite number of mm, got {value!r}")
        with self._input_lock:
            self._stick = None
            self._target = np.array([float(x_m), float(y_m)])

    def set_feedback(self, source: Callable | None) -> None:
        """Let ``source`` choose the set-points instead of the inverse kinematics (None: stop).

        ``source(target_m, last_sent_pa)`` is called in every tick with the
        tick's target and the set-points the previous tick sent (zeros while
        E-stopped), and returns None (the inverse kinematics' set-points
        stand) or ``(pressures_pa, measured_tip_m, flags)``: the set-points to
        send (the back-end clamps them as any others; None: the inverse
        kinematics' stand, as when a camera watches an open loop), the front-view tip a
        camera measured, (2,) m (NaN: not measured), for the record, and words
        for the record's flags. It must answer at once: a camera-rate closed
        loop computes in its own thread and hands its latest answer over here.
        An E-stop overrides it as it overrides the inverse kinematics; a source
        that raises is ignored for that tick (flag ``feedback_error``).
        """
        with self._input_lock:
            self._feedback = source

    def estop(self) -> None:
        """Vent every muscle now (``backend.estop()``); no set-points are sent until reset()."""
        with self._input_lock:
            self._estop = True
        self.backend.estop()

    def reset(self) -> None:
        """Clear the E-stop. The target returns to the centre, so the tip does not jump back."""
        self.backend.reset()
        with self._input_lock:
            self._estop = False
            self._stick = None
            self._target = np.zeros(2)

    # ------------------------------------------------------------------ one tick

    def _solve(self, target: np.ndarray):
        key = (float(target[0]), float(target[1]))
        if key != self._ik_key:
            self._ik = self.solver.solve(target, self.method, predict="tables")
            self._ik_key = key
        return self._ik

    def _pose(self, measured: np.ndarray) -> None:
        """Forward kinematics at ``measured`` (skipped while it does not change)."""
        p = np.clip(measured, 0.0, self.design.max_pressure)
        # A settling lag changes the reading a little on every tick forever;
        # 0.1 kPa moves the tip by well under 0.01 mm, so a pose is reused
        # until the pressures move by more than that.
        key = np.round(p / _POSE_QUANTUM_PA).tobytes()
        if key != self._fk_key:
            t0 = self.clock()
            pose = self.solver.forward.pose(p)
            cost = self.clock() - t0
            with self._pose_lock:
                self._fk = pose
                self._fk_cost = max(cost, 0.9 * self._fk_cost)
                self._fk_key = key
                self._fk_p = p
        self._fk_time = self.clock()

    def _pose_exchange(self, measured: np.ndarray) -> None:
        """Pick up a finished pose from the pose process and post the latest pressures."""
        proc = self._pose_proc
        if proc is None:
            return
        done = proc.poll()
        if done is not None:
            p, tip, backbone = done
            with self._pose_lock:
                self._fk = (tip, backbone)
                self._fk_p = p
                self._fk_key = np.round(p / _POSE_QUANTUM_PA).tobytes()
            self._fk_time = self.clock()
        p = np.clip(measured, 0.0, self.design.max_pressure)
        key = np.round(p / _POSE_QUANTUM_PA).tobytes()
        if key != self._fk_key and key != self._pose_posted:
            proc.post(p)
            self._pose_posted = key

    def _tick(self, lateness_s: float, scheduled: bool = False) -> StepRecord:
        t_start = self.clock()
        with self._input_lock:
            stick, target, estopped = self._stick, self._target.copy(), self._estop
            feedback = self._feedback
        flags: list[str] = []
        ik = self._solve(target)
        wanted, measured_tip = ik.pressures_pa, _NOT_MEASURED
        if feedback is not None:
            try:
                answer = feedback(target, self._sent)
            except Exception:  # noqa: BLE001 - the loop carries on open loop for this tick
                answer = None
                flags.append("feedback_error")
            if answer is not None:
                chosen, measured_tip, more = answer
                wanted = wanted if chosen is None else chosen
                flags.extend(more)
        link_ok = True
        setpoints = np.zeros(3)
        try:
            if not estopped:
                setpoints = np.asarray(self.backend.set_pressures(wanted), float)
            # Only the loop's ticks feed the device's watchdog: when they stop, it vents.
            self.backend.heartbeat()
        except BackendError:
            flags.append("backend_error")
            link_ok = False
        self._sent = setpoints
        reported_sp, reported_estop = np.full(3, np.nan), None
        try:
            state = self.backend.read()
            measured = np.asarray(state.measured_pa, float)
            reported_sp, reported_estop = np.asarray(state.setpoints_pa, float), bool(state.estop)
            link_ok = link_ok and state.link_ok
            estopped = estopped or state.estop
            flags.extend(state.faults)
        except BackendError:
            if "backend_error" not in flags:
                flags.append("backend_error")
            link_ok = False
            measured = np.full(3, np.nan)
        n = self.design.segments + 1
        if np.all(np.isfinite(measured)):
            if scheduled and self._fk is not None:
                proc = self._pose_proc
                if proc is not None and proc.wait_ready(0.0):
                    self._pose_exchange(measured)
                else:
                    self._pose_wanted = measured  # computed in the slack after this tick
            else:
                self._pose(measured)
        with self._pose_lock:
            fk, pose_p = self._fk, self._fk_p
        if fk is not None:
            tip, backbone = fk
        else:
            tip, backbone, pose_p = np.full(3, np.nan), np.full((n, 3), np.nan), np.zeros(3)
        if ik.clamped:
            flags.append("clamped")
        if not ik.converged:
            flags.append("ik_not_converged")
        if estopped:
            flags.append("estop")
        if not link_ok:
            flags.append("link_lost")
        index = self._index
        self._index += 1
        compute = self.clock() - t_start
        record = StepRecord(
            index=index, time_s=t_start - self._t_origin, stick=stick, target_m=target,
            reached_m=np.asarray(ik.reached_m), clamped=bool(ik.clamped),
            sector=int(ik.sector), sector_name=SECTOR_NAMES[int(ik.sector)],
            setpoints_pa=setpoints, measured_pa=measured, tip_m=tip, backbone_m=backbone,
            predicted_tip_m=np.asarray(ik.predicted_tip_m), estop=estopped, link_ok=link_ok,
            flags=tuple(flags), compute_s=compute, lateness_s=lateness_s,
            pose_pressures_pa=pose_p, reported_setpoints_pa=reported_sp,
            reported_estop=reported_estop,
            measured_tip_m=np.asarray(measured_tip, float).reshape(2))
        with self._latest_lock:
            self._latest = record
        if self.on_step is not None:
            self.on_step(record)
        return record

    def step(self) -> StepRecord:
        """Run one tick now, outside the schedule (no deadline is accounted)."""
        return self._tick(0.0)

    def latest(self) -> StepRecord | None:
        """The most recent tick's record (None before the first); safe from any thread."""
        with self._latest_lock:
            return self._latest

    # ------------------------------------------------------------------ schedule

    def _record_timing(self, lateness: float, compute: float) -> None:
        i = self._n_timed % _TIMING_SAMPLES
        self._jitter[i] = lateness
        self._compute[i] = compute
        self._n_timed += 1

    def _run(self, duration_s: float | None) -> None:
        if self.pose_mode == "process" and self._pose_proc is None:
            # Not waited for: until the child is ready the pose is computed in the slack.
            self._pose_proc = PoseProcess(self.solver.forward, self.pose_rate_hz)
        self._pose_posted = None
        restore = self._enter_realtime()
        try:
            self._run_ticks(duration_s)
        finally:
            if restore is not None:
                try:
                    os.sched_setscheduler(0, *restore)
                except OSError:
                    pass
            proc, self._pose_proc = self._pose_proc, None
            if proc is not None:
                proc.close()

    def _run_ticks(self, duration_s: float | None) -> None:
        period = self.period_s
        t0 = self.clock()
        end = None if duration_s is None else t0 + duration_s
        k = 0
        while not self._stop_event.is_set():
            due = t0 + k * period
            if end is not None and due >= end - 1e-12:
                break
            now = self.clock()
            if now < due:
                self.sleep(due - now)
                now = self.clock()
            lateness = max(0.0, now - due)
            self._tick(lateness, scheduled=True)
            finished = self.clock()
            compute = finished - now
            self._record_timing(lateness, compute)
            wanted = self._pose_wanted
            if wanted is not None:
                slack = due + period - finished
                if slack > 1.5 * self._fk_cost or finished - self._fk_time > self.max_pose_age_s:
                    self._pose_wanted = None
                    self._pose(wanted)
                    finished = self.clock()
            self._ticks += 1
            if finished > due + period:
                self._missed += 1
                # A tick already a whole period late is skipped (and missed); the
                # next one runs now if it is less late than that.
                next_k = max(k + 1, math.floor((finished - t0) / period + 1e-9))
                if end is not None:
                    next_k = min(next_k, max(k + 1, math.ceil((end - t0) / period - 1e-9)))
                skipped = next_k - k - 1
                self._ticks += skipped
                self._missed += skipped
                k = next_k
            else:
                k += 1

    def _enter_realtime(self):
        """SCHED_FIFO for the calling thread if asked; returns how to restore it, or None."""
        self._realtime = False
        if self.realtime_priority is None:
            return None
        try:
            old = (os.sched_getscheduler(0), os.sched_getparam(0))
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(self.realtime_priority))
        except (AttributeError, OSError) as exc:
            self.realtime_error = f"SCHED_FIFO refused: {exc}"
            return None
        self._realtime = True
        self.realtime_error = None
        return old

    def prepare(self, timeout_s: float = 60.0) -> bool:
        """Start the pose process now and wait until it is ready (``pose="process"`` only).

        Optional: a run starts it anyway and computes poses in the slack until
        it is ready; preparing keeps its start-up (imports, tables) out of the
        run's timing. The process ends with the run that uses it. Returns True
        when ready.
        """
        if self.pose_mode != "process":
            return False
        if self._pose_proc is None:
            self._pose_proc = PoseProcess(self.solver.forward, self.pose_rate_hz)
        return self._pose_proc.wait_ready(timeout_s)

    def run_for(self, seconds: float) -> LoopStats:
        """Run scheduled ticks in this thread for ``seconds`` of the loop's clock."""
        if not (is_finite_number(seconds) and seconds >= 0):
            raise InputError(f"duration = {seconds!r} s must be a finite number >= 0 s")
        if self._thread is not None:
            raise InputError("the loop is already running in its thread; stop() it first")
        self._stop_event.clear()
        self._run(float(seconds))
        return self.stats()

    def start(self) -> None:
        """Run the loop in a background thread until :meth:`stop`."""
        if self._thread is not None:
            return
        self._stop_event.clear()
        self.error = None

        def target() -> None:
            try:
                self._run(None)
            except BaseException as exc:  # kept for stop() to re-raise
                self.error = exc
                try:
                    self.backend.estop()
                except Exception:
                    pass

        self._thread = threading.Thread(target=target, name="softcath-control", daemon=True)
        self._thread.start()

    def stop(self) -> LoopStats:
        """Stop the background thread (the last set-points stay); re-raise its error, if any."""
        thread = self._thread
        if thread is not None:
            self._stop_event.set()
            thread.join()
            self._thread = None
        if self.error is not None:
            err, self.error = self.error, None
            raise err
        return self.stats()

    @property
    def running(self) -> bool:
        """True while the background thread runs."""
        return self._thread is not None and self._thread.is_alive()

    def stats(self) -> LoopStats:
        """Counts and timing percentiles of the scheduled ticks so far."""
        n = min(self._n_timed, _TIMING_SAMPLES)
        jit = self._jitter[:n] / MS
        comp = self._compute[:n] / MS

        def pct(a, q):
            return float(np.percentile(a, q)) if a.size else 0.0

        ticks = self._ticks
        return LoopStats(
            rate_hz=self.rate_hz, ticks=ticks, steps=self._n_timed, missed=self._missed,
            missed_fraction=self._missed / ticks if ticks else 0.0,
            jitter_p50_ms=pct(jit, 50), jitter_p99_ms=pct(jit, 99),
            jitter_max_ms=float(jit.max()) if n else 0.0,
            compute_p50_ms=pct(comp, 50), compute_p99_ms=pct(comp, 99),
            compute_max_ms=float(comp.max()) if n else 0.0, realtime=self._realtime)
