"""``softcath vision calibrate|reconstruct|compare|render``: stereo measurement of the pose.

Files and flags speak mm, kPa and pixels (the unit is in every name); the
library underneath is SI. See docs/vision.md for a walk-through.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from ..design import MUSCLE_NAMES
from ..errors import InputError
from ..units import KPA, MM
from ._common import (
    Output,
    add_command,
    format_table,
    load_design_arg,
    parse_named_values,
    plot_file,
)

__all__ = ["register"]


def _mm(a) -> list:
    return (np.asarray(a, dtype=float) / MM).tolist()


def _parse_board(text: str) -> tuple[int, int]:
    cols, sep, rows = text.lower().partition("x")
    try:
        c, r = int(cols), int(rows)
    except ValueError:
        raise InputError(f"--board expects COLSxROWS inner corners such as 9x6, got {text!r}"
                         ) from None
    if not sep or c < 2 or r < 2:
        raise InputError(f"--board expects COLSxROWS inner corners (each >= 2), got {text!r}")
    return c, r


def _parse_triple(text: str, flag: str, unit: str) -> np.ndarray:
    parts = [p for p in text.replace(" ", "").split(",") if p]
    try:
        vals = np.array([float(p) for p in parts])
    except ValueError:
        raise InputError(f"{flag} expects three numbers of {unit} as X,Y,Z, got {text!r}"
                         ) from None
    if vals.shape != (3,) or not np.all(np.isfinite(vals)):
        raise InputError(f"{flag} expects three finite numbers of {unit} as X,Y,Z, got "
                         f"{text!r}")
    return vals


def _pressures(args, design) -> tuple[dict[str, float], np.ndarray]:
    # the design's working range: nothing above its maximum is modelled as if allowed
    named = parse_named_values(args.pressure_kpa, "--pressure-kpa", "kPa",
                               limits=(0.0, design.max_pressure / KPA))
    kpa = {n: named.get(n, 0.0) for n in MUSCLE_NAMES}
    return kpa, np.array([kpa[n] for n in MUSCLE_NAMES]) * KPA


def _positive(value: float, flag: str, unit: str) -> float:
    if not (np.isfinite(value) and value > 0):
        raise InputError(f"{flag} must be a positive number of {unit}, got {value:g}")
    return value


# ---------------------------------------------------------------- calibrate

def _calibrate(args: argparse.Namespace) -> Output:
    from ..vision.calibrate import calibrate_dirs
    from ..vision.camera import rig_to_dict, save_cameras

    pattern = _parse_board(args.board)
    square = _positive(args.square_mm, "--square-mm", "mm") * MM
    offset = _parse_triple(args.base_offset_mm, "--base-offset-mm", "mm") * MM
    res = calibrate_dirs(args.left, args.right, pattern, square, base_pair=args.base_pair,
                         base_offset=offset, fix_k3=not args.free_k3)
    data = rig_to_dict(res.rig)
    if args.out:
        save_cameras(res.rig, args.out)
    rows = [("pairs", len(res.pairs)),
            ("board (inner corners)", f"{pattern[0]}x{pattern[1]}, squares {args.square_mm:g} mm"),
            ("RMS reprojection left (px)", res.rms_left_px),
            ("RMS reprojection right (px)", res.rms_right_px),
            ("RMS reprojection stereo (px)", res.rms_stereo_px),
            ("worst pair (px)", f"{res.per_pair_px.max():.3g} "
                                f"({res.pairs[int(np.argmax(res.per_pair_px.max(axis=1)))]})"),
            ("base frame from", f"{res.pairs[res.base_pair]} (board RMS "
                                f"{res.base_rms_px:.3g} px)"),
            ("baseline (mm)", res.rig.baseline / MM)]
    for cam in (res.rig.left, res.rig.right):
        rows.append((f"{cam.name}: fx, fy (px)", f"{cam.K[0, 0]:.2f}, {cam.K[1, 1]:.2f}"))
        rows.append((f"{cam.name}: centre in base frame (mm)",
                     "  ".join(f"{v:.2f}" for v in cam.center / MM)))
    if args.out:
        rows.append(("written", args.out))
    return Output(data, format_table(rows))


# -------------------------------------------------------------- reconstruct

def _settings(args):
    from ..vision.reconstruct import ReconstructSettings

    spacing = _positive(args.spacing_mm, "--spacing-mm", "mm") * MM
    epi = _positive(args.max_epipolar_px, "--max-epipolar-px", "px")
    return ReconstructSettings(spacing=spacing, max_epipolar_px=epi)


def _reconstruction_data(rec) -> dict:
    return {
        "tip_mm": _mm(rec.tip_m),
        "backbone_mm": _mm(rec.backbone_m),
        "reprojection_error_px": rec.reprojection_error_px,
        "tip_reprojection_error_px": rec.tip_reprojection_error_px,
        "tip_epipolar_error_px": rec.tip_epipolar_error_px,
        "matched_fraction": rec.matched_fraction,
        "length_mm": rec.length_m / MM,
        "tip_deflection_mm": rec.tip_deflection_m / MM,
        "bending_plane_deg": float(np.degrees(rec.bending_plane_rad)),
        "marker_px": {"left": rec.left.marker_px.tolist(), "right": rec.right.marker_px.tolist()},
        "converged": rec.converged,
        "iterations": rec.iterations,
        "elapsed_s": rec.elapsed_s,
    }


def _reconstruct_common(args):
    from ..vision.camera import load_cameras
    from ..vision.reconstruct import load_image, reconstruct_pair

    rig = load_cameras(args.cameras)
    left = load_image(args.left, "left")
    right = load_image(args.right, "right")
    rec = reconstruct_pair(rig, left, right, _settings(args))
    if args.overlay:
        import cv2

        from ..vision.reconstruct import draw_overlay

        Path(args.overlay).parent.mkdir(parents=True, exist_ok=True)
        cv2.imwrite(args.overlay, draw_overlay(rig, rec, left, right))
    return rig, rec


def _reconstruct(args: argparse.Namespace) -> Output:
    _, rec = _reconstruct_common(args)
    data = _reconstruction_data(rec)
    rows = [("tip (mm)", "  ".join(f"{v:8.3f}" for v in data["tip_mm"])),
            ("tip from the axis (mm)", data["tip_deflection_mm"]),
            ("bending plane from +x (deg)", data["bending_plane_deg"]),
            ("backbone length (mm)", data["length_mm"]),
            ("backbone points", len(data["backbone_mm"])),
            ("reprojection RMS (px)", data["reprojection_error_px"]),
            ("tip epipolar error (px)", data["tip_epipolar_error_px"]),
            ("seen by both cameras", f"{rec.matched_fraction:.0%} of the traced tube"),
            ("time (s)", data["elapsed_s"])]
    if args.overlay:
        rows.append(("overlay written", args.overlay))
    text = format_table(rows) + "\n\nbackbone (mm), base to tip:\n" + "\n".join(
        f"  {x:8.3f} {y:8.3f} {z:8.3f}" for x, y, z in data["backbone_mm"])
    return Output(data, text)


# ------------------------------------------------------------------ compare

def _compare(args: argparse.Namespace) -> Output:
    from ..vision.compare import compare_pose, plot_comparison

    design = load_design_arg(args)
    kpa, pa = _pressures(args, design)
    _, rec = _reconstruct_common(args)
    comp = compare_pose(design, pa, rec, method=args.method)
    data = {
        "pressures_kpa": kpa,
        "tip_error_mm": comp.tip_error_m / MM,
        "max_error_mm": comp.max_error_m / MM,
        "rms_error_mm": comp.rms_error_m / MM,
        "errors_mm": _mm(comp.errors_m),
        "measured": {"tip_mm": _mm(comp.measured_tip_m),
                     "backbone_mm": _mm(comp.measured_backbone_m),
                     "reprojection_error_px": rec.reprojection_error_px},
        "model": {"tip_mm": _mm(comp.model_tip_m), "backbone_mm": _mm(comp.model_backbone_m),
                  "method": args.method, "converged": comp.model_converged},
    }
    if args.plot:
        label = ", ".join(f"{n} {v:g} kPa" for n, v in kpa.items() if v) or "no pressure"
        plot_comparison(comp, args.plot, title=f"model against measurement: {label}")
        data["plot"] = args.plot
    rows = [("pressures (kPa)", "  ".join(f"{n}={v:g}" for n, v in kpa.items())),
            ("measured tip (mm)", "  ".join(f"{v:8.3f}" for v in data["measured"]["tip_mm"])),
            ("model tip (mm)", "  ".join(f"{v:8.3f}" for v in data["model"]["tip_mm"])),
            ("tip error (mm)", data["tip_error_mm"]),
            ("largest backbone error (mm)", data["max_error_mm"]),
            ("RMS backbone error (mm)", data["rms_error_mm"]),
            ("reprojection RMS (px)", rec.reprojection_error_px),
            ("model converged", comp.model_converged)]
    if args.plot:
        rows.append(("plot written", args.plot))
    return Output(data, format_table(rows))


# ------------------------------------------------------------------- render

def _render(args: argparse.Namespace) -> Output:
    import cv2

    from ..vision.camera import load_cameras, save_cameras, synthetic_rig
    from ..vision.geometry import constant_curvature_backbone
    from ..vision.render import (
        Board,
        Scene,
        base_board_pose,
        board_calibration_poses,
        degrade,
        render_board_view,
        render_view,
    )

    design = load_design_arg(args)
    out = Path(args.out)
    if args.noise_levels < 0 or args.blur_px < 0:
        raise InputError(f"--noise-levels ({args.noise_levels:g}) and --blur-px "
                         f"({args.blur_px:g}) must be >= 0")
    _positive(args.gain, "--gain", "(a factor)")
    rig = load_cameras(args.cameras) if args.cameras else synthetic_rig()
    out.mkdir(parents=True, exist_ok=True)
    written: dict[str, str] = {}
    truth: dict = {"units": "mm"}
    if args.arc_deg is not None:
        if args.pressure_kpa:
            raise InputError("give either --pressure-kpa or --arc-deg, not both")
        bend, plane = _parse_pair(args.arc_deg)
        backbone = constant_curvature_backbone(design.backbone_length, np.radians(bend),
                                               np.radians(plane), design.segments + 1)
        truth["arc_deg"] = {"bend": bend, "plane": plane}
    else:
        from ..kinematics import solve_pose

        kpa, pa = _pressures(args, design)
        pose = solve_pose(design, pa)
        backbone = pose.backbone_m
        truth["pressures_kpa"] = kpa
        truth["model_converged"] = bool(pose.converged)
    truth["backbone_mm"] = _mm(backbone)
    truth["tip_mm"] = _mm(backbone[-1])
    scene = Scene(gain=args.gain)
    for k, cam in enumerate((rig.left, rig.right)):
        img = render_view(cam, backbone, scene)
        img = degrade(img, noise_sigma=args.noise_levels, blur_sigma_px=args.blur_px,
                      seed=args.seed + k)
        path = out / f"{cam.name}.png"
        cv2.imwrite(str(path), img)
        written[cam.name] = str(path)
    (out / "truth.json").write_text(json.dumps(truth, indent=1) + "\n")
    written["truth"] = str(out / "truth.json")
    if not args.cameras:
        save_cameras(rig, out / "cameras.json")
        written["cameras"] = str(out / "cameras.json")
    if args.boards:
        if args.boards < 3:
            raise InputError(f"--boards needs at least 3 pairs for a calibration, got "
                             f"{args.boards}")
        board = Board(_parse_board(args.board),
                      _positive(args.square_mm, "--square-mm", "mm") * MM)
        poses = [base_board_pose(board)] + board_calibration_poses(rig, board, args.boards - 1,
                                                                   seed=args.seed)
        for side, cam in (("left", rig.left), ("right", rig.right)):
            folder = out / "boards" / side
            folder.mkdir(parents=True, exist_ok=True)
            for j, (R, t) in enumerate(poses):
                img = degrade(render_board_view(cam, board, R, t),
                              noise_sigma=args.noise_levels, blur_sigma_px=args.blur_px,
                              seed=args.seed + 100 * j + (side == "right"))
                cv2.imwrite(str(folder / f"{j:02d}.png"), img)
        written["boards"] = str(out / "boards")
        written["base_board"] = "00.png (the board in the base plane, centred on the base)"
    data = {"written": written, "tip_mm": truth["tip_mm"], "backbone_mm": truth["backbone_mm"]}
    rows = [(k, v) for k, v in written.items()]
    rows.append(("tip (mm)", "  ".join(f"{v:8.3f}" for v in truth["tip_mm"])))
    return Output(data, format_table(rows))


def _parse_pair(text: str) -> tuple[float, float]:
    parts = [p for p in text.replace(" ", "").split(",") if p]
    try:
        bend, plane = (float(p) for p in parts)
    except ValueError:
        raise InputError(f"--arc-deg expects BEND,PLANE in degrees, got {text!r}") from None
    if not (np.isfinite(bend) and np.isfinite(plane)) or not 0 <= bend <= 180:
        raise InputError(f"--arc-deg bend must be in [0, 180] deg, got {bend:g}")
    return bend, plane


# ------------------------------------------------------------------ register

def _image_flags(p) -> None:
    p.add_argument("--cameras", required=True, metavar="FILE",
                   help="camera file (JSON, mm) from 'softcath vision calibrate'")
    p.add_argument("--left", required=True, metavar="IMAGE", help="left camera's image")
    p.add_argument("--right", required=True, metavar="IMAGE", help="right camera's image")
    p.add_argument("--spacing-mm", type=float, default=1.0,
                   help="distance between returned backbone points (mm, default 1)")
    p.add_argument("--max-epipolar-px", type=float, default=4.0,
                   help="largest tip-marker distance from its epipolar line before the views "
                        "count as disagreeing (px, default 4)")
    p.add_argument("--overlay", metavar="PNG", default=None,
                   help="also write both images with what was found drawn on them")


def register(sub) -> None:
    group = sub.add_parser("vision", help="stereo cameras: calibrate, measure the pose, "
                                          "compare with the model",
                           description="Stereo measurement of the end-effector (paper, section "
                                       "4.1): calibration, reconstruction of the backbone and "
                                       "tip, model against measurement, synthetic images.")
    inner = group.add_subparsers(dest="vision_command", metavar="SUBCOMMAND")
    inner.required = True

    p = add_command(inner, "calibrate", _calibrate,
                    "calibrate two cameras from chessboard pairs; prints/writes the camera "
                    "file (mm)", design=False, needs=("vision",))
    p.add_argument("--left", required=True, metavar="DIR", help="folder of left images")
    p.add_argument("--right", required=True, metavar="DIR",
                   help="folder of right images (paired with the left ones in name order)")
    p.add_argument("--board", default="9x6", help="inner corners COLSxROWS (default 9x6)")
    p.add_argument("--square-mm", type=float, required=True, help="side of a square (mm)")
    p.add_argument("--base-pair", default="0",
                   help="the pair showing the board in the base plane: index in name order or "
                        "left file name (default 0)")
    p.add_argument("--base-offset-mm", default="0,0,0",
                   help="the end-effector's base relative to that board's centre, X,Y,Z in mm "
                        "along the base axes (default 0,0,0)")
    p.add_argument("--free-k3", action="store_true",
                   help="also fit the sixth-order radial distortion k3 (needs many views)")
    p.add_argument("--out", metavar="FILE", default=None, help="write the camera file here")

    p = add_command(inner, "reconstruct", _reconstruct,
                    "measure the backbone and tip (mm) from a left and a right image",
                    design=False, needs=("vision",))
    _image_flags(p)

    p = add_command(inner, "compare", _compare,
                    "measure the pose and compare it with the model at the given pressures",
                    needs=("vision",))
    _image_flags(p)
    p.add_argument("--pressure-kpa", action="append", metavar="NAME=KPA", default=[],
                   help="pressure of a muscle when the images were taken, e.g. R=689.4 "
                        "(repeat per muscle; others 0)")
    p.add_argument("--method", default="fast", choices=["fast", "optimization", "four-bar"],
                   help="forward-kinematics method (default fast)")
    p.add_argument("--plot", metavar="PNG", default=None, type=plot_file,
                   help="write the two backbones side by side (as Fig. 15-18)")

    p = add_command(inner, "render", _render,
                    "render a synthetic image pair of a known pose (and chessboards) for "
                    "trying the pipeline", needs=("vision",))
    p.add_argument("--out", required=True, metavar="DIR", help="folder to write into")
    p.add_argument("--pressure-kpa", action="append", metavar="NAME=KPA", default=[],
                   help="pose from the model at these pressures, e.g. R=689.4")
    p.add_argument("--arc-deg", metavar="BEND,PLANE", default=None,
                   help="a constant-curvature pose instead: total bend and bending plane "
                        "from +x (degrees)")
    p.add_argument("--cameras", metavar="FILE", default=None,
                   help="render through these cameras (default: the synthetic rig, also "
                        "written as cameras.json)")
    p.add_argument("--noise-levels", type=float, default=0.0,
                   help="sensor noise, standard deviation in 8-bit levels (default 0)")
    p.add_argument("--blur-px", type=float, default=0.0,
                   help="Gaussian blur, standard deviation in px (default 0)")
    p.add_argument("--gain", type=float, default=1.0, help="exposure factor (default 1)")
    p.add_argument("--seed", type=int, default=0, help="seed of the noise")
    p.add_argument("--boards", type=int, default=0,
                   help="also render this many chessboard pairs under DIR/boards (the first "
                        "lies in the base plane)")
    p.add_argument("--board", default="9x6", help="board inner corners (default 9x6)")
    p.add_argument("--square-mm", type=float, default=6.0, help="board squares (mm, default 6)")
