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
