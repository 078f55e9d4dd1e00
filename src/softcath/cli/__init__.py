"""The ``softcath`` command: one entry point, one module per group of subcommands.

Each module in :data:`COMMAND_MODULES` has ``register(subparsers)`` that adds
its subcommands; each subcommand's handler takes the parsed arguments and
returns a :class:`~softcath.cli._common.Output` (a JSON-ready dict plus the
text a person reads). Heavy or optional imports happen inside the handlers, so
``softcath --help`` works with the core install alone.

Exit status: 0 on success, 2 on bad input (one line on stderr, no traceback),
1 when a solver or a back-end fails.
"""

from __future__ import annotations

import importlib
import os
import sys

from ._common import ArgumentParser, run_handler

__all__ = ["main", "build_parser", "COMMAND_MODULES"]

#: Subcommand modules, in the order ``softcath --help`` lists them.
COMMAND_MODULES = [
    "softcath.cli.design_cmd",
    "softcath.cli.mpam_cmd",
    "softcath.cli.kinematics_cmd",
    "softcath.cli.inverse_cmd",
    "softcath.cli.servo_cmd",
    "softcath.cli.hil_cmd",
    "softcath.cli.firmware_cmd",
    "softcath.cli.doctor_cmd",
    "softcath.cli.app_cmd",
    "softcath.cli.vision_cmd",
    "softcath.cli.research_cmd",
    "softcath.cli.bench_cmd",
]


def build_parser() -> ArgumentParser:
    parser = ArgumentParser(
        prog="softcath",
        description="Soft MPAM end-effector: models, kinematics, control and teleoperation.",
    )
    from .. import __version__

    parser.add_argument("--version", action="version", version=f"softcath {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name in COMMAND_MODULES:
        # A missing command module is a broken install, never a smaller command:
        # the import error propagates. (Optional extras are imported inside the
        # handlers, so a core-only install still imports every module here.)
        importlib.import_module(name).register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    # What softcath writes (recordings, exports, designs, plots) is the operator's, not
    # every user's on the machine: at most rw-r----- (0640), tighter if the umask says so.
    os.umask(os.umask(0o027) | 0o027)
    parser = build_parser()
    argv = sys.argv[1:] if argv is None else argv
    if not argv:  # a bare `softcath`: show what it can do rather than one usage error
        parser.print_help(sys.stderr)
        return 2
    args = parser.parse_args(argv)
    return run_handler(args)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
