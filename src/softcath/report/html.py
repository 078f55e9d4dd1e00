"""The report's one HTML page: each figure, and each softcath number beside the paper's.

Plain HTML with a little inline CSS; the figures are the PNG files next to it
(relative links), so the folder can be zipped or served as it is. Everything
shown is formatted from :class:`~softcath.report.build.Report`.
"""

from __future__ import annotations

import html
import math
from pathlib import Path

from ..design import design_to_dict

__all__ = ["write_html", "render_html"]

_CSS = """
body { font-family: system-ui, sans-serif; max-width: 1100px; margin: 2em auto; color: #222;
       line-height: 1.4; padding: 0 1em; }
h1 { font-size: 1.6em; } h2 { font-size: 1.25em; border-bottom: 1px solid #ccc;
       padding-bottom: .2em; margin-top: 2em; }
table { border-collapse: collapse; margin: .8em 0; font-size: .9em; }
th, td { border: 1px solid #ccc; padding: .25em .5em; text-align: right; }
th { background: #f3f3f3; } td.l, th.l { text-align: left; }
tr.far td.d { color: #a40000; font-weight: 600; }
figure { margin: 1em 0; } figure img { max-width: 100%; border: 1px solid #ddd; }
.figs { display: grid; grid-template-columns: repeat(auto-fit, minmax(480px, 1fr)); gap: 0 1em; }
figcaption { font-size: .9em; color: #555; }
details { margin: .6em 0; } summary { cursor: pointer; color: #225; font-size: .9em; }
.note { color: #666; font-size: .85em; }
"""


def _num(v, digits: int = 4) -> str:
    if v is None:
        return "&ndash;"
    if isinstance(v, float) and not math.isfinite(v):
        return "&ndash;" if math.isnan(v) else ("&infin;" if v > 0 else "&minus;&infin;")
    if isinstance(v, int):
        return str(v)
    return f"{v:.{digits}g}"


def _e(text) -> str:
    return html.escape(str(text))


def _comparison_table(comps) -> str:
    rows = ["<table><tr><th class='l'>quantity</th><th>paper</th><th>softcath</th>"
            "<th>difference</th><th>relative</th><th class='l'>unit</th>"
            "<th class='l'>source</th><th class='l'>note</th></tr>"]
    for c in comps:
        rel = c.relative
        far = rel is not None and abs(rel) > 0.10
        rows.append(
            f"<tr class='{'far' if far else ''}'><td class='l'>{_e(c.label)}</td>"
            f"<td>{_num(c.paper)}</td><td>{_num(c.softcath)}</td>"
            f"<td class='d'>{'&ndash;' if c.difference is None else f'{c.difference:+.3g}'}</td>"
            f"<td class='d'>{'&ndash;' if rel is None else f'{rel * 100:+.1f} %'}</td>"
            f"<td class='l'>{_e(c.unit)}</td><td class='l'>{_e(c.source)}</td>"
            f"<td class='l note'>{_e(c.note)}</td></tr>")
    rows.append("</table>")
    return "\n".join(rows)


#: Tables longer than this are folded (``<details>``): the per-point tables made the
#: page some 16,000 px long, while the comparisons and figures are what one reads first.
FOLD_ROWS = 6


def _plain_table(caption: str, header, rows, fold: bool | None = None) -> str:
    out = [f"<table><caption>{_e(caption)}</caption><tr>"
           + "".join(f"<th>{_e(h)}</th>" for h in header) + "</tr>"]
    for r in rows:
        out.append("<tr>" + "".join(f"<td>{_e(v)}</td>" for v in r) + "</tr>")
    out.append("</table>")
    table = "\n".join(out)
    if fold if fold is not None else len(rows) > FOLD_ROWS:
        return (f"<details><summary>{_e(caption)} ({len(rows)} rows)</summary>\n{table}"
                "\n</details>")
    return table


def render_html(rep) -> str:
    """The page as a string (see :func:`write_html`)."""
    parts = [f"<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>"
             f"<title>softcath: reproduction of the paper</title><style>{_CSS}</style>"
             "</head><body>",
             "<h1>softcath reproduces the paper</h1>",
             "<p>Ashwin K. P. and A. Ghosal, <i>A soft-robotic end-effector for independently "
             "actuating endoscopic catheters</i>, ASME Journal of Mechanisms and Robotics "
             "(JMR-19-1015). Every softcath number on this page was "
             f"computed when the page was built, from the model alone (MPAM model "
             f"<b>{_e(rep.model)}</b>); the paper's numbers come from one table in "
             "<code>softcath.paper</code>, each with its section, figure or table. "
             "Differences above 10 % are in red.</p>",
             f"<p class='note'>Built in {rep.elapsed_s:.1f} s"
             f"{' (quick setting: coarser grids)' if rep.quick else ''} on "
             f"{_e(rep.machine.get('platform', ''))}, Python {_e(rep.machine.get('python', ''))},"
             f" {_e(rep.machine.get('cpu_count', ''))} cores, {_e(rep.machine.get('date', ''))}."
             "</p>"]
    parts.append("<h2>Contents</h2><ul>" + "".join(
        f"<li><a href='#{_e(s.key)}'>{_e(s.title)}</a></li>" for s in rep.sections)
        + "<li><a href='#timing'>Solve times</a></li>"
        + "<li><a href='#missing'>What the model alone cannot reproduce</a></li>"
        + "<li><a href='#design'>The design</a></li></ul>")
    for s in rep.sections:
        parts.append(f"<h2 id='{_e(s.key)}'>{_e(s.title)}</h2><p>{_e(s.intro)}</p>")
        parts.append(_comparison_table(s.comparisons))
        # Two figures a row (each opens full size on a click): one a row made the page
        # as long as all its figures.
        parts.append("<div class='figs'>" + "".join(
            f"<figure><a href='{_e(Path(path).name)}'><img src='{_e(Path(path).name)}' "
            f"alt='{_e(caption)}'></a><figcaption>{_e(caption)}</figcaption></figure>"
            for path, caption in s.figures) + "</div>")
        for caption, header, rows in s.tables:
            parts.append(_plain_table(caption, header, rows))
    parts.append("<h2 id='timing'>Solve times</h2><p>The paper's times are on an Intel Pentium "
                 "at 2.0 GHz; softcath's are measured now, on this machine (median of "
                 "repeated calls, <code>softcath.bench.timeit_us</code>).</p>")
    parts.append("<table><tr><th class='l'>what</th><th>paper (s)</th><th>softcath (s)</th>"
                 "<th>faster by</th><th class='l'>source</th><th class='l'>note</th></tr>"
                 + "".join(f"<tr><td class='l'>{_e(t.label)}</td><td>{_num(t.paper_s)}</td>"
                           f"<td>{t.softcath_s:.3g}</td><td>{t.speedup:.3g}&times;</td>"
                           f"<td class='l'>{_e(t.source)}</td>"
                           f"<td class='l note'>{_e(t.note)}</td></tr>" for t in rep.timings)
                 + "</table>")
    parts.append("<h2 id='missing'>What the model alone cannot reproduce</h2><p>These numbers "
                 "compare the paper's model with its measurements; without the measurements "
                 "there is nothing to compute.</p><table><tr><th class='l'>quantity</th>"
                 "<th>paper</th><th class='l'>unit</th><th class='l'>source</th>"
                 "<th class='l'>why</th></tr>"
                 + "".join(f"<tr><td class='l'>{_e(v.label)}</td><td>{_num(v.value)}</td>"
                           f"<td class='l'>{_e(v.unit)}</td><td class='l'>{_e(v.source)}</td>"
                           f"<td class='l note'>{_e(v.note)}</td></tr>"
                           for v in rep.not_reproducible)
                 + "</table>")
    d = design_to_dict(rep.design)
    parts.append("<h2 id='design'>The design</h2>")
    for section, values in d.items():
        parts.append(_plain_table(f"[{section}]", ("key", "value"),
                                  [(k, v if not isinstance(v, list) else
                                    ", ".join(f"{x:g}" for x in v))
                                   for k, v in values.items()], fold=True))
    parts.append("</body></html>")
    return "\n".join(parts)


def write_html(rep) -> Path:
    """Write ``index.html`` into the report's folder."""
    rep.html_path.write_text(render_html(rep), encoding="utf-8")
    return rep.html_path
