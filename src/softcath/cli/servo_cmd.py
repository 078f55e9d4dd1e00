"""``softcath servo``: closed-loop tip control on a simulated, mismatched device.

Also the closed-loop half of ``softcath trace line|circle --closed-loop``
(:func:`closed_loop_trace`, called from :mod:`softcath.cli.inverse_cmd`).
docs/closed-loop.md explains the device, the tracker and the controller.
"""

from __future__ import annotations

import math
import sys

from ..errors import InputError
from ..units import MM, MS
from ._common import Output, add_command, format_table, load_design_arg

__all__ = ["register", "add_device_args", "closed_loop_trace", "controller_solver"]


def add_device_args(p) -> None:
    """The flags that describe the simulated device and the controller's options."""
    from ..kinematics.models import BACKBONE_MODELS, DEFAULT_BACKBONE

    p.add_argument("--mismatch", type=float, default=15.0, metavar="PCT",
                   help="the device's uncertain parameters drawn within +-PCT %% of the design, "
                        "muscle angles within +-PCT/3 deg (default 15)")
    p.add_argument("--seed", type=int, default=0, help="seed of the draw and the noise "
                   "(default 0)")
    p.add_argument("--device-design", metavar="FILE", default=None,
                   help="the device's own design TOML instead of a drawn mismatch")
    p.add_argument("--device-model", choices=BACKBONE_MODELS, default=DEFAULT_BACKBONE,
                   help=f"the backbone model the simulated device runs on (default "
                        f"{DEFAULT_BACKBONE}, as --model's)")
    p.add_argument("--controller-model", choices=BACKBONE_MODELS, default=None,
                   help="the backbone model the controller inverts (default: the device's, "
                        "so that the mismatch is the drawn parameters alone)")
    p.add_argument("--camera", choices=["endoscope", "stereo"], default="endoscope",
                   help="what measures the tip (default: the endoscope's own camera)")
    p.add_argument("--pneumatics", choices=["plant", "lag"], default="plant",
                   help="plant: the firmware in simavr on the pneumatic plant model "
                        "(needs make -C firmware); lag: a 50 ms first-order lag (default plant)")
    p.add_argument("--fps", type=float, default=None,
                   help="camera frames a second, 30-60 (default 60; stereo 30)")
    p.add_argument("--noise", type=float, default=5.0, metavar="LEVELS",
                   help="image noise, sigma in 8-bit levels (default 5)")
    p.add_argument("--blur-px", type=float, default=1.0, help="image blur, sigma in px "
                   "(default 1)")
    p.add_argument("--correction", choices=["onset", "none", "rls"], default="onset",
                   help="online model correction: onset, the muscles' pressure shift; "
                        "rls, an affine map of the tip (default onset)")
    p.add_argument("--record", metavar="FILE.db", default=None,
                   help="record the closed-loop run as a session (transducer readings, "
                        "set-points, the camera's measured tips), as teleop --record does: "
                        "softcath calibrate --data FILE.db fits the design to it")


def _devices(args, design):
    """(device design, mismatch summary, factory of fresh devices)."""
    from ..design import load_design
    from ..sim import SimulatedDevice, draw_mismatch

    if args.device_design is not None:
        device_design = load_design(args.device_design)
        info = {"device_design": args.device_design}
    else:
        m = draw_mismatch(design, args.mismatch, args.seed)
        device_design = m.design
        info = m.summary()
    fps = args.fps if args.fps is not None else (30.0 if args.camera == "stereo" else 60.0)

    def make():
        return SimulatedDevice(device_design, pneumatics=args.pneumatics, camera=args.camera,
                               fps=fps, noise_sigma=args.noise, blur_sigma_px=args.blur_px,
                               seed=args.seed, model=args.device_model)

    info.update({"model": args.device_model, "controller_model": _controller_model(args),
                 "camera": args.camera,
                 "pneumatics": args.pneumatics, "fps": fps,
                 "noise_levels": args.noise, "blur_px": args.blur_px})
    return device_design, info, make


def _controller_model(args) -> str:
    return args.device_model if args.controller_model is None else args.controller_model


def controller_solver(args, design):
    """The inverse kinematics the controller inverts (``--controller-model``)."""
    from ..inverse import get_solver

    return get_solver(design, _controller_model(args))


def _settings(args):
    from ..sim.closed_loop import servo_settings

    return servo_settings(args.pneumatics, correction=args.correction)


def register(sub) -> None:
    p = add_command(sub, "servo", _servo,
                    "closed-loop tip control: step a simulated mismatched device to a target, "
                    "seen by its camera; compares with open loop")
    p.add_argument("--target-mm", nargs=2, type=float, default=None, metavar=("X", "Y"),
                   help="front-view target, mm (or --tour)")
    p.add_argument("--tour", type=int, default=None, metavar="N",
                   help="instead of one target: lead the tip to N seeded targets across the "
                        "workspace in turn, --hold-s at each (a session to calibrate on, "
                        "with --record)")
    p.add_argument("--hold-s", type=float, default=1.0,
                   help="with --tour: time at each target, s (default 1: the tip settles "
                        "and then holds still, which is what a calibration fits)")
    add_device_args(p)
    p.add_argument("--duration-s", type=float, default=1.5,
                   help="simulated time after the step, s (default 1.5)")
    p.add_argument("--hide-ms", nargs=2, type=float, default=None, metavar=("START", "END"),
                   help="hide the tip mark from the camera between these times, ms")
    p.add_argument("--plot", metavar="FILE.png", default=None,
                   help="write the response (front view, error and pressures against time)")


def _servo(args) -> Output:
    import numpy as np

    from ..sim.closed_loop import servo_step

    design = load_design_arg(args)
    if (args.tour is None) == (args.target_mm is None):
        raise InputError("give one of --target-mm X Y (a step) or --tour N (N targets in turn)")
    if args.tour is not None:
        return _tour(args, design)
    target = np.array(args.target_mm, float)
    if not np.all(np.isfinite(target)):
        raise InputError(f"--target-mm must be two finite numbers of mm, got {args.target_mm}")
    if not (math.isfinite(args.duration_s) and 0.3 <= args.duration_s <= 60):
        raise InputError(f"--duration-s = {args.duration_s} s is out of range; allowed "
                         "[0.3, 60] s")
    hide = None
    if args.hide_ms is not None:
        a, b = args.hide_ms
        if not (math.isfinite(a) and math.isfinite(b) and 0 <= a < b):
            raise InputError(f"--hide-ms START END must satisfy 0 <= START < END ms, got "
                             f"{a:g} {b:g}")
        hide = (a * MS, b * MS)
    _, info, make = _devices(args, design)
    recorder = _recorder(args, design, info, "servo")
    with make() as dev:
        res = servo_step(design, dev, target * MM, settings=_settings(args),
                         duration_s=0.1 + args.duration_s, hide=hide,
                         solver=controller_solver(args, design))
    data = res.summary()
    data["device"] = info
    record_text = _record(recorder, design, res.record, data)
    data["modes"] = sorted(set(res.record.mode))
    rows = [
        ("target (mm)", f"{target[0]:.3f}, {target[1]:.3f}"
         + ("" if res.reachable else "  (outside the device's workspace)")),
        ("open-loop error (mm)", f"{data['open_loop_error_mm']:.3f} "
                                 f"({data['open_loop_angle_deg']:.2f} deg)"),
        ("closed-loop error, steady state (mm)", f"{data['closed_loop_error_mm']:.3f}"),
        ("settling to 2 % (ms)", "never" if data["settling_ms"] is None
         else f"{data['settling_ms']:.0f}"),
        ("overshoot (mm)", f"{data['overshoot_mm']:.3f}"),
        ("pressures R, G, B (kPa)", ", ".join(f"{p:.1f}" for p in data["pressures_kpa"])),
        ("tracking lost (frames)", data["tracking_lost_frames"]),
        ("tracker (ms a frame, median)", f"{data['track_ms_per_frame']:.2f}"),
        ("device", f"{info.get('mismatch_pct', 'file')} % mismatch, seed {args.seed}, "
                   f"{info['camera']}, {info['pneumatics']}, {info['fps']:g} fps"),
    ]
    if "hold" in data["modes"] or "open_loop_fallback" in data["modes"]:
        rows.append(("tracking lost", "pressures held, open loop while the mark was hidden"))
    text = format_table(rows) + record_text
    if args.plot:
        from ..sim.plot import plot_step

        plot_step(res, args.plot)
        data["plot"] = args.plot
        text += f"\nplot written to {args.plot}"
    return Output(data, text)


def closed_loop_trace(args, design, targets, shape: str) -> Output:
    """``softcath trace line|circle --closed-loop``: the path followed on a simulated device."""
    import numpy as np

    from ..sim.closed_loop import servo_path

    speed = args.speed_mm_s
    if not (math.isfinite(speed) and 0 < speed <= 100):
        raise InputError(f"--speed-mm-s = {speed} mm/s is out of range; allowed (0, 100]")
    _, info, make = _devices(args, design)
    recorder = _recorder(args, design, info, f"trace {shape} --closed-loop")
    if not args.json:
        sys.stderr.write(f"following the {shape} at {speed:g} mm/s, closed loop then open "
                         "loop...\n")
    res = servo_path(design, make, targets, shape, speed_m_s=speed * MM,
                     closed=shape == "circle", settings=_settings(args),
                     solver=controller_solver(args, design))
    data = res.summary()
    data["device"] = info
    data["targets_mm"] = (np.asarray(targets) / MM).round(4).tolist()
    record_text = _record(recorder, design, res.closed, data)
    text = format_table([
        ("path", f"{shape}, {speed:g} mm/s, {data['frames']} frames"),
        ("closed-loop RMS error (mm)", f"{data['rms_error_mm']:.3f} "
                                       f"(largest {data['max_error_mm']:.3f})"),
        ("open-loop RMS error (mm)", f"{data['open_loop_rms_error_mm']:.3f} "
                                     f"(largest {data['open_loop_max_error_mm']:.3f})"),
        ("tracking lost (frames)", data["tracking_lost_frames"]),
    ]) + record_text
    if args.plot:
        from ..sim.plot import plot_path

        plot_path(res, args.plot)
        data["plot"] = args.plot
        text += f"\nplot written to {args.plot}"
    return Output(data, text)


def _recorder(args, design, info, what: str):
    """The session ``--record`` writes to, opened before the run (a bad path fails first)."""
    if not getattr(args, "record", None):
        return None
    import json

    from ..store import Recorder

    return Recorder(args.record, backend=f"simulated device ({info['pneumatics']}, "
                    f"{info['camera']})", rate_hz=info["fps"], design=design,
                    note=f"softcath {what} on a simulated device: "
                    + json.dumps(info, sort_keys=True), backbone=False)


def _record(recorder, design, record, data: dict) -> str:
    """Write the run's frames as the session's steps; the text line saying so."""
    if recorder is None:
        return ""
    from ..sim.session import session_steps

    try:
        for step in session_steps(record, design):
            recorder.record(step)
    finally:
        recorder.close()
    stats = recorder.stats()
    data["record"] = {"path": stats["path"], "session_id": stats["session_id"],
                      "rows_written": stats["rows_written"],
                      "rows_dropped": stats["rows_dropped"]}
    return (f"\nrecorded {stats['rows_written']} steps as session {stats['session_id']} of "
            f"{stats['path']}" + (f" ({stats['rows_dropped']} lost: {stats['error']})"
                                  if stats["rows_dropped"] else ""))


def _tour(args, design) -> Output:
    """``softcath servo --tour N``: N seeded targets in turn (a session to calibrate on)."""
    import numpy as np

    from ..sim.closed_loop import seeded_targets
    from ..sim.session import target_tour

    if not (isinstance(args.tour, int) and 1 <= args.tour <= 200):
        raise InputError(f"--tour = {args.tour} targets is out of range; allowed 1 to 200")
    if not (math.isfinite(args.hold_s) and 0.1 <= args.hold_s <= 60):
        raise InputError(f"--hold-s = {args.hold_s} s is out of range; allowed [0.1, 60] s")
    solver = controller_solver(args, design)
    targets = seeded_targets(solver.workspace, args.tour, seed=args.seed)
    _, info, make = _devices(args, design)
    recorder = _recorder(args, design, info, f"servo --tour {args.tour}")
    if not args.json:
        sys.stderr.write(f"leading the tip to {args.tour} targets, {args.hold_s:g} s each...\n")
    with make() as dev:
        rec = target_tour(design, dev, targets, hold_s=args.hold_s, settings=_settings(args),
                          solver=solver)
    # the tip's distance from its target at the end of each hold
    ends = np.minimum(np.searchsorted(rec.time_s, (np.arange(args.tour) + 1) * args.hold_s,
                                      side="left") - 1, len(rec.time_s) - 1)
    err = rec.error_m[ends]
    data = {"targets_mm": (targets / MM).round(4).tolist(), "hold_s": args.hold_s,
            "frames": int(len(rec.time_s)), "tracking_lost_frames": rec.lost_frames,
            "end_of_hold_error_mm": (err / MM).round(4).tolist(),
            "median_end_of_hold_error_mm": round(float(np.median(err) / MM), 4),
            "device": info}
    record_text = _record(recorder, design, rec, data)
    text = format_table([
        ("targets", f"{args.tour}, {args.hold_s:g} s each, {data['frames']} frames"),
        ("error at the end of each hold (mm)", f"median {data['median_end_of_hold_error_mm']:.3f}"
                                               f", largest {float(err.max() / MM):.3f}"),
        ("tracking lost (frames)", data["tracking_lost_frames"]),
        ("device", f"{info.get('mismatch_pct', 'file')} % mismatch, seed {args.seed}, "
                   f"{info['camera']}, {info['pneumatics']}, {info['fps']:g} fps"),
    ]) + record_text
    return Output(data, text)
