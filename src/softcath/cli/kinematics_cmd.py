"""``softcath fk``, ``tip-force`` and ``workspace``: forward kinematics on the command line.

Pressures are given in kPa per muscle (``--pressure-kpa R=689.4``); results
are in mm, N and degrees, with the unit in every field name.
"""

from __future__ import annotations

import argparse

import numpy as np

from ..design import MAX_SEGMENTS, MUSCLE_NAMES
from ..errors import InputError
from ..units import KPA, MM
from ._common import (
    Output,
    add_command,
    add_model_arg,
    format_table,
    load_design_arg,
    parse_named_values,
    plot_file,
)

__all__ = ["register"]


def _mm(a) -> list:
    return (np.asarray(a) / MM).tolist()


def _pressures_arg(args: argparse.Namespace, design) -> list[float]:
    named = parse_named_values(args.pressure_kpa, "--pressure-kpa", "kPa",
                               limits=(0.0, design.max_pressure / KPA))
    return [named.get(name, 0.0) for name in MUSCLE_NAMES]


def _tip_force_arg(args: argparse.Namespace):
    f = getattr(args, "tip_force_n", None)
    if f is None:
        return None
    from ..kinematics.rod import check_wrench

    return check_wrench(f)[0]


def _muscle_fields(design, pose, p_kpa) -> dict:
    """Per muscle R, G, B: pressure, force, fibre length along the pose, MPAM length."""
    fibre = np.asarray(pose.fibre_length_m()) * design.muscle.length / design.backbone_length
    mpam = np.asarray(pose.mpam_length_m(design.muscle.length))
    return {name: {"pressure_kpa": p_kpa[k], "force_n": float(pose.forces_n[k]),
                   "fibre_length_mm": float(fibre[k]) / MM,
                   "mpam_length_mm": float(mpam[k]) / MM}
            for k, name in enumerate(MUSCLE_NAMES)}


def _paper_options(args) -> tuple[str, str]:
    """``--method`` and ``--combine``, the paper scheme's own options (refused on the rod)."""
    from ..kinematics.pose import DEFAULT_COMBINE

    given = [f"--{n}" for n in ("method", "combine") if getattr(args, n) is not None]
    if given and args.model != "paper":
        raise InputError(f"{' and '.join(given)} belong to the paper's scheme; add --model "
                         f"paper (the {args.model} model has no segments to solve or combine)")
    return args.method or "fast", args.combine or DEFAULT_COMBINE


def _fk(args: argparse.Namespace) -> Output:
    from ..kinematics.equilibrium import default_model_name
    from ..kinematics.models import get_backbone_model

    design = load_design_arg(args)
    p_kpa = _pressures_arg(args, design)
    segments = args.segments
    if segments is not None and not 1 <= segments <= MAX_SEGMENTS:
        # Bounded for every model: the rod draws segments + 1 nodes, the paper solves
        # that many segments (10^8 once allocated until the process died).
        raise InputError(f"--segments = {segments} is out of range; allowed whole numbers "
                         f"[1, {MAX_SEGMENTS}]")
    force = _tip_force_arg(args)
    method, combine = _paper_options(args)
    if args.model == "rod":
        model = get_backbone_model("rod", elements=segments, nodes=None if segments is None
                                   else segments + 1, mpam_model=args.mpam_model)
        pose = model.pose(design, [v * KPA for v in p_kpa], tip_force_n=force, fast=False)
        mpam_name = args.mpam_model or design.muscle.law
    else:
        if force is not None and np.any(force):
            raise InputError("--tip-force-n needs --model rod (the paper's scheme takes no "
                             "external load)")
        model = get_backbone_model("paper", method=method, segments=segments,
                                   combine=combine)
        pose = model.pose(design, [v * KPA for v in p_kpa])
        mpam_name = default_model_name(design)
    angle = float(pose.bending_plane_angle_to_j_rad)
    # The sum of the segment lengths: l0 for one muscle and for combine="moment";
    # the paper's construction stretches or shortens it (docs/kinematics.md); the
    # rod shortens under the muscles' compression (EA).
    length = float(np.sum(np.linalg.norm(np.diff(pose.backbone_m, axis=0), axis=1)))
    muscles = _muscle_fields(design, pose, p_kpa)
    for k, name in enumerate(MUSCLE_NAMES):
        e = pose.equilibria[k] if pose.equilibria is not None else None
        if e is None:
            continue
        muscles[name].update({
            "iterations": [{"force_n": s.force_n, "contraction_mm": s.contraction_m / MM,
                            "deflection_mm": s.deflection_m / MM, "force_star_n": s.force_star_n}
                           for s in e.iterations],
            "contraction_mm": e.contraction_m / MM,
            "muscle_length_mm": e.muscle_length_m / MM,
            "deflection_mm": e.deflection_m / MM,
            "converged": e.converged,
        })
    if pose.model == "paper":
        res = [e.residual for e in pose.equilibria if e is not None]
        residual = max(res) if res else 0.0
    else:
        residual = float(pose.residual)
    data = {
        "model": pose.model,
        "pressures_kpa": dict(zip(MUSCLE_NAMES, p_kpa, strict=True)),
        "method": pose.method,
        "combine": pose.combine,
        "segments": pose.segments,
        "mpam_model": mpam_name,
        "tip_force_n": None if force is None else force.tolist(),
        "tip_mm": _mm(pose.tip_m),
        "catheter_tip_mm": None if pose.catheter_tip_m is None else _mm(pose.catheter_tip_m),
        "tangent": pose.tangent.tolist(),
        "deflection_mm": float(pose.deflection_m) / MM,
        "radial_mm": float(np.hypot(*pose.tip_m[:2])) / MM,
        "converged": bool(pose.converged),
        "residual": residual,
        "at_geometric_limit": bool(pose.at_limit),
        "equivalent_force_n": float(pose.equivalent_force_n),
        "backbone_length_mm": length / MM,
        "bending_plane": {"l": float(pose.bending_plane[0]), "m": float(pose.bending_plane[1]),
                          "angle_to_j_deg": None if np.isnan(angle) else float(np.degrees(angle))},
        "backbone_mm": _mm(pose.backbone_m),
        "muscle_polylines_mm": {name: _mm(pose.muscles_m[k])
                                for k, name in enumerate(MUSCLE_NAMES)},
        "muscles": muscles,
    }
    how = (f"Cosserat rod ({pose.method}), {pose.segments} segments, MPAM law {mpam_name}"
           if pose.model == "rod" else
           f"paper scheme ({pose.method}), {pose.segments} segments, MPAM model {mpam_name}, "
           f"combine {pose.combine}")
    rows = [("pressures (kPa)", "  ".join(f"{n}={v:g}" for n, v in zip(MUSCLE_NAMES, p_kpa,
                                                                          strict=True))),
            ("model", how),
            ("tip (mm)", "  ".join(f"{v:8.3f}" for v in data["tip_mm"]))]
    if data["catheter_tip_mm"] is not None:
        rows.append(("catheter tip (mm)", "  ".join(f"{v:8.3f}"
                                                    for v in data["catheter_tip_mm"])))
    if force is not None:
        rows.append(("tip force (N)", "  ".join(f"{v:g}" for v in force)))
    rows += [("deflection (mm)", f"{data['deflection_mm']:.3f}"),
             ("from the axis (mm)", f"{data['radial_mm']:.3f}"),
             ("backbone length (mm)", f"{data['backbone_length_mm']:.3f}"),
             ("equivalent force (N)", f"{data['equivalent_force_n']:.4f}"
              + ("  at the geometric limit" if pose.at_limit else "")),
             ("bending plane l, m", f"{data['bending_plane']['l']:.3f}, "
                                    f"{data['bending_plane']['m']:.3f}"),
             ("plane angle to j (deg)", "-" if np.isnan(angle) else f"{np.degrees(angle):.2f}"),
             ("converged", ("yes" if pose.converged else "NO") + f" (residual {residual:.2g})")]
    text = format_table(rows)
    text += "\n\nmuscle  P (kPa)  force (N)  fibre (mm)  MPAM length (mm)\n"
    text += "\n".join(f"{n:>6} {m['pressure_kpa']:8g} {m['force_n']:10.4f} "
                      f"{m['fibre_length_mm']:11.4f} {m['mpam_length_mm']:17.4f}"
                      for n, m in muscles.items())
    for name, m in muscles.items():
        if "iterations" not in m:
            continue
        text += (f"\n\nMPAM {name} at {m['pressure_kpa']:g} kPa (equilibrium iterations, "
                 "Table 1)\n")
        text += f"{'F (N)':>9} {'Delta (mm)':>11} {'delta_e (mm)':>13} {'F* (N)':>9}\n"
        for it in m["iterations"]:
            text += (f"{it['force_n']:9.4f} {it['contraction_mm']:11.4f} "
                     f"{it['deflection_mm']:13.4f} {it['force_star_n']:9.4f}\n")
        text = text.rstrip("\n")
    if args.plot:
        from ..kinematics.plot import plot_pose

        out = plot_pose(design, pose, args.plot)
        data["plot"] = str(out)
        text += f"\n\nplot written to {out}"
    return Output(data, text)


def _tip_force(args: argparse.Namespace) -> Output:
    from ..kinematics.contact import blocked_tip_force
    from ..kinematics.rod import solve_rod

    design = load_design_arg(args)
    p_kpa = _pressures_arg(args, design)
    p = [v * KPA for v in p_kpa]
    res = blocked_tip_force(design, p, mpam_model=args.mpam_model)
    data = {
        "model": "rod",
        "pressures_kpa": dict(zip(MUSCLE_NAMES, p_kpa, strict=True)),
        "mpam_model": args.mpam_model or design.muscle.law,
        "blocked_tip_force_n": res.blocked_force_n,
        "blocked_tip_force_vector_n": res.blocked_force_vector_n.tolist(),
        "tip_stiffness_n_per_mm": res.stiffness_n_per_m * MM,
        "free_catheter_tip_mm": _mm(res.free.catheter_tip_m),
        "free_tip_mm": _mm(res.free.tip_m),
        "blocked_catheter_tip_mm": _mm(res.blocked.catheter_tip_m),
        "blocked_muscle_forces_n": dict(zip(MUSCLE_NAMES, res.blocked.forces_n.tolist(),
                                            strict=True)),
        "converged": res.converged,
    }
    rows = [("pressures (kPa)", "  ".join(f"{n}={v:g}" for n, v in zip(MUSCLE_NAMES, p_kpa,
                                                                          strict=True))),
            ("blocked tip force (N)", f"{res.blocked_force_n:.4f}  (holds the catheter tip "
                                      "on the axis)"),
            ("tip stiffness (N/mm)", f"{data['tip_stiffness_n_per_mm']:.5f}"),
            ("free catheter tip (mm)", "  ".join(f"{v:8.3f}"
                                                 for v in data["free_catheter_tip_mm"])),
            ("converged", "yes" if res.converged else "NO")]
    force = _tip_force_arg(args)
    if force is not None:
        pose = solve_rod(design, p, tip_force_n=force, mpam_model=args.mpam_model)
        data["under_tip_force"] = {"tip_force_n": force.tolist(),
                                   "tip_mm": _mm(pose.tip_m),
                                   "catheter_tip_mm": _mm(pose.catheter_tip_m),
                                   "muscle_forces_n": dict(zip(MUSCLE_NAMES,
                                                               pose.forces_n.tolist(),
                                                               strict=True)),
                                   "converged": bool(pose.converged)}
        rows.append((f"catheter tip under {np.round(force, 4).tolist()} N (mm)",
                     "  ".join(f"{v:8.3f}" for v in data["under_tip_force"]["catheter_tip_mm"])))
    return Output(data, format_table(rows))


def _workspace(args: argparse.Namespace) -> Output:
    from ..kinematics import workspace
    from ..kinematics.equilibrium import default_model_name

    design = load_design_arg(args)
    method, combine = _paper_options(args)
    if args.model == "rod":
        from ..kinematics.models import get_backbone_model
        from ..kinematics.workspace import model_workspace

        ws = model_workspace(design, get_backbone_model("rod"), samples=args.samples)
    else:
        ws = workspace(design, samples=args.samples, method=method, combine=combine)
    pairs = ("RG", "GB", "BR")
    data = {
        "A_mm": dict(zip(MUSCLE_NAMES, _mm(ws.A_m), strict=True)),
        "directions_deg": dict(zip(MUSCLE_NAMES, np.degrees(ws.directions_rad).tolist(),
                                   strict=True)),
        "hexagon_mm": _mm(ws.hexagon_m),
        "max_deflection_mm": ws.max_deflection_m / MM,
        "max_radial_mm": ws.max_radial_m / MM,
        "pair_corners_mm": dict(zip(pairs, _mm(ws.pair_corners_m), strict=True)),
        "max_pressure_kpa": design.max_pressure / KPA,
        "samples_per_axis": args.samples,
        "pressure_pairs": int(ws.pressures_pa.shape[0]),
        "model": args.model,
        "method": method if args.model == "paper" else "fast",
        "combine": ws.combine,
        "mpam_model": default_model_name(design) if args.model == "paper" else design.muscle.law,
        "converged": ws.converged,
        "pairs_at_geometric_limit": ws.at_limit,
    }
    rows = [(f"A_{n} (mm)", f"{a:.3f}  along {d:.1f} deg")
            for n, a, d in zip(MUSCLE_NAMES, data["A_mm"].values(),
                               data["directions_deg"].values(), strict=True)]
    rows += [("largest deflection (mm)", f"{data['max_deflection_mm']:.3f}"),
             ("largest distance from axis (mm)", f"{data['max_radial_mm']:.3f}"),
             ("pressure pairs sampled", str(data["pressure_pairs"])),
             ("pairs combined by", ws.combine)]
    rows += [(f"hexagon vertex {i + 1} (mm)", f"{x:8.3f} {y:8.3f}")
             for i, (x, y) in enumerate(data["hexagon_mm"])]
    rows += [(f"model tip, {p} at max (mm)", f"{x:8.3f} {y:8.3f}")
             for p, (x, y) in data["pair_corners_mm"].items()]
    text = format_table(rows)
    if args.plot:
        from ..kinematics.plot import plot_workspace

        out = plot_workspace(design, ws, args.plot)
        data["plot"] = str(out)
        text += f"\n\nplot written to {out}"
    return Output(data, text)


_COMBINE_HELP = ("with --model paper: how two or three pressurised muscles combine: "
                 "resultant moment on an "
                 "inextensible backbone (moment, default) or the paper's steps 1-7 of section 4 "
                 "(paper; does not keep the backbone's length)")


def _rod_args(p) -> None:
    p.add_argument("--tip-force-n", nargs=3, type=float, metavar=("FX", "FY", "FZ"),
                   default=None, help="external force on the catheter tip in N, base frame "
                                      "(rod model)")
    p.add_argument("--mpam-model", default=None, metavar="NAME",
                   help="MPAM load law of the rod's tendons (default: the design's law)")


def register(sub) -> None:
    from ..kinematics.pose import COMBINE_METHODS, POSE_METHODS

    p = add_command(sub, "fk", _fk,
                    "forward kinematics: tip and backbone pose for muscle pressures")
    p.add_argument("--pressure-kpa", action="append", metavar="NAME=KPA",
                   help="pressure of one muscle (R, G or B) in kPa; repeat for more muscles")
    add_model_arg(p)
    _rod_args(p)
    p.add_argument("--method", choices=POSE_METHODS, default=None,
                   help="with --model paper: segment solver, closed form (fast, default), "
                        "SLSQP as in the paper (optimization), or eq. (11)-(13) as printed "
                        "(four-bar)")
    p.add_argument("--combine", choices=COMBINE_METHODS, default=None,
                   help=_COMBINE_HELP)
    p.add_argument("--segments", type=int, default=None,
                   help="number of backbone segments (default: the design's, 15)")
    p.add_argument("--plot", metavar="FILE.png", default=None, type=plot_file,
                   help="draw the pose in two views (like Fig. 15-18)")
    t = add_command(sub, "tip-force", _tip_force,
                    "rod model: blocked lateral tip force, tip stiffness, pose under a tip "
                    "force (section 5.3)")
    t.add_argument("--pressure-kpa", action="append", metavar="NAME=KPA",
                   help="pressure of one muscle (R, G or B) in kPa; repeat for more muscles")
    _rod_args(t)
    w = add_command(sub, "workspace", _workspace,
                    "tip workspace over the pressure range: hexagon, A_i, largest deflection")
    add_model_arg(w)
    w.add_argument("--samples", type=int, default=58,
                   help="pressures per axis for each pair of muscles (58: 10,092 pairs)")
    w.add_argument("--method", choices=POSE_METHODS, default=None,
                   help="with --model paper: segment solver (see softcath fk --help)")
    w.add_argument("--combine", choices=COMBINE_METHODS, default=None,
                   help=_COMBINE_HELP)
    w.add_argument("--plot", metavar="FILE.png", default=None, type=plot_file,
                   help="draw Fig. 20 (deflection vs pressure) and Fig. 21 (workspace)")
