"""Closed loop on seeded mismatched devices (softcath.sim): the error falls at least 10x
from open loop; a hidden mark holds the pressures and is found again; the CLI."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

# The simulated device films itself through softcath.vision.
pytest.importorskip("cv2", reason="needs the vision extra: pip install 'softcath[vision]'")

from softcath import PAPER_SCHEME
from softcath.errors import InputError
from softcath.sim import SimulatedDevice, draw_mismatch
from softcath.sim.closed_loop import servo_step
from softcath.sim.mismatch import free_contraction


def test_mismatch_draw_is_seeded_and_within_its_band():
    a = draw_mismatch(PAPER_SCHEME, 15, seed=3)
    b = draw_mismatch(PAPER_SCHEME, 15, seed=3)
    c = draw_mismatch(PAPER_SCHEME, 15, seed=4)
    assert a.design == b.design and a.design != c.design
    for name, f in a.factors.items():
        assert 0.85 - 1e-6 <= f <= 1.15 + 1e-6, (name, f)
    assert all(abs(t) <= 5.0 for t in a.angle_offsets_deg)  # 15 / 3 deg
    d, n = a.design, PAPER_SCHEME
    assert np.isclose(d.flexural_rigidity / n.flexural_rigidity,
                      a.factors["flexural_rigidity_n_mm2"])
    assert np.isclose(free_contraction(d) / free_contraction(n), a.factors["free_contraction_mm"])
    assert draw_mismatch(PAPER_SCHEME, 0, seed=1).design == PAPER_SCHEME
    with pytest.raises(InputError):
        draw_mismatch(PAPER_SCHEME, 90)


@pytest.mark.parametrize("seed, target_mm", [(1, (8.0, -6.0)), (2, (-6.0, 4.0))])
def test_closed_loop_beats_open_loop_tenfold_on_a_mismatched_device(seed, target_mm):
    m = draw_mismatch(PAPER_SCHEME, 15, seed=seed)
    with SimulatedDevice(m.design, pneumatics="lag", noise_sigma=5.0, blur_sigma_px=1.0,
                         seed=seed) as dev:
        res = servo_step(PAPER_SCHEME, dev, np.array(target_mm) * 1e-3, duration_s=1.3)
    assert res.reachable
    assert res.open_loop_error_m > 1e-3  # a 15 % device is mm off in open loop
    assert res.closed_loop_error_m * 10 <= res.open_loop_error_m
    assert res.closed_loop_error_m <= 0.3e-3  # the steady-state target
    assert res.record.setpoints_pa.max() <= PAPER_SCHEME.max_pressure


def test_hidden_mark_holds_the_pressures_and_is_found_again():
    m = draw_mismatch(PAPER_SCHEME, 15, seed=5)
    with SimulatedDevice(m.design, pneumatics="lag", seed=5) as dev:
        res = servo_step(PAPER_SCHEME, dev, [7e-3, 3e-3], duration_s=2.0, hide=(0.8, 1.3))
    rec = res.record
    hidden = (rec.time_s > 0.9) & (rec.time_s < 1.3)
    assert all(rec.mode[k] == "hold" for k in np.flatnonzero(hidden))
    held = rec.setpoints_pa[hidden]
    assert np.abs(held - held[0]).max() < 1e-6
    assert any("tracking_lost" in f for f in rec.flags)
    # 0.5 s at 60 fps is 30 frames, and one more for the frame of latency at each end
    assert 29 <= res.tracking_lost_frames <= 33
    assert rec.mode[-1] == "closed_loop"
    assert res.closed_loop_error_m <= 0.3e-3


def test_closed_loop_with_the_firmware_in_simavr_on_the_plant():
    m = draw_mismatch(PAPER_SCHEME, 15, seed=1)
    with SimulatedDevice(m.design, pneumatics="plant", seed=1) as dev:
        res = servo_step(PAPER_SCHEME, dev, [8e-3, -6e-3], duration_s=1.2)
    assert res.closed_loop_error_m * 10 <= res.open_loop_error_m
    assert res.closed_loop_error_m <= 0.3e-3


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "softcath.cli", *args], capture_output=True,
                          text=True, timeout=600)


def test_servo_command_reports_the_figures():
    # the paper's backbone, on which issue 13's tenfold was measured (docs/closed-loop.md)
    r = _cli("servo", "--target-mm", "6", "-4", "--pneumatics", "lag", "--duration-s", "1.0",
             "--seed", "2", "--device-model", "paper", "--json")
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    for key in ("target_mm", "open_loop_error_mm", "closed_loop_error_mm", "settling_ms",
                "pressures_kpa", "tracking_lost_frames"):
        assert key in d
    assert d["closed_loop_error_mm"] * 10 <= d["open_loop_error_mm"]
    assert d["device"]["mismatch_pct"] == 15.0
    bad = _cli("servo", "--target-mm", "6", "nan", "--pneumatics", "lag")
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1
    bad = _cli("servo", "--target-mm", "6", "4", "--mismatch", "80", "--pneumatics", "lag")
    assert bad.returncode == 2 and "mismatch" in bad.stderr


def test_the_controller_inverts_the_devices_backbone_model_unless_told():
    # by default the device runs on the Cosserat rod, and the controller inverts the rod
    # too (seed 0 at (-5, 4) mm measured 0.92 mm open loop, 0.051 mm closed loop,
    # docs/closed-loop.md)
    r = _cli("servo", "--target-mm", "-5", "4", "--pneumatics", "lag", "--duration-s", "1.0",
             "--json")
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert d["device"]["model"] == "rod" and d["device"]["controller_model"] == "rod"
    assert d["closed_loop_error_mm"] * 10 <= d["open_loop_error_mm"]
    bad = _cli("servo", "--target-mm", "6", "4", "--controller-model", "beam")
    assert bad.returncode == 2 and "--controller-model" in bad.stderr


def test_a_closed_loop_trace_lies_in_the_workspace_of_the_model_the_controller_inverts():
    from softcath import PAPER_PROTOTYPE
    from softcath.inverse import get_solver
    from softcath.units import MM

    # quick: the paper's backbone, 50 mm/s; the path is the circle at 80 % of the inradius
    r = _cli("trace", "circle", "--closed-loop", "--pneumatics", "lag", "--device-model",
             "paper", "--speed-mm-s", "50", "--json")
    assert r.returncode == 0, r.stderr
    radius = np.linalg.norm(json.loads(r.stdout)["targets_mm"], axis=1)
    # (the command's design: the prototype, for trace's default --model rod)
    inradius = {m: get_solver(PAPER_PROTOTYPE, m).workspace.inradius_m / MM
                for m in ("paper", "rod")}
    assert inradius["rod"] > inradius["paper"] + 1.0  # 10.2 against 7.9 mm: they differ
    # not --model's workspace (the rod's by default), which this device cannot reach
    assert np.allclose(radius, 0.8 * inradius["paper"], atol=1e-3)


def _pair_switches(rec, last_s):
    """Frames in the last ``last_s`` on which the set of muscles sent a pressure changed."""
    on = rec.setpoints_pa > 0
    late = rec.time_s[1:] >= rec.time_s[-1] - last_s
    return int(np.sum(np.any(on[1:] != on[:-1], axis=1) & late))


# A target 9 deg from muscle R's ray (-52.5 deg, section 4) on the seeded 15 % device of the
# benchmark (seed 0, whose muscles begin to pull near 100 kPa against the model's 142 kPa):
# the inverse kinematics' pair switch there is where the loop chattered.
_NEAR_RAY_M = np.array([3.14e-3, -5.80e-3])


def test_a_step_near_a_ray_does_not_overshoot_on_a_mismatched_device():
    m = draw_mismatch(PAPER_SCHEME, 15, seed=0)
    with SimulatedDevice(m.design, pneumatics="lag", seed=10) as dev:
        res = servo_step(PAPER_SCHEME, dev, _NEAR_RAY_M, duration_s=1.2)
    assert res.overshoot_m <= 1e-3  # the target: no overshoot beyond 1 mm
    assert res.closed_loop_error_m <= 0.3e-3
    assert _pair_switches(res.record, 0.5) == 0


def test_no_pair_chatter_near_a_ray_with_the_firmware_in_simavr():
    m = draw_mismatch(PAPER_SCHEME, 15, seed=0)
    with SimulatedDevice(m.design, pneumatics="plant", seed=10) as dev:
        res = servo_step(PAPER_SCHEME, dev, _NEAR_RAY_M, duration_s=1.2)
    # the muscle pair in use stays put once the tip is there (before: a switch every few
    # frames, 1.3 mm either side of the ray, for as long as the target was held)
    assert _pair_switches(res.record, 0.6) == 0
    assert res.overshoot_m <= 1e-3
    assert res.closed_loop_error_m <= 0.3e-3
