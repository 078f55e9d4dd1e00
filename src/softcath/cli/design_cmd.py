"""``softcath design show|save``: print or write a design file."""

from __future__ import annotations

from ..design import design_to_dict, dumps_toml, save_design
from ._common import Output, add_command, load_design_arg


def register(sub) -> None:
    add_command(sub, "design", _show,
                "show the design in use (the paper's prototype unless --design FILE)")
    p = add_command(sub, "design-save", _save, "write the design in use to a TOML file")
    p.add_argument("out", metavar="FILE.toml", help="where to write the design")


def _show(args) -> Output:
    design = load_design_arg(args)
    data = design_to_dict(design)
    return Output(data, dumps_toml(data))


def _save(args) -> Output:
    design = load_design_arg(args)
    out = save_design(design, args.out,
                      header="softcath design file (units in each key's suffix)")
    return Output({"written": str(out)}, f"wrote {out}")
