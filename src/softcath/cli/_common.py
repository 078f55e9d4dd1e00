"""What every subcommand shares: ``--json``, ``--design``, output and error handling."""

from __future__ import annotations

import argparse
import difflib
import json
import math
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import BackendError, ConvergenceError, InputError, SoftcathError

__all__ = ["ArgumentParser", "Output", "add_command", "load_design_arg", "add_model_arg",
           "to_jsonable", "run_handler", "format_table", "format_columns", "parse_named_values",
           "plot_file", "PLOT_SUFFIXES"]

#: Picture formats ``--plot`` writes (matplotlib picks the format from the suffix).
PLOT_SUFFIXES = (".png", ".svg", ".pdf")


def plot_file(value: str) -> str:
    """``--plot``'s argparse type: a writable picture file, ``.png`` added when no suffix.

    Checked when the command line is read, before any work: a folder or an
    unwritable place is refused in one line (exit 2; a missing folder is created
    when the plot is written), and the name printed afterwards is the file that
    was written.
    """
    from pathlib import Path

    from ..errors import check_writable_path

    if not value:
        raise argparse.ArgumentTypeError("needs a file name, got ''")
    p = Path(value)
    if p.is_dir():
        raise argparse.ArgumentTypeError(f"{value!r} is a folder; give a file name such as "
                                         f"{str(p / 'plot.png')!r}")
    if p.suffix.lower() not in PLOT_SUFFIXES:
        if p.suffix:
            raise argparse.ArgumentTypeError(
                f"{value!r}: unknown picture format {p.suffix!r}; use one of "
                f"{', '.join(PLOT_SUFFIXES)}")
        p = p.with_name(p.name + ".png")
    # The plot's folder is created if missing (softcath.plotting.save_figure): check the
    # nearest folder that exists.
    existing = p.parent if str(p.parent) else Path(".")
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    if not existing.is_dir():
        raise argparse.ArgumentTypeError(f"cannot write {value!r}: {str(existing)!r} is a file, "
                                         "not a folder")
    if not p.parent.exists():
        return str(p)
    try:
        check_writable_path(p, "plot")
    except InputError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return str(p)


class ArgumentParser(argparse.ArgumentParser):
    """argparse that reports a usage error as one line on stderr with exit status 2.

    A mistyped choice (a subcommand, ``--method``...) gets the closest valid
    one suggested.
    """

    def error(self, message: str) -> None:  # type: ignore[override]
        sys.stderr.write(f"{self.prog}: error: {message}\n")
        raise SystemExit(2)

    def _check_value(self, action, value):  # argparse's hook for every choices= check
        if action.choices is not None and value not in action.choices:
            choices = [str(c) for c in action.choices]
            close = difflib.get_close_matches(str(value), choices, n=1, cutoff=0.6)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise argparse.ArgumentError(
                action, f"invalid choice: {value!r}{hint} (choose from {', '.join(choices)})")
        return super()._check_value(action, value)


@dataclass
class Output:
    """A subcommand's result: ``data`` for ``--json``, ``text`` for people."""

    data: dict[str, Any]
    text: str


Handler = Callable[[argparse.Namespace], Output]


def add_command(sub, name: str, handler: Handler, help: str, *, design: bool = True,
                needs: tuple[str, ...] = (), **kwargs) -> ArgumentParser:
    """Add subcommand ``name`` with the shared flags; return its parser for more flags.

    ``needs`` names the extras (:data:`softcath.extras.EXTRAS`) the command cannot
    run without; they are checked before the handler starts.
    """
    parser = sub.add_parser(name, help=help, description=help, **kwargs)
    parser.add_argument("--json", action="store_true",
                        help="print one JSON object on stdout instead of a table")
    if design:
        parser.add_argument("--design", metavar="FILE", default=None,
                            help="design TOML file, or a preset: paper_prototype (the default, "
                                 "physical) or paper_scheme (the paper's scheme reproduction)")
    parser.set_defaults(handler=handler, needs_extras=needs)
    return parser


def load_design_arg(args: argparse.Namespace):
    """The design named by ``--design`` (a file or a preset name), or the default for ``--model``.

    Without ``--design``: the paper's prototype, except for ``--model paper``,
    which reproduces the paper's scheme with the values its eq. (10) needs
    (the ``paper_scheme`` preset, labelled as such).
    """
    from ..design import PAPER_PROTOTYPE, PAPER_SCHEME, PRESETS, load_design, load_preset

    path = getattr(args, "design", None)
    if path is not None:
        if path in PRESETS and not Path(path).exists():
            return load_preset(path)
        return load_design(path)
    return PAPER_SCHEME if getattr(args, "model", None) == "paper" else PAPER_PROTOTYPE


def add_model_arg(parser) -> None:
    """``--model rod|paper``: the backbone model (softcath.kinematics.models)."""
    from ..kinematics.models import BACKBONE_MODELS, DEFAULT_BACKBONE

    parser.add_argument("--model", choices=BACKBONE_MODELS, default=DEFAULT_BACKBONE,
                        help="backbone model: Cosserat rod with guided tendons (rod) or the "
                             "paper's section 4 scheme (paper; without --design it uses the "
                             f"paper-scheme preset). Default: {DEFAULT_BACKBONE}")


def to_jsonable(value: Any) -> Any:
    """numpy arrays and scalars to lists and floats; NaN and inf to None."""
    if isinstance(value, dict):
        return {str(k): to_jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [to_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return to_jsonable(value.tolist())
    if isinstance(value, (np.bool_, bool)):
        return bool(value)
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (np.floating, float)):
        v = float(value)
        return v if math.isfinite(v) else None
    return value


def format_table(rows: list[tuple[str, Any]]) -> str:
    """Two aligned columns, name and value, for the human-readable output."""
    if not rows:
        return ""
    width = max(len(name) for name, _ in rows)
    lines = []
    for name, value in rows:
        if isinstance(value, float):
            value = f"{value:.4g}"
        lines.append(f"{name.ljust(width)}  {value}")
    return "\n".join(lines)


def format_columns(header: tuple[str, ...], rows: list[tuple], *, right: tuple[int, ...] = (),
                   wrap: dict[int, int] | None = None) -> str:
    """A table of several columns; the columns in ``wrap`` (index -> width) are wrapped at
    word boundaries onto more lines instead of being cut mid-word."""
    import textwrap

    wrap = wrap or {}
    cells = [[str(v) for v in r] for r in [header, *rows]]
    widths = [max(len(r[k]) if k not in wrap else min(len(r[k]), wrap[k]) for r in cells)
              for k in range(len(header))]
    lines = []
    for r in cells:
        parts = [textwrap.wrap(v, wrap[k], break_long_words=False) or [""] if k in wrap
                 else [v] for k, v in enumerate(r)]
        for j in range(max(len(p) for p in parts)):
            line = []
            for k, p in enumerate(parts):
                v = p[j] if j < len(p) else ""
                line.append(v.rjust(widths[k]) if k in right else v.ljust(widths[k]))
            lines.append("  ".join(line).rstrip())
    return "\n".join(lines)


def parse_named_values(items: list[str] | None, flag: str, unit: str,
                       names: tuple[str, ...] = ("R", "G", "B"),
                       limits: tuple[float, float] | None = None) -> dict[str, float]:
    """Parse ``NAME=VALUE`` items (``--pressure-kpa R=689.4``) into a dict.

    A name given twice is refused (the second would silently win); ``limits``
    (in ``unit``) are checked per value, with a hint when the value looks
    like it was given in the wrong unit (Pa for kPa).
    """
    from ..errors import check_range

    out: dict[str, float] = {}
    for item in items or []:
        name, sep, raw = item.partition("=")
        name = name.strip().upper()
        if not sep:
            raise InputError(f"{flag} expects NAME=VALUE with NAME in {', '.join(names)}, "
                             f"got {item!r}")
        if name not in names:
            raise InputError(f"unknown muscle {name!r} in {flag}; choose one of "
                             f"{', '.join(names)}")
        try:
            value = float(raw)
        except ValueError:
            raise InputError(f"{flag} {name}={raw!r} is not a number of {unit}") from None
        if not math.isfinite(value):
            raise InputError(f"{flag} {name} must be a finite number of {unit}, got {raw}")
        if name in out:
            raise InputError(f"{flag} gives {name} twice ({_fmt_value(out[name])} and "
                             f"{_fmt_value(value)} {unit}); give each muscle once")
        if limits is not None:
            check_range(f"{flag} {name}", value, unit, *limits)
        out[name] = value
    return out


def check_extras(args: argparse.Namespace) -> None:
    """Refuse, before any work, a command whose extras (or ``--plot``'s) are not installed."""
    from ..extras import require

    for extra in getattr(args, "needs_extras", ()):
        require(extra, what=f"softcath {args.command}")
    if getattr(args, "plot", None):
        require("plot", what="--plot")


def missing_extra_message(exc: ModuleNotFoundError) -> str:
    """One line naming the extra that brings the missing module."""
    from ..extras import MissingExtraError, extra_for_module

    if isinstance(exc, MissingExtraError):
        return str(exc)
    extra = extra_for_module(exc.name) or "all"
    return (f"this command needs the optional package {exc.name!r}; install it with "
            f"pip install 'softcath[{extra}]'")


def _fmt_value(v: float) -> str:
    return f"{v:.6g}"


def run_handler(args: argparse.Namespace) -> int:
    """Run the chosen subcommand, print its output, map errors to exit statuses."""
    from ..kinematics import rod_fast

    # A first use of the rod model on a design builds its fast table (seconds to
    # minutes, then kept on disk): say so on stderr, where progress goes.
    rod_fast.build_progress = lambda msg: sys.stderr.write(f"softcath: {msg}\n")
    try:
        check_extras(args)
        out = args.handler(args)
    except InputError as exc:
        sys.stderr.write(f"softcath: error: {exc}\n")
        return 2
    except (ConvergenceError, BackendError, SoftcathError) as exc:
        sys.stderr.write(f"softcath: failed: {exc}\n")
        return 1
    except ModuleNotFoundError as exc:
        sys.stderr.write(f"softcath: error: {missing_extra_message(exc)}\n")
        return 2
    except KeyboardInterrupt:
        return 130
    if out is None:
        return 0
    if getattr(args, "json", False):
        sys.stdout.write(json.dumps(to_jsonable(out.data), allow_nan=False) + "\n")
    elif out.text:
        sys.stdout.write(out.text.rstrip("\n") + "\n")
    return getattr(out, "exit_status", 0)  # a check that reports failures (doctor) sets 1
