"""The real-time chain: thumb-stick -> inverse kinematics -> set-points -> pressure back-end.

Shows ``softcath.control.ControlLoop`` (section 5.2 of the paper) at 200 Hz in
its own thread for about a second, on ``open_backend("sim", design)`` (each
pressure follows its set-point with a 50 ms lag), while the script moves the
stick along a short path: set-points, measured pressures, the tip (forward
kinematics at the measured pressures), then the loop's timing. "simavr" (the
firmware in simavr) or "serial:/dev/ttyACM0" (a board) work the same way.

Run:  python examples/05_control_loop.py
"""

import time

import numpy as np

from softcath import PAPER_PROTOTYPE
from softcath.control import ControlLoop
from softcath.hardware import open_backend
from softcath.kinematics import solve_pose
from softcath.units import KPA, MM  # x / MM: metres in mm; x / KPA: Pa in kPa

design = PAPER_PROTOTYPE
path = [(0, 0), (300, 0), (300, 300), (-200, 250), (-200, -300)]   # stick units, +-512
HOLD_S = 0.2                                                        # per stick position

# Forward kinematics builds its tables (the MPAM model's, the deflection's) on
# first use, some 0.3-0.7 s; one pose now keeps that out of the timed run.
solve_pose(design, [500 * KPA, 0.0, 300 * KPA])


def pose_caught_up(loop, timeout_s=1.0):
    """The latest record, once its pose belongs to its own measured pressures.

    The loop solves the pose in its spare time, so ``tip_m`` can be a few ticks
    older than ``measured_pa``: ``pose_pressures_pa`` says which pressures it was
    solved at. Right after a stick move that is still the previous position's;
    wait (briefly) until the two agree to 2 kPa before printing them side by side.
    """
    deadline = time.monotonic() + timeout_s
    while True:
        rec = loop.latest()
        if np.max(np.abs(rec.pose_pressures_pa - rec.measured_pa)) < 2 * KPA \
                or time.monotonic() > deadline:
            return rec
        time.sleep(0.005)


with open_backend("sim", design) as backend:
    # pose="slack": the displayed pose is computed in the loop's spare time
    # (the default, "process", computes it in a child interpreter instead).
    loop = ControlLoop(design, backend, rate_hz=200.0, pose="slack")
    print(f"{'t_s':>5} {'stick':>11} {'pair':>4} {'set R,G,B kPa':>21} "
          f"{'measured R,G,B kPa':>21} {'tip x,y mm':>14}")
    loop.start()                                   # ticks run in a background thread
    try:
        for x, y in path:
            loop.set_stick(x, y)                   # the loop picks it up on its next tick
            time.sleep(HOLD_S)
            rec = pose_caught_up(loop)             # the latest StepRecord (SI units)
            print(f"{rec.time_s:>5.2f} {str(rec.stick):>11} {rec.sector_name:>4} "
                  + "".join(f"{p / KPA:>7.1f}" for p in rec.setpoints_pa) + " "
                  + "".join(f"{p / KPA:>7.1f}" for p in rec.measured_pa) + " "
                  + "".join(f"{c / MM:>7.2f}" for c in rec.tip_m[:2]))
    finally:
        stats = loop.stop()                        # the last set-points stay applied
    # The last set-points stay applied; after 0.5 s more (ten 50 ms time
    # constants) the simulated plant has settled on them.
    time.sleep(0.5)
    state = backend.read()
    print("final set-points kPa: " + " ".join(f"{p / KPA:.1f}" for p in state.setpoints_pa))
    print("final measured kPa:   " + " ".join(f"{p / KPA:.1f}" for p in state.measured_pa))
    backend.estop()                                # vent every muscle before closing
    print(f"after E-stop, set-points kPa: {np.round(backend.read().setpoints_pa / KPA, 1)}")

print(f"\nloop: {stats.steps} ticks run of {stats.ticks} due at {stats.rate_hz:.0f} Hz, "
      f"{stats.missed} missed ({stats.missed_fraction:.1%}); "
      f"jitter p50 {stats.jitter_p50_ms:.3f} ms, p99 {stats.jitter_p99_ms:.3f} ms; "
      f"work p50 {stats.compute_p50_ms:.3f} ms, p99 {stats.compute_p99_ms:.3f} ms")
