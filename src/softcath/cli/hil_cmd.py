"""``softcath hil step|watchdog|fault|load``: the firmware in the loop, from the command line.

The default back-end is ``simavr``: the real firmware ELF in simavr, coupled
in lockstep to the Python plant model (``softcath.hardware.simavr``).
``--backend sim`` is the first-order simulator (step only), and
``--backend serial:/dev/ttyACM0`` a real board. Pressures in kPa, times in
ms; every JSON field names its unit.
"""

from __future__ import annotations

import math

from ..errors import check_range
from ..plotting import pyplot, save_figure
from ..units import KPA, MS
from ._common import Output, add_command, format_table, load_design_arg, plot_file

__all__ = ["register"]


def register(sub) -> None:
    group = sub.add_parser(
        "hil", help="firmware in the loop: step response, watchdog, faults, CPU load",
        description="Run the ATmega2560 firmware against the pneumatic plant model in "
                    "simavr (or a real board over serial) and measure what it does.")
    inner = group.add_subparsers(dest="hil_command", metavar="SUBCOMMAND")
    inner.required = True

    from .firmware_cmd import add_hil_flash

    add_hil_flash(inner)
    p = add_command(inner, "step", _step, "pressure step response of one muscle")
    _backend_flag(p, "simavr, sim or serial:PORT")
    p.add_argument("--muscle", default="R", help="R, G or B (default R)")
    p.add_argument("--to-kpa", type=float, default=689.4,
                   help="target gauge pressure (kPa; default 689.4 = 100 psi, paper sec. 4)")
    p.add_argument("--from-kpa", type=float, default=0.0, help="starting pressure (kPa)")
    p.add_argument("--duration-ms", type=float, default=1000.0,
                   help="how long to record after the step (ms, 50..30000)")
    p.add_argument("--plot", metavar="FILE.png", default=None, type=plot_file,
                   help="draw the response")
    p.add_argument("--no-trace", action="store_true", help="leave the trace out of --json")

    p = add_command(inner, "watchdog", _watchdog,
                    "stop the host's heartbeat and time the firmware's vent")
    _backend_flag(p, "simavr only")
    p.add_argument("--pressure-kpa", type=float, default=689.4,
                   help="pressure of every muscle before the host goes silent (kPa)")
    p.add_argument("--plot", metavar="FILE.png", default=None, type=plot_file, help="draw the vent")

    p = add_command(inner, "fault", _fault, "inject a fault and report what the firmware did")
    _backend_flag(p, "simavr only")
    p.add_argument("--kind", required=True,
                   choices=["overpressure", "sensor", "garbage", "estop", "estop-noise",
                            "host-stall"],
                   help="overpressure: fill valve stuck open and bleed blocked; sensor: "
                        "transducer wire open; garbage: corrupted frames; estop: host E-stop; "
                        "estop-noise: host E-stop whose first frame is corrupted on the wire; "
                        "host-stall: the host's control loop stops ticking while its process "
                        "and link stay up (runs paced, in real time). estop-noise and "
                        "host-stall pressurise every muscle")
    p.add_argument("--muscle", default="R", help="muscle the fault hits (R, G or B)")
    p.add_argument("--pressure-kpa", type=float, default=689.4,
                   help="that muscle's set-point before the fault (kPa)")

    p = add_command(inner, "load", _load,
                    "CPU use of the firmware's 1 kHz tick, counted in simulated cycles")
    _backend_flag(p, "simavr only")
    p.add_argument("--duration-ms", type=float, default=1000.0,
                   help="how long to measure while all three muscles regulate (ms)")


def _backend_flag(p, allowed: str) -> None:
    p.add_argument("--backend", default="simavr", help=f"pressure back-end ({allowed})")


def _open(args, paced: bool = False, **pressure_flags):
    """Check the pressure flags against the design's limits, then open the back-end."""
    from ..extras import require
    from ..hardware.hil import open_hil_backend

    if args.backend != "sim":  # simavr and serial talk to the firmware through pyserial
        require("hardware", what=f"--backend {args.backend}")
    design = load_design_arg(args)
    for flag, value in pressure_flags.items():
        check_range(flag, value, "kPa", 0.0, design.max_pressure / KPA)
    return open_hil_backend(args.backend, design, paced=paced)


def _fmt(v, unit: str = "") -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "-"
    return f"{v:.4g}{(' ' + unit) if unit else ''}"


def _step(args) -> Output:
    from ..hardware.hil import run_step

    check_range("--duration-ms", args.duration_ms, "ms", 50.0, 30000.0)
    backend = _open(args, **{"--to-kpa": args.to_kpa, "--from-kpa": args.from_kpa})
    try:
        result = run_step(backend, args.muscle, args.to_kpa * KPA, from_pa=args.from_kpa * KPA,
                          duration_s=args.duration_ms * MS)
    finally:
        backend.close()
    data = result.to_dict(trace=not args.no_trace)
    if args.plot:
        _plot_step(result, args.plot)
        data["plot"] = args.plot
    rows = [("backend", data["backend"]), ("muscle", data["muscle"]),
            ("step (kPa)", f"{data['from_kpa']:g} -> {data['to_kpa']:g}"),
            ("rise time 10-90 %", _fmt(data["rise_time_ms"], "ms")),
            ("overshoot", _fmt(data["overshoot_pct"], "%")),
            ("settling time (2 %)", _fmt(data["settling_time_ms"], "ms")),
            ("steady-state error", _fmt(data["steady_state_error_kpa"], "kPa")),
            ("peak", _fmt(data["peak_kpa"], "kPa")),
            ("trace", f"{data['trace_source']}, {len(result.time_s)} samples")]
    if data["cpu_load_pct"] is not None:
        rows.append(("firmware CPU use", _fmt(data["cpu_load_pct"], "%")))
    if args.plot:
        rows.append(("plot", args.plot))
    return Output(data, format_table(rows))


def _plot_step(result, path: str) -> None:
    """The step on two time scales: the transient (up to 3x the settling time) and the
    whole record, so a 70 ms rise in a 1 s record is not a sliver at the left edge."""
    plt = pyplot()

    t = result.time_s / MS
    target = result.to_pa / KPA
    span = abs(result.to_pa - result.from_pa) / KPA
    settle_ms = result.settling_time_s / MS
    rise_ms = result.rise_time_s / MS if math.isfinite(result.rise_time_s) else t[-1] / 10
    zoom_ms = min(t[-1], 3 * settle_ms if math.isfinite(settle_ms) else 5 * rise_ms)
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(10, 4), width_ratios=(3, 2))
    for a in (ax, bx):
        a.plot(t, result.pressure_pa / KPA, label=f"{result.muscle} ({result.trace_source})")
        a.axhline(target, color="k", lw=0.8, ls="--", label="set-point")
        a.axhspan(target - 0.02 * span, target + 0.02 * span, color="g", alpha=0.15,
                  label="±2 % band")
        if math.isfinite(settle_ms):
            a.axvline(settle_ms, color="g", lw=0.8, label="settled")
        a.set_xlabel("time after the step (ms)")
        a.grid(alpha=0.3)
    ax.set_xlim(0, zoom_ms)
    ax.set_ylabel("gauge pressure (kPa)")
    ax.set_title(f"the transient (first {zoom_ms:.0f} ms)", fontsize=9)
    ax.legend(fontsize=8, loc="lower right")
    bx.set_xlim(0, t[-1])
    bx.set_title(f"the whole record ({t[-1]:.0f} ms)", fontsize=9)
    fig.suptitle(f"step {result.from_pa / KPA:g} → {target:g} kPa on {result.backend}: "
                 f"overshoot {result.overshoot_pct:.2g} %, settling {settle_ms:.0f} ms",
                 fontsize=10)
    fig.tight_layout()
    save_figure(fig, path, dpi=120)


def _watchdog(args) -> Output:
    from ..hardware.hil import run_watchdog

    backend = _open(args, **{"--pressure-kpa": args.pressure_kpa})
    try:
        result = run_watchdog(backend, args.pressure_kpa * KPA)
    finally:
        backend.close()
    data = result.to_dict()
    if args.plot:
        plt = pyplot()

        fig, ax = plt.subplots(figsize=(7, 4))
        for k, name in enumerate("RGB"):
            ax.plot(result.time_s / MS, result.pressure_pa[:, k] / KPA, label=name)
        ax.axvline(0, color="k", lw=0.8, ls="--", label="last host frame")
        ax.axvline(result.vent_started_s / MS, color="r", lw=0.8, label="vent")
        ax.axhline(20, color="g", lw=0.8, ls=":", label="20 kPa")
        ax.set_xlabel("time after the host's last frame (ms)")
        ax.set_ylabel("gauge pressure (kPa)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        fig.tight_layout()
        save_figure(fig, args.plot, dpi=120)
        data["plot"] = args.plot
    rows = [("backend", data["backend"]),
            ("pressures before (kPa)", ", ".join(f"{v:.1f}" for v in data["start_kpa"])),
            ("vent started", _fmt(data["vent_started_ms"], "ms after the last frame")),
            ("below 20 kPa", _fmt(data["below_20kpa_ms"], "ms after the last frame")),
            ("1 s after the vent (kPa)", ", ".join(f"{v:.1f}" for v in data["final_kpa"])),
            ("fault", ", ".join(data["fault"]) or "none"),
            ("status flags", ", ".join(data["flags"]))]
    return Output(data, format_table(rows))


def _fault(args) -> Output:
    from ..hardware.hil import PACED_KINDS, run_fault

    backend = _open(args, paced=args.kind in PACED_KINDS,
                    **{"--pressure-kpa": args.pressure_kpa})
    try:
        result = run_fault(backend, args.kind, pressure_pa=args.pressure_kpa * KPA,
                           muscle=args.muscle)
    finally:
        backend.close()
    data = result.to_dict()
    rows = [("backend", data["backend"]), ("injected", data["injected"]),
            ("firmware vented", "yes" if data["vented"] else "no"),
            ("vent started", _fmt(data["vent_started_ms"], "ms after the fault")),
            ("peak", _fmt(data["peak_kpa"], "kPa")),
            ("1 s after the fault (kPa)", ", ".join(f"{v:.1f}" for v in data["final_kpa"])),
            ("set-points now (kPa)", ", ".join(f"{v:.1f}" for v in data["setpoints_kpa"])),
            ("fault", ", ".join(data["fault"]) or "none"),
            ("status flags", ", ".join(data["flags"])),
            ("frames counted", ", ".join(f"{k} +{v}" for k, v in data["counters"].items()))]
    return Output(data, format_table(rows))


def _load(args) -> Output:
    from ..errors import InputError
    from ..hardware.hil import REGULATING_KPA, _is_lockstep

    check_range("--duration-ms", args.duration_ms, "ms", 10.0, 60000.0)
    backend = _open(args)
    try:
        if not _is_lockstep(backend):
            raise InputError("hil load counts simulated cycles: it needs --backend simavr")
        backend.set_pressures([p * KPA for p in REGULATING_KPA])
        backend.advance(0.3)
        backend.reset_load()
        backend.advance(args.duration_ms * MS)
        tel = backend.link.latest
        data = {"backend": backend.name, "duration_ms": args.duration_ms,
                "cpu_load_pct": backend.cpu_load * 100.0,
                "tick_work_pct": tel.tick_load_pct if tel else None,
                "tick_work_max_pct": tel.tick_load_max_pct if tel else None,
                "setpoints_kpa": list(REGULATING_KPA)}
    finally:
        backend.close()
    rows = [("backend", data["backend"]),
            ("CPU use (awake cycles)", _fmt(data["cpu_load_pct"], "%")),
            ("control tick work (last, max)",
             f"{data['tick_work_pct']} %, {data['tick_work_max_pct']} %"),
            ("while regulating (kPa)", ", ".join(f"{p:g}" for p in REGULATING_KPA))]
    return Output(data, format_table(rows))
