"""Figures of closed-loop runs: a step's response, a path closed loop against open loop."""

from __future__ import annotations

import numpy as np

from ..plotting import pyplot, save_figure
from ..units import KPA, MM, MS

__all__ = ["plot_step", "plot_path"]


def plot_step(res, path: str) -> None:
    """Front view of the step, the error against time and the set-points against time."""
    plt = pyplot()
    rec = res.record
    fig, ax = plt.subplots(1, 3, figsize=(13, 4))
    ax[0].plot(rec.tip_m[:, 0] / MM, rec.tip_m[:, 1] / MM, "-", label="tip (true)")
    ax[0].plot(rec.measured_m[:, 0] / MM, rec.measured_m[:, 1] / MM, ".", ms=3,
               label="tip (camera)")
    ax[0].plot(*(res.target_m / MM), "k+", ms=12, label="target")
    ax[0].plot(*(res.open_loop_tip_m[:2] / MM), "rx", ms=9, label="open loop")
    ax[0].set(xlabel="x (mm)", ylabel="y (mm)", title="front view", aspect="equal")
    ax[0].legend(fontsize=8)
    ax[1].plot(rec.time_s / MS, rec.error_m / MM)
    ax[1].axhline(res.open_loop_error_m / MM, color="r", ls="--", label="open loop")
    ax[1].axvline(res.step_start_s / MS, color="k", lw=0.5)
    ax[1].set(xlabel="time (ms)", ylabel="tip to target (mm)", yscale="log",
              title="error (front view)")
    ax[1].legend(fontsize=8)
    for k, c in enumerate("rgb"):
        ax[2].plot(rec.time_s / MS, rec.setpoints_pa[:, k] / KPA, color=c, label="RGB"[k])
    ax[2].set(xlabel="time (ms)", ylabel="set-point (kPa)", title="pressures")
    ax[2].legend(fontsize=8)
    fig.tight_layout()
    save_figure(fig, path)


def plot_path(res, path: str) -> None:
    """The path in the front view and the error along it, closed loop and open loop."""
    plt = pyplot()
    fig, ax = plt.subplots(1, 2, figsize=(11, 4.5))
    m = res.moving
    c, o = res.closed, res.open
    ax[0].plot(c.target_m[m, 0] / MM, c.target_m[m, 1] / MM, "k--", lw=1, label="target")
    ax[0].plot(o.tip_m[m, 0] / MM, o.tip_m[m, 1] / MM, "r-", lw=1.2,
               label=f"open loop (RMS {res.open_loop_rms_error_m / MM:.2f} mm)")
    ax[0].plot(c.tip_m[m, 0] / MM, c.tip_m[m, 1] / MM, "b-", lw=1.2,
               label=f"closed loop (RMS {res.rms_error_m / MM:.2f} mm)")
    ax[0].set(xlabel="x (mm)", ylabel="y (mm)", aspect="equal",
              title=f"{res.shape} at {res.speed_m_s / MM:g} mm/s (front view)")
    ax[0].legend(fontsize=8)
    t = c.time_s[m] - c.time_s[m][0]
    ax[1].plot(t, o.error_m[m] / MM, "r-", label="open loop")
    ax[1].plot(t, c.error_m[m] / MM, "b-", label="closed loop")
    ax[1].set(xlabel="time (s)", ylabel="tip to target (mm)", yscale="log",
              title="error along the path")
    ax[1].set_ylim(max(1e-3, float(np.nanmin(c.error_m[m]) / MM) * 0.5), None)
    ax[1].legend(fontsize=8)
    fig.tight_layout()
    save_figure(fig, path)
