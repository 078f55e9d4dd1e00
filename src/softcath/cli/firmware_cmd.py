"""``softcath firmware flash`` and ``softcath hil flash``: the firmware onto a Mega 2560.

``firmware flash --port PORT`` builds the firmware and writes it with
avrdude through the board's stock stk500v2 bootloader, then verifies it.
``hil flash`` does the same to a simulated factory-fresh Mega (the real
bootloader in simavr), boots the image the bootloader wrote, and runs the
hardware-in-the-loop step on it (``softcath.hardware.flash``).
"""

from __future__ import annotations

from ..units import KPA
from ._common import Output, add_command, format_table, load_design_arg

__all__ = ["register", "add_hil_flash"]


def _baud_flag(p) -> None:
    p.add_argument("--baud", type=int, default=500_000, choices=[500_000, 115_200],
                   help="the firmware's link rate: 500000 (default, exact at 16 MHz) or the "
                        "115200 fallback for long cables and clone boards; the host then "
                        "needs the same --baud")


def register(sub) -> None:
    group = sub.add_parser("firmware", help="build and flash the ATmega2560 firmware",
                           description="Build the firmware and write it to an Arduino Mega "
                                       "2560 through its stock bootloader (avrdude).")
    inner = group.add_subparsers(dest="firmware_command", metavar="SUBCOMMAND")
    inner.required = True
    p = add_command(inner, "flash", _flash, "build the firmware, write it through the "
                    "Mega's bootloader with avrdude, and verify it", design=False)
    p.add_argument("--port", required=True, help="the board's serial port, e.g. /dev/ttyACM0")
    _baud_flag(p)


def add_hil_flash(inner) -> None:
    """The ``hil flash`` subcommand (registered by ``softcath.cli.hil_cmd``)."""
    p = add_command(inner, "flash", _hil_flash,
                    "flash a simulated Mega 2560 through its real bootloader in simavr, boot "
                    "the written image and run the step on it")
    _baud_flag(p)
    p.add_argument("--muscle", default="R", help="muscle of the step (R, G or B)")
    p.add_argument("--to-kpa", type=float, default=689.4, help="step target (kPa)")


def _flash(args) -> Output:
    from pathlib import Path

    from ..errors import InputError
    from ..hardware.flash import firmware_hex, flash

    if not Path(args.port).exists():  # before the build
        raise InputError(f"serial port {args.port} does not exist; is the board plugged in? "
                         "(ls /dev/ttyACM* /dev/ttyUSB*)")
    hex_path = firmware_hex(args.baud)
    result = flash(args.port, hex_path)
    data = {**result.to_dict(), "baud": args.baud}
    rows = [("port", result.port), ("image", result.hex_path),
            ("written", f"{result.flashed_bytes} bytes"),
            ("verified", f"{result.verified_bytes} bytes "
                         f"({'ok' if result.verify_ok else 'MISMATCH'})"),
            ("took", f"{result.seconds:.1f} s"),
            ("link rate", f"{args.baud} baud (host: --baud {args.baud})")]
    return Output(data, format_table(rows))


def _hil_flash(args) -> Output:
    from ..errors import check_range
    from ..hardware.flash import run_hil_flash

    design = load_design_arg(args)
    check_range("--to-kpa", args.to_kpa, "kPa", 0.0, design.max_pressure / KPA)
    data, _ = run_hil_flash(design, baud=args.baud, muscle=args.muscle,
                            to_pa=args.to_kpa * KPA)
    step = data["step"]
    rows = [("flashed", f"{data['flashed_bytes']} bytes through the stk500v2 bootloader "
                        f"({data['flash_s']:.1f} s)"),
            ("verified (avrdude)", "ok" if data["verify_ok"] else "MISMATCH"),
            ("image = hex, bootloader intact",
             f"{data['image_matches_hex']}, {data['bootloader_intact']}"),
            ("boot to the firmware's hello", f"{data['boot_to_hello_ms']:.0f} ms"),
            ("valves while booting", "vented" if data["vented_while_booting"] else "DRIVEN"),
            ("link rate set by the firmware", f"{data['link_baud']} baud"),
            ("step", f"{step['from_kpa']:g} -> {step['to_kpa']:g} kPa on {step['muscle']}"),
            ("rise 10-90 %", f"{step['rise_time_ms']:.1f} ms"),
            ("overshoot", f"{step['overshoot_pct']:.2f} %"),
            ("settling (2 %)", f"{step['settling_time_ms']:.0f} ms"),
            ("steady-state error", f"{step['steady_state_error_kpa']:.2f} kPa")]
    return Output(data, format_table(rows))
