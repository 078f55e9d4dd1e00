"""``softcath ik``, ``stick``, ``trace``, ``ik-accuracy``: inverse kinematics on the command line.

Units at this edge: targets and tips in mm, pressures in kPa, angles in
degrees, stick positions in stick units (+-512); the library works in SI.
"""

from __future__ import annotations

import math

from ..errors import InputError
from ..units import KPA, MM
from ._common import (
    Output,
    add_command,
    add_model_arg,
    format_table,
    load_design_arg,
    plot_file,
)

__all__ = ["register"]

_METHOD_HELP = ("inverse kinematics: 'model' (Newton on forward kinematics, default) or "
                "'paper' (section 5.1: eq. 18 and look-up tables)")


def register(sub) -> None:
    p = add_command(sub, "ik", _ik, "pressures that put the tip at a front-view point "
                    "(paper section 5)")
    p.add_argument("--target-mm", nargs=2, type=float, required=True, metavar=("X", "Y"),
                   help="target in the front view, mm")
    p.add_argument("--method", default="model", help=_METHOD_HELP)
    add_model_arg(p)

    p = add_command(sub, "stick", _stick, "pressures for a thumb-stick position "
                    "(section 5.2: +-512 units)")
    p.add_argument("--x", type=int, required=True, help="stick x, units in [-512, 512]")
    p.add_argument("--y", type=int, required=True, help="stick y, units in [-512, 512]")
    p.add_argument("--dead-zone", type=float, default=8.0, metavar="UNITS",
                   help="dead zone radius, stick units (default 8)")
    p.add_argument("--method", default="model", help=_METHOD_HELP)
    add_model_arg(p)

    p = add_command(sub, "trace", _trace, "trace a line or a circle through the workspace "
                    "and list the pressures (Fig. 26, 27)")
    p.add_argument("shape", choices=["line", "circle"], help="the path")
    p.add_argument("--points", type=int, default=None,
                   help="targets along the path (default 41 for a line, 72 for a circle)")
    p.add_argument("--method", default="model", help=_METHOD_HELP)
    add_model_arg(p)
    p.add_argument("--start-mm", nargs=2, type=float, default=None, metavar=("X", "Y"),
                   help="line start, mm (default: 90%% of the way to the boundary at 195 deg)")
    p.add_argument("--end-mm", nargs=2, type=float, default=None, metavar=("X", "Y"),
                   help="line end, mm (default: 90%% of the way to the boundary at -15 deg)")
    p.add_argument("--center-mm", nargs=2, type=float, default=None, metavar=("X", "Y"),
                   help="circle centre, mm (default 0 0)")
    p.add_argument("--radius-mm", type=float, default=None,
                   help="circle radius, mm (default: 80%% of the hexagon's inradius)")
    p.add_argument("--closed-loop", action="store_true",
                   help="follow the path on a simulated mismatched device, closed loop on its "
                        "camera, against open loop (softcath servo's device flags; the path "
                        "lies in the workspace of --controller-model, not --model)")
    p.add_argument("--speed-mm-s", type=float, default=5.0,
                   help="with --closed-loop: speed along the path, mm/s (default 5)")
    from .servo_cmd import add_device_args

    add_device_args(p)
    p.add_argument("--plot", metavar="FILE.png", default=None, type=plot_file,
                   help="also draw the path and the pressures (matplotlib)")

    p = add_command(sub, "ik-accuracy", _accuracy, "angular and distance error of both IK "
                    "methods against forward kinematics across the workspace")
    p.add_argument("--directions", type=int, default=72, help="rays from the origin (default 72)")
    add_model_arg(p)
    p.add_argument("--rings", type=int, default=10,
                   help="targets per ray, evenly out to the hexagon's boundary (default 10)")


def _solver(args):
    from ..inverse.solve import get_solver

    return get_solver(load_design_arg(args), getattr(args, "model", "paper"))


def _check_method(method: str) -> str:
    from ..errors import check_choice
    from ..inverse.solve import METHODS

    return check_choice("method", method, METHODS)


def _mm_pair(name: str, values) -> list[float]:
    for v in values:
        if not math.isfinite(v):
            raise InputError(f"{name} must be finite numbers of mm, got {v}")
    return [float(v) * MM for v in values]


def _result_data(res) -> dict:
    import numpy as np

    from ..inverse.accuracy import angle_between

    tip = np.asarray(res.predicted_tip_m)
    target = np.asarray(res.target_m)
    return {
        "method": res.method,
        "target_mm": target / MM,
        "reached_mm": np.asarray(res.reached_m) / MM,
        "clamped": bool(res.clamped),
        "sector": res.sector_name,
        "cocontracted": bool(res.cocontracted),
        "pressures_kpa": {n: float(p) / KPA for n, p in zip("RGB", res.pressures_pa,
                                                             strict=True)},
        "predicted_tip_mm": tip / MM,
        "error_mm": float(np.linalg.norm(tip[:2] - target)) / MM,
        # How far the target was moved onto the workspace, and the tip's miss of that point.
        "clamped_by_mm": float(np.linalg.norm(np.asarray(res.reached_m) - target)) / MM,
        "error_to_reached_mm": float(np.linalg.norm(tip[:2] - np.asarray(res.reached_m))) / MM,
        "angle_error_deg": math.degrees(float(angle_between(target, tip[:2]))),
        "converged": bool(res.converged),
        "iterations": int(res.iterations),
        "residual_mm": float(res.residual_m) / MM,
    }


def _result_rows(d: dict) -> list[tuple[str, object]]:
    def xy(v):
        return " ".join(f"{c:.3f}" for c in v)

    p = d["pressures_kpa"]
    clamped = (f"  (target outside the workspace: moved {d['clamped_by_mm']:.3f} mm onto "
               "its edge)") if d["clamped"] else ""
    to = ", to the clamped point" if d["clamped"] else ""
    return [
        ("method", d["method"]),
        ("target (mm)", xy(d["target_mm"])),
        ("reached (mm)", xy(d["reached_mm"]) + clamped),
        ("sector", d["sector"] + ("  (and the third muscle at its lowest working pressure: "
                                  "no pair reaches this target)" if d["cocontracted"] else "")),
        ("pressure R G B (kPa)", f"{p['R']:.1f} {p['G']:.1f} {p['B']:.1f}"),
        ("predicted tip (mm)", xy(d["predicted_tip_mm"])),
        ("tip to target (mm)", f"{d['error_mm']:.4f}"),
        *([("tip to reached (mm)", f"{d['error_to_reached_mm']:.4f}")] if clamped else []),
        ("angle error (deg)", f"{d['angle_error_deg']:.3f}"),
        ("converged", f"{d['converged']}{to} ({d['iterations']} iterations)"),
    ]


def _tables_rows(solver, data: dict) -> list[tuple[str, object]]:
    # How far the pair tables Newton runs on may sit from forward kinematics
    # (measured when they were built): the model-based answer's error budget.
    err = solver.surface_check["max_error_m"] / MM
    data["tables_max_error_mm"] = err
    return [("pair tables vs model (mm)", f"{err:.2g} (largest, measured when built)")]


def _ik(args) -> Output:
    method = _check_method(args.method)
    target = _mm_pair("--target-mm", args.target_mm)
    solver = _solver(args)
    res = solver.solve(target, method, predict="model")
    data = _result_data(res)
    rows = _result_rows(data) + _tables_rows(solver, data)
    return Output(data, format_table(rows))


def _stick(args) -> Output:
    from ..control.stick import StickMapping, check_stick

    method = _check_method(args.method)
    x, y = check_stick(args.x, args.y)
    solver = _solver(args)
    mapping = StickMapping(solver.stick_scale_m(), args.dead_zone)
    target = mapping.target_m(x, y)
    res = solver.solve(target, method, predict="model")
    data = {"stick": [x, y], "scale_mm_per_unit": mapping.scale_m / MM,
            "dead_zone_units": mapping.dead_zone, **_result_data(res)}
    rows = [("stick (units)", f"{x} {y}"),
            ("scale (mm per unit)", f"{mapping.scale_m / MM:.5f}")] + _result_rows(data) \
        + _tables_rows(solver, data)
    return Output(data, format_table(rows))


def _trace(args) -> Output:
    import numpy as np

    from ..inverse import trajectory as tj

    method = _check_method(args.method)
    if args.closed_loop:
        from .servo_cmd import controller_solver

        # the path inside the workspace of the model the controller inverts (the
        # device's by default), not --model's: the rod reaches 2-5 mm farther
        solver = controller_solver(args, load_design_arg(args))
    else:
        solver = _solver(args)
    ws = solver.workspace
    if args.shape == "line":
        if args.center_mm is not None or args.radius_mm is not None:
            raise InputError("--center-mm and --radius-mm are for a circle; a line takes "
                             "--start-mm and --end-mm")
        n = 41 if args.points is None else args.points
        if args.start_mm is None and args.end_mm is None:
            targets = tj.default_line(ws, n)
        else:
            a = _mm_pair("--start-mm", args.start_mm) if args.start_mm else \
                0.9 * ws.boundary_point(math.radians(195.0))
            b = _mm_pair("--end-mm", args.end_mm) if args.end_mm else \
                0.9 * ws.boundary_point(math.radians(-15.0))
            targets = tj.line_targets(a, b, n)
    else:
        if args.start_mm is not None or args.end_mm is not None:
            raise InputError("--start-mm and --end-mm are for a line; a circle takes "
                             "--center-mm and --radius-mm")
        n = 72 if args.points is None else args.points
        center = _mm_pair("--center-mm", args.center_mm) if args.center_mm else [0.0, 0.0]
        if args.radius_mm is None:
            radius = 0.8 * ws.inradius_m
        else:
            if not (math.isfinite(args.radius_mm) and args.radius_mm > 0):
                raise InputError(f"--radius-mm = {args.radius_mm} mm must be > 0 mm")
            radius = args.radius_mm * MM
        targets = tj.circle_targets(center, radius, n)
    if args.closed_loop:
        from .servo_cmd import closed_loop_trace

        return closed_loop_trace(args, solver.design, targets, args.shape)
    tr = tj.trace(solver, targets, method, args.shape)
    res = tr.result
    points = []
    for k in range(len(targets)):
        points.append({
            "target_mm": res.target_m[k] / MM,
            "reached_mm": res.reached_m[k] / MM,
            "clamped": bool(res.clamped[k]),
            "sector": res.sector_name[k],
            "cocontracted": bool(np.asarray(res.cocontracted)[k]),
            "pressures_kpa": {n_: float(p) / KPA for n_, p in zip("RGB", res.pressures_pa[k],
                                                                   strict=True)},
            "predicted_tip_mm": res.predicted_tip_m[k] / MM,
            "error_mm": float(tr.error_m[k]) / MM,
        })
    data = {
        "shape": args.shape, "method": method, "points": points,
        "worst_step_kpa": tr.worst_step_pa / KPA,
        "worst_step_between": [tr.worst_step_index, tr.worst_step_index + 1],
        "smooth_step_kpa": tr.smooth_step_pa / KPA,
        "spacing_mm": float(np.max(tr.spacing_m)) / MM,
        "max_error_mm": float(np.max(tr.error_m)) / MM,
        "max_angle_error_deg": math.degrees(float(np.max(tr.angle_error_rad))),
        "all_converged": bool(np.all(res.converged)),
    }
    lines = [f"{'#':>3}  {'target (mm)':>17}  {'sector':>6}  {'R, G, B (kPa)':>23}  "
             f"{'tip (mm)':>17}  {'error (mm)':>10}"]
    for k, pt in enumerate(points):
        t, tip, pk = pt["target_mm"], pt["predicted_tip_mm"], pt["pressures_kpa"]
        lines.append(f"{k:>3}  {t[0]:8.2f} {t[1]:8.2f}  {pt['sector']:>6}  "
                     f"({pk['R']:5.0f}, {pk['G']:5.0f}, {pk['B']:5.0f})  "
                     f"{tip[0]:8.2f} {tip[1]:8.2f}  {pt['error_mm']:10.4f}"
                     + ("  clamped" if pt["clamped"] else ""))
    lines.append("")
    lines.append(format_table([
        ("worst set-point step (kPa)",
         f"{data['worst_step_kpa']:.1f} (points {tr.worst_step_index} to "
         f"{tr.worst_step_index + 1})"),
        ("worst step, no muscle switching (kPa)", f"{data['smooth_step_kpa']:.1f}"),
        ("target spacing (mm)", f"{data['spacing_mm']:.3f}"),
        ("largest tip-to-target error (mm)", f"{data['max_error_mm']:.4f}"),
        ("largest angle error (deg)", f"{data['max_angle_error_deg']:.3f}"),
    ]))
    if args.plot:
        tj.plot_trace(tr, ws, args.plot)
        data["plot"] = args.plot
        lines.append(f"plot written to {args.plot}")
    return Output(data, "\n".join(lines))


def _accuracy(args) -> Output:
    from ..inverse.accuracy import survey

    sv = survey(_solver(args), directions=args.directions, rings=args.rings)
    data = sv.summary()
    return Output(data, format_table(list(data.items())))
