"""``softcath calibrate``, ``sweep`` and ``reproduce``: fit, explore and check against the paper.

Units at this edge: mm, kPa, N, MPa and degrees, named in every flag and
field; the library works in SI.
"""

from __future__ import annotations

import math
import sys

from ..errors import InputError
from ..units import MS
from ._common import (
    Output,
    add_command,
    add_model_arg,
    format_columns,
    format_table,
    load_design_arg,
    plot_file,
)

__all__ = ["register"]


def register(sub) -> None:
    p = add_command(sub, "calibrate", _calibrate,
                    "fit the model's uncertain parameters to measured data (least squares, "
                    "confidence intervals) and write a calibrated design")
    p.add_argument("--data", metavar="FILE", action="append", required=True,
                   help="measurements: CSV (pressure_kpa,contraction_mm[,force_n][,length_mm] "
                        "or pressure_r_kpa,pressure_g_kpa,pressure_b_kpa,tip_x_mm,tip_y_mm"
                        "[,tip_z_mm]), JSON tips with pressures_kpa, a recording (.db, "
                        ".sqlite): its closed-loop session's measured tips, or with --tips "
                        "the tips measured apart, or stated figures (.toml); the shipped "
                        "examples by name: paper-figures, bench-synthetic; repeat for "
                        "several files")
    p.add_argument("--tips", metavar="FILE", default=None,
                   help="measured tips (JSON or CSV with time_s) joined by time with a "
                        "recording's measured pressures")
    p.add_argument("--session", type=int, default=None,
                   help="session of the recording (default: the latest)")
    p.add_argument("--steady-kpa", type=float, default=5.0,
                   help="a recorded step's measured tip is fitted when no pressure moved more "
                        "than this in the --steady-ms before it (default 5 kPa)")
    p.add_argument("--steady-ms", type=float, default=100.0,
                   help="the window of --steady-kpa, ms (default 100: the camera's frame is "
                        "a frame or two older than the step)")
    p.add_argument("--fit", metavar="NAMES", default=None,
                   help="comma-separated parameters: E, E_nyl, gap, kappa, mu, phi, theta0, a, "
                        "EI, angle_R, angle_G, angle_B (default: what the data can identify: "
                        "E,gap for MPAM data (plus kappa for loaded rows with the improved "
                        "model), a,EI for tips, E,a,EI for stated figures)")
    p.add_argument("--model", default=None,
                   help="MPAM model (default: the design's law)")
    p.add_argument("--bounds", choices=("fit", "physical"), default=None,
                   help="keep fitted values in wide limits (fit) or in the paper device's "
                        "physical bounds (physical; the default for stated figures)")
    p.add_argument("--out", metavar="FILE.toml", default=None,
                   help="write the calibrated design here")
    p.add_argument("--plot", metavar="FILE.png", default=None, type=plot_file,
                   help="draw measurements and the model before and after")
    p.add_argument("--max-evaluations", type=int, default=200,
                   help="cap on model evaluations of the solver (default 200)")

    p = add_command(sub, "sweep", _sweep,
                    "evaluate the model over a grid or a random sample of design parameters x "
                    "pressures: workspace, largest deflection and tip force per design")
    p.add_argument("--grid", metavar="NAME=SPEC", action="append", default=[],
                   help="a parameter on a grid: NAME=LO:HI:COUNT or NAME=V1,V2,... in the unit "
                        "its name says (braid_angle_deg=25:45:5); repeat for a product")
    p.add_argument("--random", metavar="NAME=LO:HI", action="append", default=[],
                   help="a parameter sampled in [LO, HI] (Latin hypercube, --samples designs)")
    p.add_argument("--samples", type=int, default=None,
                   help="number of random designs (with --random)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--pressures", type=int, default=100,
                   help="pressure levels per design, 0 .. max pressure (default 100)")
    add_model_arg(p)
    p.add_argument("--mpam-model", default=None, metavar="NAME",
                   help="MPAM model (default: the design's law)")
    p.add_argument("--out", metavar="FILE", default=None,
                   help="write the designs and figures: .parquet or .sqlite")
    p.add_argument("--curves", action="store_true",
                   help="also write each design's deflection-vs-pressure curve")
    p.add_argument("--workers", type=int, default=None,
                   help="local processes (default: the machine's cores)")
    p.add_argument("--scheduler", metavar="tcp://HOST:PORT", default=None,
                   help="run on this Dask cluster instead of locally")
    p.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    p.add_argument("--list-parameters", action="store_true",
                   help="list the parameters a sweep can vary and exit")

    p = add_command(sub, "reproduce", _reproduce,
                    "rebuild the paper's figures and numbers from the model: PNG files and "
                    "one HTML page with paper, softcath and the difference", needs=("plot",))
    p.add_argument("--out", metavar="DIR", required=True, help="folder for the report")
    p.add_argument("--quick", action="store_true",
                   help="coarser grids and fewer trace points (for a first look)")
    p.add_argument("--model", default=None,
                   help="MPAM model of the kinematics (default: the paper's improved model)")


# --------------------------------------------------------------------------- calibrate

def _default_fit(datasets, design, model) -> str:
    """What the data can identify, for the law the fit uses.

    Bench data: the bladder modulus and the gap; the frustum growth kappa only
    when rows carry a load and the law has it (the section 3.1 model). Tips: a
    and EI; a closed-loop session whose dwells use every muscle also the three
    muscle angles (held at several places across the workspace, it sees each
    muscle's direction). Stated figures: E, a and EI when some figure involves
    the end-effector, else E and the gap.
    """
    import numpy as np

    from ..calibrate import MuscleTable, SessionTable

    law = design.muscle.law if model is None else model
    kinds = {d.kind for d in datasets}
    names = []
    if "figures" in kinds:
        kinematic = any(getattr(d, "kinematic", False) for d in datasets)
        return "E,a,EI" if kinematic else "E,gap"
    if "muscle" in kinds:
        names += ["E", "gap"]
        if law == "improved" and any(isinstance(d, MuscleTable) and np.any(d.force > 0)
                                     for d in datasets):
            names.append("kappa")
    if "tips" in kinds:
        names += ["a", "EI"]
        sessions = [d for d in datasets if isinstance(d, SessionTable)]
        if sessions and all(np.sum(np.vstack([d.pressures for d in sessions])[:, k] > 0) >= 2
                            for k in range(3)):
            names += ["angle_R", "angle_G", "angle_B"]
    return ",".join(names)


def _estimate_data(e) -> dict:
    return {"name": e.name, "unit": e.unit, "start": e.start, "value": e.value,
            "ci_low": e.ci_low, "ci_high": e.ci_high, "fitted_quantity": e.fitted_quantity,
            "fitted_unit": e.fitted_unit, "fitted_value": e.fitted_value,
            "fitted_std_error": e.fitted_std_error, "at_bound": e.at_bound}


def _summary_data(s) -> dict:
    return {"source": s.source, "kind": s.kind, "rows": s.rows, "rms_mm": s.rms_mm,
            "max_mm": s.max_mm, "unit": s.unit}


def _calibrate(args) -> Output:
    from ..calibrate import calibrate, check_output_path, load_data, write_calibrated_design
    from ..calibrate.fit import CONFIDENCE

    design = load_design_arg(args)
    if args.out:
        check_output_path(args.out)
    if args.plot:
        check_output_path(args.plot)
    if args.max_evaluations < 1:
        raise InputError(f"--max-evaluations must be >= 1, got {args.max_evaluations}")
    if args.tips and len(args.data) != 1:
        raise InputError("--tips goes with exactly one --data recording")
    datasets = [load_data(path, tips=args.tips, session=args.session,
                          steady_kpa=args.steady_kpa, steady_s=args.steady_ms * MS)
                for path in args.data]
    fit = args.fit if args.fit is not None else _default_fit(datasets, design, args.model)
    bounds = args.bounds or ("physical" if any(d.kind == "figures" for d in datasets)
                             else "fit")
    res = calibrate(design, datasets, fit, model=args.model,
                    max_evaluations=args.max_evaluations, bounds=bounds)
    data = {
        "model": res.model,
        "bounds": bounds,
        "fit": [e.name for e in res.parameters],
        "confidence": CONFIDENCE,
        "parameters": [_estimate_data(e) for e in res.parameters],
        "before": [_summary_data(s) for s in res.before],
        "after": [_summary_data(s) for s in res.after],
        "rms_before_mm": res.rms_before_mm,
        "rms_after_mm": res.rms_after_mm,
        "sigma_mm": res.sigma_mm,
        "residuals": res.residual_count,
        "dof": res.dof,
        "converged": res.converged,
        "message": res.message,
        "iterations": res.iterations,
        "evaluations": res.evaluations,
        "identifiable": res.identifiable,
        "correlation": res.correlation,
        "kinematics_converged": res.kinematics_converged,
        "warnings": list(res.warnings),
        "elapsed_s": res.elapsed_s,
    }
    sessions = [d for d in datasets if hasattr(d, "counts")]
    if sessions:
        data["sessions"] = [d.counts() for d in sessions]
    if args.out:
        write_calibrated_design(res, args.out, list(args.data))
        data["out"] = args.out
    if args.plot:
        from ..calibrate.plot import plot_calibration

        plot_calibration(res, datasets, args.plot)
        data["plot"] = args.plot
    lines = [f"{'parameter':<26} {'start':>12} {'fitted':>12}   "
             f"{int(CONFIDENCE * 100)} % interval"]
    for e in res.parameters:
        unit = f" {e.unit}" if e.unit else ""
        lines.append(f"{e.name:<26} {e.start:>12.6g} {e.value:>12.6g}   "
                     f"[{e.ci_low:.6g}, {e.ci_high:.6g}]{unit}"
                     + ("  (at a bound)" if e.at_bound else ""))
    lines.append("")
    lines.append(f"{'data':<40} {'rows':>5} {'RMS before':>11} {'RMS after':>10} "
                 f"{'max after':>10}  unit")
    for b, a in zip(res.before, res.after, strict=True):
        lines.append(f"{b.source[-40:]:<40} {b.rows:>5} {b.rms_mm:>11.4g} {a.rms_mm:>10.4g} "
                     f"{a.max_mm:>10.4g}  {a.unit}")
    for d in sessions:
        lines.append(f"{d.source[-40:]:<40} {d.describe()}")
    lines.append("")
    lines.append(format_table([
        ("model", res.model),
        ("converged", f"{'yes' if res.converged else 'NO'} ({res.iterations} iterations, "
                      f"{res.evaluations} evaluations): {res.message}"),
        (("noise estimate (mm)", f"{res.sigma_mm:.4g} ({res.dof} degrees of freedom)")
         if math.isfinite(res.sigma_mm) else
         ("intervals", "from the stated sigmas (residuals in sigmas)")),
    ]))
    for w in res.warnings:
        lines.append(f"warning: {w}")
    if args.out:
        lines.append(f"calibrated design written to {args.out}")
    if args.plot:
        lines.append(f"plot written to {args.plot}")
    return Output(data, "\n".join(lines))


# --------------------------------------------------------------------------- sweep

def _sweep(args) -> Output:
    from ..sweep import (
        ProgressBar,
        build_designs,
        list_parameters,
        parse_grid,
        parse_random,
        run_sweep,
        write_sweep,
    )

    if args.list_parameters:
        rows = list_parameters()
        data = {"parameters": rows}
        width = max(len(r["name"]) for r in rows)
        text = "\n".join(f"{r['name']:<{width}}  {r['unit'] or '-':<7} {r['doc']}"
                         for r in rows)
        return Output(data, text)
    design = load_design_arg(args)
    grid = [parse_grid(s) for s in args.grid]
    rand = [parse_random(s) for s in args.random]
    if rand and args.samples is None:
        raise InputError("--random needs --samples N (how many designs to draw)")
    if args.samples is not None and not rand:
        raise InputError("--samples goes with --random NAME=LO:HI")
    if args.out:
        from ..sweep.output import check_sweep_output

        check_sweep_output(args.out)
    if args.scheduler:
        from ..extras import require

        require("sweep", "dask", "distributed", what="--scheduler")
    space = build_designs(design, grid, rand, samples=args.samples, seed=args.seed)
    progress = None if args.no_progress else ProgressBar(len(space.designs), sys.stderr)
    res = run_sweep(space, pressures=args.pressures, model=args.mpam_model,
                    workers=args.workers, scheduler=args.scheduler, progress=progress,
                    curves=args.curves, backbone=args.model)
    data = {
        "designs": len(space.designs),
        "pressures": int(res.pressures_pa.size),
        "parameters": list(space.names),
        "model": res.backbone,
        "mpam_model": res.model,
        "runner": res.runner,
        "workers": res.workers,
        "elapsed_s": res.elapsed_s,
        "designs_per_s": len(space.designs) / res.elapsed_s if res.elapsed_s > 0 else None,
        "not_converged": int((~res.table["converged"]).sum()),
        "best": res.best(),
        "ranges": res.ranges(),
    }
    if args.out:
        write_sweep(res, args.out)
        data["out"] = args.out
    lines = [format_table([
        ("designs x pressures", f"{len(space.designs)} x {res.pressures_pa.size}"),
        ("varied", ", ".join(space.names) or "(nothing: the base design)"),
        ("model", f"{res.backbone} (MPAM law {res.model})"),
        ("ran", f"{res.runner}, {res.workers} worker(s), {res.elapsed_s:.2f} s"),
        ("not converged", str(data["not_converged"])),
    ]), ""]
    lines.append(f"{'figure':<28} {'min':>10} {'max':>10}")
    for k, (lo, hi) in data["ranges"].items():
        lines.append(f"{k:<28} {lo:>10.4g} {hi:>10.4g}")
    lines.append("")
    for k, row in data["best"].items():
        vals = ", ".join(f"{n}={row[n]:.4g}" for n in space.names)
        lines.append(f"largest {k}: {row[k]:.4g} ({vals or 'base design'})")
    if args.out:
        lines.append(f"written to {args.out}")
    return Output(data, "\n".join(lines))


# --------------------------------------------------------------------------- reproduce

def _reproduce(args) -> Output:
    from ..design import PAPER_PROTOTYPE, PAPER_SCHEME
    from ..report import build_report

    # Without --design: the paper's scheme with its own values (Table 1 and the
    # rest of sections 3-5), and the physical preset on the guided rod beside it.
    given = getattr(args, "design", None) is not None
    design = load_design_arg(args) if given else PAPER_SCHEME
    rep = build_report(design, args.out, quick=args.quick, model=args.model,
                       progress=lambda msg: sys.stderr.write(f"reproduce: {msg}\n"),
                       rod_design=design if given else PAPER_PROTOTYPE)
    data = {
        "out": str(rep.out_dir),
        "html": str(rep.html_path),
        "figures": [str(f) for f in rep.figures],
        "comparisons": [c.as_dict() for c in rep.comparisons],
        "timings": [t.as_dict() for t in rep.timings],
        "elapsed_s": rep.elapsed_s,
        "quick": rep.quick,
        "held_out": [{"key": r.key, "what": r.what, "unit": r.unit, "paper": r.paper,
                      "source": r.source, "fitted": r.fitted, "rod": r.rod,
                      "rod_error": r.error("rod"), "paper_scheme": r.paper_scheme,
                      "paper_scheme_error": r.error("paper")} for r in rep.held_out],
    }
    rows = []
    for c in rep.comparisons:
        paper = "-" if c.paper is None else f"{c.paper:.4g}"
        ours = "-" if c.softcath is None or not math.isfinite(c.softcath) else \
            f"{c.softcath:.4g}"
        diff = "-" if c.difference is None else f"{c.difference:+.3g}"
        rows.append((c.label, c.unit or "-", paper, ours, diff, c.source))
    # The long labels wrap at word boundaries rather than being cut mid-word.
    lines = [format_columns(("what", "unit", "paper", "softcath", "diff", "source"), rows,
                            right=(2, 3, 4), wrap={0: 44, 5: 30}), ""]
    lines.append(format_columns(
        ("solve time of", "paper (s)", "softcath (s)", "faster by"),
        [(t.label, f"{t.paper_s:g}", f"{t.softcath_s:.3g}", f"{t.speedup:.3g}x")
         for t in rep.timings], right=(1, 2, 3), wrap={0: 44}))
    from ..report.heldout import format_held_out

    lines += ["", format_held_out(rep.held_out), ""]
    lines.append(f"report written to {rep.html_path} ({len(rep.figures)} figures, "
                 f"{rep.elapsed_s:.1f} s)")
    return Output(data, "\n".join(lines))
