"""``softcath mpam contraction|curve|stiffness``: the MPAM models on the command line.

Units at this edge: lengths in mm, pressures in kPa, forces in N, angles in
degrees; every flag and JSON field names its unit. The library is SI.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import InputError, check_range
from ..paper import paper
from ..units import KPA, MM
from ._common import Output, add_command, format_table, load_design_arg, plot_file

__all__ = ["register"]


def register(sub) -> None:
    group = sub.add_parser("mpam", help="MPAM statics: contraction, curves, stiffness",
                           description="MPAM statics (paper, section 3): four models of "
                                       "one muscle, contraction for pressure and load.")
    inner = group.add_subparsers(dest="mpam_command", metavar="SUBCOMMAND")
    inner.required = True

    p = add_command(inner, "contraction", _contraction,
                    "contraction of one muscle at a pressure and an axial load")
    _muscle_flags(p)
    p.add_argument("--pressure-kpa", type=float, required=True, help="gauge pressure (kPa)")
    p.add_argument("--force-n", type=float, default=0.0, help="axial tensile load (N)")

    p = add_command(inner, "curve", _curve,
                    "contraction against pressure (paper Figs. 6-7); --plot compares models")
    _muscle_flags(p)
    p.add_argument("--from-kpa", type=float, default=0.0, help="first pressure (kPa)")
    p.add_argument("--to-kpa", type=float, default=None,
                   help="last pressure (kPa; default: the design's max pressure, 827)")
    p.add_argument("--points", type=int, default=84, help="number of pressures (2..100000)")
    p.add_argument("--force-n", type=float, default=0.0, help="axial tensile load (N)")
    p.add_argument("--plot", metavar="FILE.png", default=None, type=plot_file,
                   help="draw all four models (and the paper's points) to this PNG")

    p = add_command(inner, "stiffness", _stiffness,
                    "axial force against displacement at one pressure (paper Fig. 8)")
    _muscle_flags(p)
    p.add_argument("--pressure-kpa", type=float, default=758.0,
                   help="gauge pressure (kPa; Fig. 8: 758)")
    p.add_argument("--max-force-n", type=float, default=2.0,
                   help="largest load of the curve (N)")
    p.add_argument("--points", type=int, default=41, help="number of loads (2..10000)")
    p.add_argument("--plot", metavar="FILE.png", default=None, type=plot_file,
                   help="draw the force-displacement curve to this PNG")


def _muscle_flags(p) -> None:
    p.add_argument("--length-mm", type=float, default=None,
                   help="muscle length l_0 (mm; default: the design's, 45)")
    p.add_argument("--model", default=None,
                   help="improved, ideal, tondu, hocking or braid-energy (default: the "
                        "design's law: braid-energy for paper_prototype, improved for "
                        "paper_scheme)")


def _setup(args):
    from ..mpam import get_model

    design = load_design_arg(args)
    muscle = design.muscle
    if args.length_mm is not None:
        length = float(check_range("--length-mm", args.length_mm, "mm", 0.0, None,
                                   low_open=True))
        low = 2.0 * muscle.frustum_length / MM
        if length <= low:
            raise InputError(f"--length-mm = {length:.6g} mm is out of range; allowed "
                             f"({low:.6g}, inf) mm (more than twice the {low / 2:.6g} mm "
                             "end frustum)")
        muscle = muscle.replace(length=length * MM)
    return design, muscle, get_model(design.muscle.law if args.model is None else args.model)


def _pressure(design, flag: str, value: float) -> float:
    """A pressure flag (kPa) checked against the design's limit (as fk and the device); Pa."""
    return float(check_range(flag, value, "kPa", 0.0, design.max_pressure / KPA)) * KPA


def _force(flag: str, value: float) -> float:
    return float(check_range(flag, value, "N", 0.0, None))


def _count(flag: str, value: int, low: int, high: int) -> int:
    if not low <= value <= high:
        raise InputError(f"{flag} = {value} is out of range; allowed [{low}, {high}]")
    return value


def _contraction(args) -> Output:
    design, muscle, model = _setup(args)
    p = _pressure(design, "--pressure-kpa", args.pressure_kpa)
    f = _force("--force-n", args.force_n)
    st = model.state(muscle, p, f)
    data = {
        "model": model.name,
        "length_mm": muscle.length / MM,
        "pressure_kpa": p / KPA,
        "force_n": f,
        "contraction_mm": float(st.contraction_m) / MM,
        "final_length_mm": float(st.length_m) / MM,
        "contraction_percent": float(st.contraction_m) / muscle.length * 100.0,
        "braid_angle_deg": math.degrees(float(st.braid_angle_rad)),
        "phase": str(st.phase),
        "critical_pressure_kpa": float(st.critical_pressure_pa) / KPA,
        "contact_pressure_kpa": float(st.contact_pressure_pa) / KPA,
        "converged": st.converged,
        "iterations": st.iterations,
    }
    stretched = "; negative: the load stretches it" if data["contraction_mm"] < 0 else ""
    rows = [
        ("model", data["model"]),
        ("length", f"{data['length_mm']:.4g} mm"),
        ("pressure", f"{data['pressure_kpa']:.4g} kPa"),
        ("axial load", f"{f:.4g} N"),
        ("contraction", f"{data['contraction_mm']:.4f} mm ({data['contraction_percent']:.2f} %"
                        f"{stretched})"),
        ("final length", f"{data['final_length_mm']:.4f} mm"),
        ("braid angle", f"{data['braid_angle_deg']:.3f} deg"),
        *_phase_rows(data, tube=math.isfinite(float(st.contact_pressure_pa))),
    ]
    if math.isfinite(float(st.contact_pressure_pa)):
        rows.append(("contact pressure", f"{data['contact_pressure_kpa']:.4g} kPa"))
    rows.append(("converged", f"{st.converged} ({st.iterations} iterations)"))
    return Output(data, format_table(rows))


def _phase_rows(data: dict, tube: bool) -> list[tuple[str, str]]:
    """The phase and critical pressure, with what they mean for this kind of model.

    With a tube (the improved model) the phases are those of section 3.1:
    before and after the tube touches the braid, whatever the sign of the
    contraction; without one, the critical pressure is where the muscle stops
    lengthening under the load.
    """
    crit = data["critical_pressure_kpa"]
    if tube:
        touching = data["phase"] == "contraction"
        phase = data["phase"] + (" (tube pressed on the braid, eq. (5)-(7))" if touching
                                 else " (tube not yet at the braid, eq. (3)-(4))")
        note = ("the load alone has closed the tube-braid gap" if crit == 0 and
                data["force_n"] > 0 else "where the tube reaches the braid, eq. (4)")
    else:
        phase = data["phase"]
        note = "below it the muscle lengthens under this load"
    return [("phase", phase), ("critical pressure", f"{crit:.4g} kPa ({note})")]


def _curve(args) -> Output:
    from ..mpam import MODELS, get_model

    design, muscle, model = _setup(args)
    lo = _pressure(design, "--from-kpa", args.from_kpa)
    hi = _pressure(design, "--to-kpa",
                   design.max_pressure / KPA if args.to_kpa is None else args.to_kpa)
    if hi <= lo:
        raise InputError(f"--to-kpa = {hi / KPA:.6g} kPa must be above --from-kpa = "
                         f"{lo / KPA:.6g} kPa")
    n = _count("--points", args.points, 2, 100000)
    f = _force("--force-n", args.force_n)
    p = np.linspace(lo, hi, n)
    c = np.asarray(model.contraction(muscle, p, f))
    crit = float(model.critical_pressure(muscle, f))
    data = {
        "model": model.name,
        "length_mm": muscle.length / MM,
        "force_n": f,
        "critical_pressure_kpa": crit / KPA,
        "pressure_kpa": p / KPA,
        "contraction_mm": c / MM,
        "max_contraction_mm": float(np.max(c)) / MM,
        "max_contraction_percent": float(np.max(c)) / muscle.length * 100.0,
    }
    step = max(1, (n - 1) // 12)
    lines = [f"{model.name} model, {muscle.length / MM:g} mm muscle, load {f:g} N, "
             f"critical pressure {crit / KPA:.4g} kPa",
             f"{'pressure_kpa':>14}  {'contraction_mm':>14}"]
    for i in list(range(0, n, step)) + ([n - 1] if (n - 1) % step else []):
        lines.append(f"{p[i] / KPA:14.1f}  {c[i] / MM:14.4f}")
    text = "\n".join(lines)
    if args.plot:
        from ..mpam.plot import plot_curves

        curves = {name: np.asarray(get_model(name).contraction(muscle, p, f)) / MM
                  for name in MODELS}
        loaded = None
        if f == 0.0:
            loaded = np.asarray(get_model("improved").contraction(muscle, p, 1.69)) / MM
        out = plot_curves(muscle, args.plot, p / KPA, curves, force_n=f,
                          critical_kpa=float(get_model("improved").critical_pressure(muscle, f))
                          / KPA, loaded_mm=loaded)
        data["plot"] = str(out)
        data["models"] = {name: v for name, v in curves.items()}
        text += f"\n\nplot written to {out}"
    return Output(data, text)


def _stiffness(args) -> Output:
    from ..mpam import MODELS, get_model, stiffness_curve

    design, muscle, model = _setup(args)
    p = _pressure(design, "--pressure-kpa", args.pressure_kpa)
    fmax = float(check_range("--max-force-n", args.max_force_n, "N", 0.0, None,
                             low_open=True))
    n = _count("--points", args.points, 2, 10000)
    curve = stiffness_curve(model, muscle, p, fmax, n)
    data = {
        "model": model.name,
        "length_mm": muscle.length / MM,
        "pressure_kpa": p / KPA,
        "stiffness_n_per_mm": curve.tangent_n_per_m * MM,
        "secant_stiffness_n_per_mm": curve.secant_n_per_m * MM,
        "max_force_n": fmax,
        "force_n": curve.force_n,
        "displacement_mm": curve.displacement_m / MM,
        "paper_model_stiffness_n_per_mm": paper("mpam.stiffness_model").value,
        "paper_measured_stiffness_n_per_mm": paper("mpam.stiffness_measured").value,
    }
    text = format_table([
        ("model", model.name),
        ("length", f"{muscle.length / MM:g} mm"),
        ("pressure", f"{p / KPA:g} kPa"),
        ("stiffness at zero load", f"{curve.tangent_n_per_m * MM:.4g} N/mm"),
        (f"secant stiffness to {fmax:g} N", f"{curve.secant_n_per_m * MM:.4g} N/mm"),
        ("paper, model (Fig. 8)", f"{paper('mpam.stiffness_model').value} N/mm"),
        ("paper, measured (Fig. 8)", f"{paper('mpam.stiffness_measured').value} N/mm"),
    ])
    if args.plot:
        from ..mpam.plot import plot_stiffness

        curves = {}
        for name in MODELS:
            try:
                curves[name] = stiffness_curve(get_model(name), muscle, p, fmax,
                                               n).displacement_m / MM
            except (InputError, ArithmeticError):  # pragma: no cover - a model out of range
                continue
        out = plot_stiffness(muscle, args.plot, p / KPA, curve.force_n, curves)
        data["plot"] = str(out)
        text += f"\n\nplot written to {out}"
    return Output(data, text)
