"""A closed-loop run on the simulated device as the steps of a recording.

A recording (:mod:`softcath.store`) holds one row per loop step, the rows the
teleoperation page's loop writes. :func:`session_steps` turns a
:class:`~softcath.sim.closed_loop.LoopRecord` (one row per camera frame) into
such steps, so that ``softcath servo --record`` and ``trace --closed-loop
--record`` write the same kind of file as ``teleop --closed-loop --record``,
and ``softcath calibrate`` reads them alike. What a step holds is what the
page's loop would know, never the simulator's ground truth:

* the pressures the transducers read (``measured_pa``) and the set-points;
* ``tip_m``, ``predicted_tip_m``: the *nominal* model's forward kinematics at
  the measured pressures and at the set-points (as the loop computes them);
* ``measured_tip_m``: the front-view tip the camera measured in the frame
  delivered at that step (exposed a frame earlier), NaN when not measured.

:func:`target_tour` is a run for calibrating on: the tip led to each of a list
of targets in turn and held there.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..control.servo import ServoController, ServoSettings
from ..design import EndEffectorDesign
from ..errors import InputError, check_range
from .closed_loop import LoopRecord, run_loop, settings_for
from .device import SimulatedDevice

__all__ = ["SessionStep", "session_steps", "target_tour"]


@dataclass(frozen=True)
class SessionStep:
    """One step of a recorded session (the fields the recorder stores; SI)."""

    time_s: float
    target_m: np.ndarray
    reached_m: np.ndarray
    setpoints_pa: np.ndarray
    measured_pa: np.ndarray
    tip_m: np.ndarray
    predicted_tip_m: np.ndarray
    measured_tip_m: np.ndarray
    flags: tuple[str, ...]
    stick: tuple[int, int] | None = None
    clamped: bool = False
    sector: int | None = None
    backbone_m: np.ndarray | None = None
    estop: bool = False
    link_ok: bool = True


def _model_tips(nominal: EndEffectorDesign, pressures_pa: np.ndarray) -> np.ndarray:
    from ..kinematics import solve_pose

    p = np.clip(np.asarray(pressures_pa, float), 0.0, nominal.max_pressure)
    return np.asarray(solve_pose(nominal, p, polylines=False).tip_m, float).reshape(-1, 3)


def session_steps(record: LoopRecord, nominal: EndEffectorDesign) -> list[SessionStep]:
    """The frames of ``record`` as recorded steps (module docstring)."""
    if record.measured_pa is None:
        raise InputError("this loop record has no transducer readings (measured_pa); "
                         "run it with softcath.sim.closed_loop.run_loop")
    tips = _model_tips(nominal, record.measured_pa)
    predicted = _model_tips(nominal, record.setpoints_pa)
    return [SessionStep(time_s=float(record.time_s[k]), target_m=record.target_m[k],
                        reached_m=record.target_m[k], setpoints_pa=record.setpoints_pa[k],
                        measured_pa=record.measured_pa[k], tip_m=tips[k],
                        predicted_tip_m=predicted[k], measured_tip_m=record.measured_m[k],
                        flags=tuple(record.flags[k]))
            for k in range(len(record.time_s))]


def target_tour(nominal: EndEffectorDesign, device: SimulatedDevice, targets_m, *,
                hold_s: float = 1.0, settings: ServoSettings | None = None,
                solver=None) -> LoopRecord:
    """Closed loop to each target in turn, ``hold_s`` at each (a session to calibrate on;
    ``solver``: the inverse kinematics the controller inverts, default the paper model's)."""
    targets = np.asarray(targets_m, float).reshape(-1, 2)
    check_range("hold", hold_s, "s", 0.1, 60.0)
    if not np.all(np.isfinite(targets)):
        raise InputError("every target must be two finite numbers of m")
    ctl = ServoController(nominal, settings_for(device, settings), solver=solver)

    def schedule(t: float) -> np.ndarray:
        return targets[min(int(t / hold_s), len(targets) - 1)]

    return run_loop(device, ctl, schedule, hold_s * len(targets) - 1e-6)
