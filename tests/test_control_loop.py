"""The fixed-rate control loop: deadline accounting on a fake clock, inputs, E-stop."""

from __future__ import annotations

import math

import numpy as np
import pytest

from softcath import PAPER_PROTOTYPE
from softcath.control import ControlLoop, StepRecord
from softcath.errors import InputError
from softcath.hardware import FirstOrderBackend
from support.inverse import fake_solver


class FakeClock:
    """Time that moves only when slept through or advanced by hand."""

    def __init__(self) -> None:
        self.t = 1000.0
        self.sleeps: list[float] = []

    def __call__(self) -> float:
        return self.t

    def sleep(self, dt: float) -> None:
        self.sleeps.append(dt)
        self.t += dt


@pytest.fixture(scope="module")
def solver():
    return fake_solver()


def make_loop(solver, rate_hz=100.0, cost_s=None, **kw):
    clock = FakeClock()
    backend = FirstOrderBackend(PAPER_PROTOTYPE, time_constant_s=0.05, clock=clock)
    records: list[StepRecord] = []

    def on_step(rec):
        records.append(rec)
        if cost_s is not None:
            clock.t += cost_s(rec.index)

    kw.setdefault("pose", "slack")  # deterministic on the fake clock
    loop = ControlLoop(PAPER_PROTOTYPE, backend, rate_hz=rate_hz, clock=clock,
                       sleep=clock.sleep, on_step=on_step, solver=solver, **kw)
    return loop, clock, backend, records


def test_no_misses_when_every_tick_fits(solver):
    # 100 Hz for 1 s, 1 ms of work per tick: 100 ticks, all on time, no jitter.
    loop, clock, _, records = make_loop(solver, cost_s=lambda i: 1e-3)
    stats = loop.run_for(1.0)
    assert stats.ticks == 100 and stats.steps == 100 and len(records) == 100
    assert stats.missed == 0 and stats.missed_fraction == 0.0
    assert stats.jitter_max_ms == pytest.approx(0.0, abs=1e-9)
    assert stats.compute_p50_ms == pytest.approx(1.0, rel=1e-6)
    # Ticks start on the 10 ms grid.
    starts = np.array([r.time_s for r in records])
    np.testing.assert_allclose(np.diff(starts), 0.01, rtol=1e-9)


def test_overrun_is_missed_and_whole_late_ticks_are_skipped(solver):
    # Tick 10 (due at 100 ms) takes 25 ms and ends at 125 ms: it misses its
    # deadline (110 ms); tick 11 (due 110 ms) is already a whole period late and
    # is skipped (missed too); tick 12 (due 120 ms) runs at 125 ms, 5 ms late.
    loop, clock, _, records = make_loop(solver, cost_s=lambda i: 25e-3 if i == 10 else 1e-3)
    stats = loop.run_for(1.0)
    assert stats.ticks == 100
    assert stats.steps == 99
    assert stats.missed == 2
    assert stats.missed_fraction == pytest.approx(0.02)
    assert stats.jitter_max_ms == pytest.approx(5.0, rel=1e-6)
    late = [r for r in records if r.lateness_s > 0]
    assert len(late) == 1 and late[0].index == 11  # the 12th tick run (index 11 of records)
    assert late[0].time_s - records[0].time_s == pytest.approx(0.125, rel=1e-9)


def test_slightly_late_tick_runs_at_once(solver):
    # 12 ms of work at 100 Hz: tick k+1 starts as soon as tick k ends, 2 ms
    # later each time, and every tick misses its deadline; once one would be a
    # whole period late it is skipped instead (tick 5 here).
    loop, clock, _, records = make_loop(solver, cost_s=lambda i: 12e-3)
    stats = loop.run_for(0.1)
    assert stats.missed == stats.ticks
    assert stats.missed_fraction == 1.0
    assert records[1].lateness_s == pytest.approx(2e-3)


def test_step_record_fields(solver):
    loop, clock, backend, _ = make_loop(solver)
    loop.set_stick(200, -100)
    for _ in range(50):  # 0.5 s of fake time: the lag (tau 50 ms) settles
        loop.step()
        clock.t += 0.01
    rec = loop.latest()
    assert rec.stick == (200, -100)
    assert rec.target_m.shape == (2,) and rec.reached_m.shape == (2,)
    assert rec.setpoints_pa.shape == (3,) and rec.measured_pa.shape == (3,)
    assert rec.tip_m.shape == (3,)
    assert rec.backbone_m.shape == (PAPER_PROTOTYPE.segments + 1, 3)
    assert rec.sector_name in ("R-G", "G-B", "B-R")
    assert not rec.estop and rec.link_ok
    # Set-points respect the limits: each 0 or within [137, 827] kPa (abstract).
    for p in rec.setpoints_pa:
        assert p == 0 or PAPER_PROTOTYPE.min_working_pressure <= p <= PAPER_PROTOTYPE.max_pressure
    # The first-order lag settles to its set-point: exp(-0.5 / 0.05) ~ 5e-5 of the step.
    np.testing.assert_allclose(rec.measured_pa, rec.setpoints_pa, atol=1e-4 * 827e3)
    # tip_m is forward kinematics at the measured pressures (to the pose
    # cache's 0.1 kPa resolution).
    np.testing.assert_allclose(rec.pose_pressures_pa, rec.measured_pa, atol=100.0)
    np.testing.assert_allclose(rec.tip_m, solver.forward.pose(rec.pose_pressures_pa)[0],
                               atol=1e-12)


def test_target_drives_loop_and_reports_clamp(solver):
    loop, clock, _, _ = make_loop(solver)
    loop.set_target(0.2, 0.0)  # 200 mm: far outside the ~25 mm workspace
    rec = loop.step()
    assert rec.stick is None
    assert rec.clamped and "clamped" in rec.flags
    # Fig. 25: moved along the line to the origin, direction kept.
    assert rec.reached_m[1] == pytest.approx(0.0, abs=1e-9)
    assert 0 < rec.reached_m[0] < 0.03


def test_estop_vents_and_refuses_until_reset(solver):
    loop, clock, backend, _ = make_loop(solver)
    loop.set_stick(300, 300)
    loop.step()
    assert np.any(backend.read().setpoints_pa > 0)
    loop.estop()
    rec = loop.step()
    assert rec.estop and "estop" in rec.flags
    np.testing.assert_array_equal(rec.setpoints_pa, np.zeros(3))
    np.testing.assert_array_equal(backend.read().setpoints_pa, np.zeros(3))
    loop.set_stick(500, 0)  # accepted as input, but nothing is sent while stopped
    loop.step()
    np.testing.assert_array_equal(backend.read().setpoints_pa, np.zeros(3))
    loop.reset()
    rec = loop.step()
    assert not rec.estop
    # After reset the target is back at the centre: the tip does not jump back.
    np.testing.assert_array_equal(rec.target_m, np.zeros(2))
    np.testing.assert_array_equal(rec.setpoints_pa, np.zeros(3))


@pytest.mark.parametrize("x, y", [(513, 0), (0, -513), (1.5, 0), (math.nan, 0), ("1", 0),
                                  (True, 0)])
def test_bad_stick(solver, x, y):
    loop, *_ = make_loop(solver)
    with pytest.raises(InputError, match="stick"):
        loop.set_stick(x, y)


@pytest.mark.parametrize("x, y", [(math.nan, 0.0), (0.0, math.inf), (None, 0.0)])
def test_bad_target(solver, x, y):
    loop, *_ = make_loop(solver)
    with pytest.raises(InputError, match="target"):
        loop.set_target(x, y)


@pytest.mark.parametrize("kw", [{"rate_hz": 0.0}, {"rate_hz": math.nan}, {"method": "magic"},
                                {"pose": "never"}, {"pose_rate_hz": 0.0},
                                {"realtime_priority": 0}, {"realtime_priority": 100},
                                {"realtime_priority": 5.0}])
def test_bad_settings(solver, kw):
    with pytest.raises(InputError):
        make_loop(solver, **kw)


def test_background_thread_runs_and_stops(solver):
    # Real clock: a short run in a thread; only that it runs and stops (no
    # timing is asserted: speed is a benchmark's business).
    backend = FirstOrderBackend(PAPER_PROTOTYPE)
    seen = []
    loop = ControlLoop(PAPER_PROTOTYPE, backend, rate_hz=200.0, solver=solver,
                       on_step=seen.append)
    loop.set_stick(100, 100)
    loop.start()
    try:
        while len(seen) < 5:
            import time

            time.sleep(0.01)
        assert loop.running
    finally:
        stats = loop.stop()
    assert not loop.running
    assert stats.steps >= 5 and loop.latest() is not None


class SlowPose:
    """The solver, with a forward-kinematics pose that takes ``cost_s`` of fake time."""

    def __init__(self, solver, clock, cost_s):
        self._solver, self._clock, self._cost = solver, clock, cost_s
        self.calls = 0
        outer = self

        class Forward:
            def pose(self, p):
                outer.calls += 1
                outer._clock.t += outer._cost
                return solver.forward.pose(p)

        self.forward = Forward()

    def solve(self, *a, **k):
        return self._solver.solve(*a, **k)

    def stick_scale_m(self):
        return self._solver.stick_scale_m()


def test_pose_is_computed_in_the_slack_and_never_delays_a_tick(solver):
    # 100 Hz, 1 ms of work, a pose costing 5 ms: it fits in the 9 ms of slack
    # (1.5 x 5 ms < 9 ms), so every tick is on time and every record carries the
    # pose of the tick before (the pressures it was computed at say so).
    clock = FakeClock()
    backend = FirstOrderBackend(PAPER_PROTOTYPE, clock=clock)
    records = []

    def on_step(rec):
        records.append(rec)
        clock.t += 1e-3

    slow = SlowPose(solver, clock, 5e-3)
    loop = ControlLoop(PAPER_PROTOTYPE, backend, rate_hz=100.0, clock=clock, sleep=clock.sleep,
                       on_step=on_step, solver=slow, pose="slack")
    loop.set_stick(300, -200)
    stats = loop.run_for(0.5)
    assert stats.missed == 0 and stats.ticks == 50
    for prev, rec in zip(records[1:-1], records[2:], strict=True):
        # (to the pose cache's 0.1 kPa: a settled reading reuses its pose)
        np.testing.assert_allclose(rec.pose_pressures_pa, prev.measured_pa, atol=100.0)
    # The pose is forward kinematics at those pressures.
    last = records[-1]
    np.testing.assert_allclose(last.tip_m, solver.forward.pose(last.pose_pressures_pa)[0])


def test_pose_too_slow_for_the_slack_waits_for_max_age(solver):
    # A 15 ms pose never fits a 10 ms period: it is computed only when the
    # displayed pose is older than max_pose_age_s (0.1 s here), and those ticks
    # miss their deadline, and no others.
    clock = FakeClock()
    backend = FirstOrderBackend(PAPER_PROTOTYPE, clock=clock)
    slow = SlowPose(solver, clock, 15e-3)
    loop = ControlLoop(PAPER_PROTOTYPE, backend, rate_hz=100.0, clock=clock, sleep=clock.sleep,
                       solver=slow, max_pose_age_s=0.1, pose="slack")
    loop.set_stick(300, -200)
    stats = loop.run_for(1.0)
    poses = slow.calls
    assert 5 <= poses <= 10  # about one per 0.1 s (+ the first, computed at once)
    assert 0 < stats.missed <= 2 * poses
    assert stats.missed_fraction < 0.25


def test_pose_process_keeps_the_pose_fresh(solver):
    # Real clock, pose process: after a short run the displayed pose belongs to
    # pressures the back-end measured after the start, and the child is gone.
    # (No timing is asserted.)
    import time

    backend = FirstOrderBackend(PAPER_PROTOTYPE)
    loop = ControlLoop(PAPER_PROTOTYPE, backend, rate_hz=200.0, solver=solver)
    assert loop.pose_mode == "process"
    loop.set_stick(250, 100)
    loop.start()
    try:
        deadline = time.monotonic() + 60.0  # the child's start-up (imports) takes a while
        while time.monotonic() < deadline:
            time.sleep(0.05)
            rec = loop.latest()
            # The first tick's pose is at zero pressure; later ones come from the child.
            if rec is not None and np.any(rec.pose_pressures_pa > 1e3):
                break
        proc = loop._pose_proc
    finally:
        loop.stop()
    rec = loop.latest()
    assert np.any(rec.pose_pressures_pa > 1e3)
    np.testing.assert_allclose(rec.tip_m, solver.forward.pose(rec.pose_pressures_pa)[0])
    assert proc is not None and not proc.alive


def test_prepare_then_run(solver):
    # prepare() starts the pose process ahead of the run; the run ends it.
    loop = ControlLoop(PAPER_PROTOTYPE, FirstOrderBackend(PAPER_PROTOTYPE), rate_hz=100.0,
                       solver=solver)
    assert loop.prepare()
    proc = loop._pose_proc
    assert proc.alive and proc.ready
    loop.set_stick(100, 0)
    loop.run_for(0.2)
    assert not proc.alive and loop._pose_proc is None
    slack = ControlLoop(PAPER_PROTOTYPE, FirstOrderBackend(PAPER_PROTOTYPE), solver=solver,
                        pose="slack")
    assert slack.prepare() is False


def test_realtime_priority_is_asked_for_and_given_back(solver):
    import os

    loop, clock, _, _ = make_loop(solver, realtime_priority=10)
    before = os.sched_getscheduler(0), os.sched_getparam(0).sched_priority
    stats = loop.run_for(0.05)
    assert stats.steps == 5
    # Granted (root, CAP_SYS_NICE) or refused with a reason; never left behind.
    assert stats.realtime == (loop.realtime_error is None)
    assert (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority) == before
