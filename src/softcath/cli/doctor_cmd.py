"""``softcath doctor``: the bring-up check of a board (``softcath.hardware.doctor``).

``--backend simavr`` (default) checks the simulated board, where ``--fault``
breaks the plant's wiring on purpose; ``--backend serial:PORT`` a real one.
Exit status 1 when a check fails.
"""

from __future__ import annotations

import sys

from ._common import Output, add_command, format_table, load_design_arg

__all__ = ["register"]


def register(sub) -> None:
    from ..hardware.doctor import WIRING_FAULTS

    p = add_command(sub, "doctor", _doctor,
                    "bring-up check: handshake, transducers at rest, each valve, leak, "
                    "watchdog and over-pressure trip")
    p.add_argument("--backend", default="simavr", help="simavr (default) or serial:PORT")
    p.add_argument("--baud", type=int, default=500_000, choices=[500_000, 115_200],
                   help="link rate of the firmware on the board (serial only)")
    p.add_argument("--fault", choices=sorted(WIRING_FAULTS), default=None,
                   help="simavr only: break the simulated wiring first ("
                        + "; ".join(f"{k}: {v}" for k, v in WIRING_FAULTS.items()) + ")")


def _doctor(args) -> Output:
    from ..errors import InputError
    from ..hardware.doctor import inject_wiring_fault, run_doctor

    design = load_design_arg(args)
    injected = None
    if args.backend == "simavr":
        from ..hardware.simavr import SimavrBackend

        backend = SimavrBackend(design)
        if args.fault:
            injected = inject_wiring_fault(backend.plant, args.fault)
    elif args.backend.startswith("serial:"):
        if args.fault:
            raise InputError("--fault breaks the simulated plant: it needs --backend simavr")
        from ..hardware.linked import SerialBackend

        port = args.backend.partition(":")[2]
        if not port:
            raise InputError("--backend serial needs a port: serial:/dev/ttyACM0")
        backend = SerialBackend(design, port, baudrate=args.baud)
    else:
        raise InputError(f"--backend {args.backend!r}: the doctor needs simavr or serial:PORT")
    try:
        report = run_doctor(backend, injected=injected,
                            progress=lambda msg: sys.stderr.write(f"doctor: {msg}\n"))
    finally:
        backend.close()
    rows = [(c.name, f"{c.verdict.upper():4}  {c.figure}"
             + (f"\n      look at: {c.look_at}" if c.look_at and not c.ok else ""))
            for c in report.checks]
    if injected:
        rows.insert(0, ("injected", injected))
    rows.append(("result", "all checks passed" if report.passed else
                 f"{len(report.failed())} check(s) failed"))
    out = Output(report.to_dict(), format_table(rows))
    out.exit_status = 0 if report.passed else 1
    return out
