"""The closed-loop controller on a static stand-in device: bounds, anti-windup, rate limit,
lost tracking (softcath.control.servo)."""

from __future__ import annotations

import numpy as np
import pytest

from softcath import PAPER_SCHEME
from softcath.control.servo import ServoController, ServoSettings
from softcath.errors import InputError

FPS = 60.0
DT = 1.0 / FPS


def _device(ctl: ServoController, gain, offset_m=(0.0, 0.0), lag_s=0.05):
    """A device whose front-view tip is a linear distortion of the model's, y = A x + c, at
    pressures that follow the set-points with a first-order lag (the simulator's "lag"
    pneumatics, tau = 50 ms, docs/hardware.md)."""
    A = np.asarray(gain, float)
    c = np.asarray(offset_m, float)
    state = {"p": np.zeros(3)}

    def tip(p_set):
        a = np.exp(-DT / lag_s) if lag_s > 0 else 0.0
        state["p"] = p_set + (state["p"] - p_set) * a
        p = state["p"]
        if np.all(p < 1.0):
            return np.zeros(2)
        return A @ ctl.model_xy(np.where(p < 1.0, 0.0, p)) + c

    return tip


def _settle_error(tip, cmds, target, frames=60):
    """The tip's distance from the target once the last set-points have been held a while."""
    for _ in range(frames):
        y = tip(cmds[-1].pressures_pa)
    return float(np.linalg.norm(y - target))


def _run(ctl, tip, frames, t0=0.0, measure=True):
    out = []
    y = None
    for k in range(frames):
        cmd = ctl.update(t0 + k * DT, y if measure else None)
        # the tip of these pressures is measured on the next frame (a frame of latency)
        y = tip(cmd.pressures_pa)
        out.append(cmd)
    return out


@pytest.fixture(scope="module")
def solver():
    from softcath.inverse import get_solver

    return get_solver(PAPER_SCHEME)


def test_converges_on_a_distorted_device_and_open_loop_does_not(solver):
    # 30 % more deflection and a 6 deg turn than the model: open loop misses by mm
    th = np.radians(6.0)
    A = 1.3 * np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    target = np.array([6e-3, -4e-3])
    for closed in (True, False):
        ctl = ServoController(PAPER_SCHEME, solver=solver, closed_loop=closed)
        ctl.set_target(target)
        dev = _device(ctl, A)
        cmds = _run(ctl, dev, 120)
        err = _settle_error(dev, cmds, target)
        if closed:
            assert err < 1e-5, err
            assert cmds[-1].mode == "closed_loop"
        else:
            assert err > 1e-3, err  # |1.3 R - I| |t| is about 2.6 mm
            assert cmds[-1].mode == "open_loop"


@pytest.mark.parametrize("lag_s", [0.025, 0.1])
def test_converges_when_the_pneumatics_are_faster_or_slower_than_assumed(solver, lag_s):
    # the predictor assumes 50 ms; half or twice that must still converge (a device with
    # no lag at all makes the predictor count motion twice: docs/closed-loop.md)
    ctl = ServoController(PAPER_SCHEME, solver=solver)
    target = np.array([-5e-3, 6e-3])
    ctl.set_target(target)
    dev = _device(ctl, 1.25 * np.eye(2), lag_s=lag_s)
    cmds = _run(ctl, dev, 150)
    assert _settle_error(dev, cmds, target) < 1e-5


def test_pressures_stay_within_bounds_and_unreachable_target_does_not_wind_up(solver):
    # the integral's anti-windup, without the onset correction: this stand-in falls short by
    # a gain, which the onset's one pressure shift reads as a shift at its limit (the
    # estimate's own standstill at the boundary is tested below)
    plain = ServoSettings(correction="none")
    ctl = ServoController(PAPER_SCHEME, plain, solver=solver)
    weak = _device(ctl, 0.6 * np.eye(2))  # the device reaches only 60 % of the model's reach
    far = np.array([0.0, -25e-3])          # beyond even the model's workspace
    ctl.set_target(far)
    cmds = _run(ctl, weak, 300)
    p = np.array([c.pressures_pa for c in cmds])
    assert p.max() <= PAPER_SCHEME.max_pressure + 1e-9
    assert p.min() >= 0.0
    assert cmds[-1].clamped
    # converged to the clamped point: the pressures no longer move, a muscle at 827 kPa
    assert np.abs(p[-1] - p[-30]).max() < 1.0
    assert np.isclose(p[-1].max(), PAPER_SCHEME.max_pressure)
    # the integral did not wind up: it carries the target onto the workspace's boundary
    # and no farther (target + integral is its own clamped point, on the boundary)
    held = far + ctl.integral
    res = solver.solve(held, "model", predict="none")
    assert np.linalg.norm(res.reached_m - held) < 1e-6
    assert np.linalg.norm(held) < np.linalg.norm(far)
    integral_at_300 = ctl.integral.copy()
    _run(ctl, weak, 300, t0=300 * DT)
    assert np.allclose(ctl.integral, integral_at_300, atol=1e-6)
    # and a reachable target afterwards is reached as fast as from a fresh controller
    near = np.array([3e-3, -2e-3])
    ctl.set_target(near)
    after = _run(ctl, weak, 90, t0=600 * DT)
    fresh = ServoController(PAPER_SCHEME, plain, solver=solver)
    fresh.set_target(near)
    ref = _run(fresh, _device(fresh, 0.6 * np.eye(2)), 90)

    def frames_to(cmds):
        errs = [np.linalg.norm(c.error_m) if c.error_m is not None else 1.0 for c in cmds]
        return next(k for k, e in enumerate(errs) if e < 0.1e-3)

    # the reference travels from the far target to the near one at max_speed_m_s first;
    # a wound-up integral would add its own unwinding on top of that
    ramp = np.linalg.norm(far - near) / ctl.settings.max_speed_m_s * FPS
    assert frames_to(after) <= ramp + frames_to(ref) + 15


def test_rate_limit_bounds_every_step(solver):
    settings = ServoSettings(max_rate_kpa_per_s=2000.0)
    ctl = ServoController(PAPER_SCHEME, settings, solver=solver)
    ctl.set_target([8e-3, -6e-3])
    cmds = _run(ctl, _device(ctl, np.eye(2)), 90)
    p = np.array([np.zeros(3)] + [c.pressures_pa for c in cmds])
    steps = np.abs(np.diff(p, axis=0)).max(axis=1)
    assert steps.max() <= 2000e3 * DT + 1e-6  # 33.3 kPa a frame at 60 fps
    assert any(c.rate_limited for c in cmds[:10])
    assert not cmds[-1].rate_limited


def test_lost_tracking_holds_then_follows_open_loop_then_recovers(solver):
    settings = ServoSettings(lost_frames=3)
    ctl = ServoController(PAPER_SCHEME, settings, solver=solver)
    dev = _device(ctl, 1.2 * np.eye(2))
    target = np.array([5e-3, 5e-3])
    ctl.set_target(target)
    cmds = _run(ctl, dev, 90)
    safe = cmds[-1].pressures_pa
    lost = _run(ctl, dev, 10, t0=90 * DT, measure=False)
    # a few frames without a measurement change nothing; after more, the controller holds
    assert [c.mode for c in lost[:3]] == ["closed_loop"] * 3
    assert all(c.mode == "hold" and "tracking_lost" in c.flags for c in lost[3:])
    for c in lost:
        assert np.allclose(c.pressures_pa, safe, atol=1.0)
    # the target moves while the tip is not seen: open loop on the feed-forward alone (the
    # model's pressures less the onset shift learned while the tip was seen)
    new = np.array([-4e-3, 6e-3])
    ctl.set_target(new)
    shift = ctl.onset_shift_pa
    fall = _run(ctl, dev, 40, t0=100 * DT, measure=False)
    assert fall[-1].mode == "open_loop_fallback"
    assert ctl.onset_shift_pa == shift  # nothing seen, nothing learned
    ff = solver.solve(new, "model", predict="none").pressures_pa
    assert np.allclose(fall[-1].pressures_pa, np.where(ff > 0, ff - shift, 0.0), atol=1.0)
    # seen again: closed loop, and the error goes away
    back = _run(ctl, dev, 120, t0=140 * DT)
    assert back[-1].mode == "closed_loop"
    assert _settle_error(dev, back, new) < 1e-5


def test_rest_vents_and_bad_settings_are_refused(solver):
    ctl = ServoController(PAPER_SCHEME, solver=solver)
    ctl.set_target([0.0, 0.0])
    cmds = _run(ctl, lambda p: np.array([1e-4, -1e-4]), 20)  # noise around the axis
    assert np.all(cmds[-1].pressures_pa == 0.0)
    with pytest.raises(InputError):
        ServoSettings(ki_per_s=-1.0)
    with pytest.raises(InputError):
        ServoSettings(correction="kalman")
    with pytest.raises(InputError):
        ctl.set_target([np.nan, 0.0])


def test_jacobian_matches_finite_differences_of_the_model(solver):
    ctl = ServoController(PAPER_SCHEME, solver=solver)
    p = np.array([500e3, 0.0, 300e3])
    J = ctl.jacobian_mm_per_kpa(p)
    for col, k in enumerate((0, 2)):
        dp = np.zeros(3)
        dp[k] = 1e3
        fd = (ctl.model_xy(p + dp) - ctl.model_xy(p - dp)) / 2.0 * 1e3  # mm per kPa
        assert np.allclose(J[:, col], fd, rtol=1e-2, atol=1e-4)
    assert ctl.jacobian_mm_per_kpa([500e3, 0, 0]) is None


def _shifted_device(ctl: ServoController, shift_pa: float, lag_s: float = 0.05):
    """A device whose muscles at p bend the backbone as the model's do at p + shift (the
    onset correction's own one-parameter picture: a device whose MPAM curve begins earlier,
    shift > 0, or later), behind a first-order lag of 50 ms."""
    low = ctl.solver.surface.low_pa
    state = {"p": np.zeros(3)}

    def tip(p_set):
        state["p"] = p_set + (state["p"] - p_set) * np.exp(-DT / lag_s)
        p = state["p"]
        q = np.where(p > 1.0, np.minimum(p + shift_pa, PAPER_SCHEME.max_pressure), 0.0)
        return ctl.model_xy(np.where(q >= low, q, 0.0))

    return tip


@pytest.mark.parametrize("shift_kpa", [60.0, -60.0])
def test_the_onset_shift_is_found_and_the_loop_converges(solver, shift_kpa):
    target = np.array([6e-3, -4e-3])
    ctl = ServoController(PAPER_SCHEME, solver=solver)
    ctl.set_target(target)
    dev = _shifted_device(ctl, shift_kpa * 1e3)
    cmds = _run(ctl, dev, 150)
    # the device is exactly the corrected model, without noise: its shift is found
    assert abs(ctl.onset_shift_pa - shift_kpa * 1e3) < 1e3
    assert cmds[-1].onset_shift_pa == ctl.onset_shift_pa
    assert _settle_error(dev, cmds, target) < 1e-5
    # and the set-points are the model's pressures less it
    ff = solver.solve(cmds[-1].aim_m, "model", predict="none").pressures_pa
    assert np.allclose(cmds[-1].pressures_pa, np.where(ff > 0, ff - ctl.onset_shift_pa, 0),
                       atol=1.0)
    # open loop (nothing learned) the same device is mm off
    ol = ServoController(PAPER_SCHEME, solver=solver, closed_loop=False)
    ol.set_target(target)
    ol_dev = _shifted_device(ol, shift_kpa * 1e3)
    assert _settle_error(ol_dev, _run(ol, ol_dev, 150), target) > 1e-3
    assert ol.onset_shift_pa == 0.0


def test_the_onset_estimate_stands_still_while_the_aim_is_clamped(solver):
    ctl = ServoController(PAPER_SCHEME, solver=solver)
    ctl.set_target([0.0, -25e-3])  # beyond the model's workspace
    dev = _shifted_device(ctl, -60e3)
    cmds = _run(ctl, dev, 200)
    assert all(c.clamped for c in cmds[-100:])
    shifts = [c.onset_shift_pa for c in cmds[-100:]]
    assert max(shifts) == min(shifts)
    assert abs(shifts[-1]) <= ctl.settings.onset_limit_kpa * 1e3
