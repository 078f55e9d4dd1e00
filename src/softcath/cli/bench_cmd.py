"""``softcath bench``: measure the speed figures (docs/performance.md)."""

from __future__ import annotations

import sys

from ..bench import BENCHMARKS, group_estimates, machine_info, run_benchmarks
from ..errors import InputError
from ._common import Output, add_command, format_table


def register(sub) -> None:
    p = add_command(sub, "bench", _bench, "measure the speed figures of every part", design=False)
    p.add_argument("--only", default=None, metavar="GROUPS",
                   help=f"comma-separated groups to run, of: {', '.join(BENCHMARKS)}")


def _duration(seconds: float) -> str:
    return f"{seconds:.0f} s" if seconds < 90 else f"{seconds / 60:.1f} min"


def _bench(args) -> Output:
    groups = None
    if args.only:
        groups = [g.strip() for g in args.only.split(",") if g.strip()]
        unknown = [g for g in groups if g not in BENCHMARKS]
        if unknown:
            raise InputError(f"unknown benchmark group {unknown[0]!r}; choose from "
                             f"{', '.join(BENCHMARKS)}")
    chosen = [g for g in BENCHMARKS if not groups or g in groups]
    est = group_estimates()
    # A group that has never run here and has no typical time gets no made-up estimate.
    unknown = [g for g in chosen if g not in est]
    total = _duration(sum(est[g] for g in chosen if g in est))
    if unknown:
        total += f" plus {', '.join(unknown)} (no estimate yet)"
    say = sys.stderr.write
    say(f"bench: {len(chosen)} group{'s' if len(chosen) > 1 else ''} "
        f"({', '.join(chosen)}), about {total} on this "
        "machine" + ("; --only GROUP,... runs fewer" if not groups else "") + "\n")

    def about(g: str) -> str:
        return f"about {_duration(est[g])}" if g in est else "no estimate yet"

    figures = run_benchmarks(
        groups,
        progress=lambda g, k, n: say(f"bench: [{k}/{n}] {g} ({about(g)})...\n"),
        done=lambda g, s: say(f"bench:       {g} took {_duration(s)}\n"))
    data = dict(figures)
    data["machine"] = machine_info()
    return Output(data, format_table(list(figures.items())))
