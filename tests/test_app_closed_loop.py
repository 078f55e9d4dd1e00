"""The closed loop on the teleoperation page: the loop's feedback hook, the hand-over.

The control loop lets a camera-rate closed loop choose its set-points
(``ControlLoop.set_feedback``); the controller takes over a running device
from the set-points it holds (``ServoController.start_from``).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from softcath import PAPER_PROTOTYPE
from softcath.errors import InputError
from support.loop import make_loop


def test_feedback_chooses_the_setpoints_and_the_record_keeps_the_measured_tip():
    loop = make_loop()
    seen = []

    def source(target, last_sent):
        seen.append((target.copy(), np.array(last_sent)))
        return np.array([100e3, 200e3, 0.0]), np.array([1e-3, -2e-3]), ("closed_loop",)

    loop.set_target(4e-3, 1e-3)
    rec = loop.step()
    assert np.all(np.isnan(rec.measured_tip_m))  # open loop: nothing measured
    ik_sent = rec.setpoints_pa
    loop.set_feedback(source)
    rec = loop.step()
    np.testing.assert_allclose(rec.setpoints_pa, [100e3, 200e3, 0.0])
    np.testing.assert_allclose(rec.measured_tip_m, [1e-3, -2e-3])
    assert "closed_loop" in rec.flags
    # the source saw the tick's target and what the previous tick sent
    np.testing.assert_allclose(seen[0][0], [4e-3, 1e-3])
    np.testing.assert_allclose(seen[0][1], ik_sent)
    loop.set_feedback(None)
    rec = loop.step()
    np.testing.assert_allclose(rec.setpoints_pa, ik_sent)


def test_an_estop_overrides_the_feedback_and_a_failing_source_is_ignored():
    loop = make_loop()
    loop.set_target(4e-3, 1e-3)
    loop.set_feedback(lambda t, s: (np.full(3, 500e3), np.zeros(2), ()))
    loop.estop()
    rec = loop.step()
    assert rec.estop and np.all(rec.setpoints_pa == 0)
    assert np.all(loop.backend.read().setpoints_pa == 0)
    loop.reset()
    loop.set_target(4e-3, 1e-3)

    def broken(target, last_sent):
        raise RuntimeError("camera gone")

    loop.set_feedback(broken)
    rec = loop.step()
    assert "feedback_error" in rec.flags
    ik = loop.solver.solve(np.array([4e-3, 1e-3]), "model", predict="tables")
    np.testing.assert_allclose(rec.setpoints_pa, ik.pressures_pa)


def test_the_controller_takes_over_held_setpoints_within_its_rate_limit():
    from softcath.control.servo import ServoController, ServoSettings
    from support.loop import shared_solver

    settings = ServoSettings()
    ctl = ServoController(PAPER_PROTOTYPE, settings, solver=shared_solver())
    held = np.array([300e3, 150e3, 0.0])
    ctl.start_from(held, [6e-3, 2e-3])
    first = ctl.update(0.0, None)
    np.testing.assert_allclose(first.pressures_pa, held)  # the first update holds
    dt = 1 / 30
    prev = held
    for k in range(1, 20):
        cmd = ctl.update(k * dt, np.array([0.0, 0.0]), (k - 1) * dt)
        # never more than the rate limit a frame (4000 kPa/s, ServoSettings)
        assert np.all(np.abs(cmd.pressures_pa - prev) <= settings.max_rate_kpa_per_s * 1e3 * dt
                      + 1e-6)
        prev = cmd.pressures_pa
    assert not math.isnan(prev[0])
    with pytest.raises(InputError):
        ctl.start_from([math.nan, 0, 0], [0, 0])


# ---------------------------------------------------------------- the camera's loop

class _Clock:
    """Simulated time for the loop, the pneumatics and the camera alike."""

    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def _servo(spec, clock=None):
    """A CameraServo beside a ControlLoop on the first-order pneumatics (tau 50 ms, the
    controller's assumed lag) and the shipped inverse kinematics of the prototype."""
    from softcath.app.closed_loop import CameraServo
    from softcath.control import ControlLoop
    from softcath.hardware import FirstOrderBackend
    from softcath.inverse import get_solver

    kw = {} if clock is None else {"clock": clock}
    backend = FirstOrderBackend(PAPER_PROTOTYPE, 0.05, **kw)
    loop = ControlLoop(PAPER_PROTOTYPE, backend, solver=get_solver(PAPER_PROTOTYPE),
                       pose="slack", **kw)
    servo = CameraServo(PAPER_PROTOTYPE, loop, spec)
    loop.set_feedback(servo.feedback)
    return servo


def test_a_click_on_the_camera_image_is_the_point_seen_there():
    from softcath.app.closed_loop import ClosedLoopSpec, EndoscopeView
    from softcath.vision.render import Scene
    from softcath.vision.track import TipTracker

    servo = _servo(ClosedLoopSpec(mismatch_pct=0.0))
    cam = servo.camera
    # the device without a mismatch is the model: its tip is where the model puts it
    view = EndoscopeView(PAPER_PROTOTYPE, servo.spec)
    for target in ([6e-3, -3e-3], [-9e-3, 4e-3], [1e-3, 12e-3], [0.0, 0.0]):
        ik = servo.controller.solver.solve(np.array(target), "model", predict="tables")
        tip, image = view.pose(ik.pressures_pa)
        uv_drawn = cam.project(tip)  # the renderer's projection of the mark's centre
        obs = TipTracker(cam, Scene(tube=False).marker_radius).update(image)
        assert obs is not None
        # the mark is drawn where the camera model projects it (the tracker's 0.5 px,
        # docs/closed-loop.md section 2)
        assert np.linalg.norm(obs.uv_px - uv_drawn) <= 0.5
        # a click there is the tip's front-view point: the pixel's ray at the model's tip
        # height (its pair tables' height, within a few micrometres of the pose's)
        xy = servo.pixel_to_target_m(*uv_drawn)
        assert np.linalg.norm(xy - tip[:2]) <= 0.02e-3
        # a click on the mark the tracker found: within the tracker's 0.15 mm
        assert np.linalg.norm(servo.pixel_to_target_m(*obs.uv_px) - tip[:2]) <= 0.15e-3
        # and the target drawn on the image goes back to the same target (its pixel is
        # rounded to 0.01 px, ~3 micrometres at the tip)
        back = servo.pixel_to_target_m(*servo.target_to_pixel(target))
        np.testing.assert_allclose(back, target, atol=5e-6)
    # the image centre is the axis (no distortion, principal point at the centre)
    w, h = cam.image_size
    np.testing.assert_allclose(servo.pixel_to_target_m((w - 1) / 2, (h - 1) / 2), [0, 0],
                               atol=1e-9)
    with pytest.raises(InputError, match="u_px"):
        servo.pixel_to_target_m(w + 1.0, 10.0)
    with pytest.raises(InputError, match="v_px"):
        servo.pixel_to_target_m(10.0, math.nan)


def test_closing_the_loop_hands_over_the_setpoints_and_removes_the_models_error():
    from softcath.app.closed_loop import ClosedLoopSpec, EndoscopeView

    clock = _Clock()
    servo = _servo(ClosedLoopSpec(mismatch_pct=15.0, seed=0, closed=False), clock)
    loop = servo.loop
    view = EndoscopeView(servo.mismatch.design, servo.spec)  # the device, not the model
    target = np.array([6e-3, -3e-3])
    loop.set_target(*target)
    dt, ticks = 1 / 30, 6  # camera frames at 30 fps, six loop ticks a frame (180 Hz)
    rate = servo.controller.settings.max_rate_kpa_per_s * 1e3  # Pa/s

    def run_frame(k: int) -> list:
        p = loop.latest().measured_pa
        tip, image = view.pose([*p, 1.0])
        servo.process_frame(k * dt, image, (k - 1) * dt)
        recs = []
        for _ in range(ticks):
            clock.t += dt / ticks
            recs.append(loop.step())
        return recs, tip

    loop.step()
    for k in range(1, 30):  # open loop: the model's pressures, the camera watching
        recs, tip = run_frame(k)
    open_error = np.linalg.norm(tip[:2] - target)
    assert all(np.all(np.isfinite(r.measured_tip_m)) for r in recs)  # measured, open loop
    np.testing.assert_allclose(recs[-1].measured_tip_m, tip[:2], atol=0.2e-3)
    held = recs[-1].setpoints_pa
    servo.set_closed(True)
    clock.t += dt / ticks
    rec = loop.step()
    np.testing.assert_array_equal(rec.setpoints_pa, held)  # the hand-over holds them
    assert "servo_closed_loop" in rec.flags
    prev = held
    for k in range(30, 90):
        recs, tip = run_frame(k)
        for r in recs:
            # never more than the controller's rate limit a frame
            assert np.all(np.abs(r.setpoints_pa - prev) <= rate * dt + 1.0)
            prev = r.setpoints_pa
            assert np.all(np.isfinite(r.measured_tip_m))
    closed_error = np.linalg.norm(tip[:2] - target)
    print(f"open loop {open_error * 1e3:.3f} mm, closed loop {closed_error * 1e3:.3f} mm")
    # docs/closed-loop.md: several mm open loop on a 15 % device, <= 0.3 mm closed
    assert open_error >= 1e-3
    assert closed_error <= 0.3e-3 and closed_error * 10 <= open_error


def test_after_a_vent_the_controller_starts_from_the_centre_not_the_old_target():
    from softcath.control.servo import ServoController
    from support.loop import shared_solver

    ctl = ServoController(PAPER_PROTOTYPE, solver=shared_solver())
    # taken over vented, with a target of before the vent still in hand
    ctl.start_from(np.zeros(3), [9e-3, 2e-3])
    np.testing.assert_array_equal(ctl.reference, [0.0, 0.0])
    # taken over at the model's own pressures of a point: the reference is that point
    ik = ctl.solver.solve(np.array([5e-3, -2e-3]), "model", predict="tables")
    ctl.start_from(ik.pressures_pa, [5e-3, -2e-3])
    np.testing.assert_allclose(ctl.reference, [5e-3, -2e-3], atol=2e-5)
