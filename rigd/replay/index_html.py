"""``rigd runs DIR … --html index.html``: a lab's runs on one self-contained page.

The same Bokeh as a run's page (rigd.replay.html), its scripts inlined: a table
of the runs listed (newest first: when, rig, duration, mode, how it ended, the
first step's settling and overshoot), each linking its run's page; and per rig,
the trends: the first step's settling time and overshoot over time, and the
faulted runs per week. The run pages are made beside the index
(``index_runs/RUN.html``), each only when missing or older than its log, so a
second index of the same lab costs the summaries alone.
"""

from __future__ import annotations

import html
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from rigd.recording.parts import following_parts
from rigd.replay.logfile import NotARun
from rigd.replay.runindex import Run, line

WIDTH = 1200
PALETTE = ("#1f4e9c", "#e07b00", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#17becf")
WEEK_S = 7 * 86400.0
STYLE = (
    "<style>body{font-family:sans-serif} table.runs{border-collapse:collapse;font-size:13px}"
    " table.runs td,table.runs th{border:1px solid #ccc;padding:3px 8px}"
    " tr.faulted td{background:#fbe9e9} tr.cut td{color:#777}</style>"
)


def pages_dir(index: Path) -> Path:
    return index.with_name(f"{index.stem}_runs")


def _first_step(s: dict[str, Any] | None) -> dict[str, Any] | None:
    steps = [] if s is None else [x for x in s.get("steps", []) if not x.get("landing")]
    return steps[0] if steps else None


def make_pages(runs: list[Run], index: Path, page: Callable[[Path, Path], None]) -> dict[Path, str]:
    """Each run's page (``page(first, out)``) where it is missing or older than its
    log; the links, relative to the index."""
    out_dir = pages_dir(index)
    out_dir.mkdir(parents=True, exist_ok=True)
    links = {}
    for r in runs:
        out = out_dir / f"{r.path.stem}.html"
        newest = max(p.stat().st_mtime for p in following_parts(r.path))
        if not out.exists() or out.stat().st_mtime < newest:
            try:
                page(r.path, out)
            except NotARun:
                continue  # nothing in it to show: listed, not linked
        links[r.path] = f"{out_dir.name}/{out.name}"
    return links


def _cell(x: float | None, fmt: str) -> str:
    return "—" if x is None else format(x, fmt)


def _table(runs: list[Run], links: dict[Path, str]) -> str:
    head = ["when (UTC)", "rig", "duration", "mode", "ended", "first step", "settling (s)"]
    head += ["overshoot (%)", "run"]
    rows = []
    for r in runs:
        s, st = r.summary, _first_step(r.summary)
        none = "CUT, no summary" if r.cut else "no summary (an older log)"
        ended = none if s is None else s["ended"] + (" (cut)" if r.cut else "")
        cells = [
            time.strftime("%Y-%m-%d %H:%M:%S", time.gmtime(r.start_s)),
            (s or {}).get("rig") or "?",
            "" if s is None or s.get("duration_s") is None else f"{s['duration_s']:.1f} s",
            (s or {}).get("mode") or "",
            ended,
            "" if st is None else f"{st['from_deg']:.0f}° → {st['target_deg']:.0f}°",
            _cell(None if st is None else st["settling_time_s"], ".3f"),
            _cell(None if st is None else st["overshoot_pct"], ".2f"),
        ]
        tds = "".join(f"<td>{html.escape(c)}</td>" for c in cells)
        link = links.get(r.path)
        name = html.escape(r.path.name)
        tds += f"<td><a href='{html.escape(link)}'>{name}</a></td>" if link else f"<td>{name}</td>"
        cls = "cut" if r.cut else "faulted" if r.faulted else ""
        rows.append(f"<tr class='{cls}' title='{html.escape(line(r))}'>{tds}</tr>")
    th = "".join(f"<th>{h}</th>" for h in head)
    return f"<table class='runs'><tr>{th}</tr>{''.join(rows)}</table>"


def _by_rig(runs: list[Run]) -> dict[str, list[Run]]:
    out: dict[str, list[Run]] = {}
    for r in sorted(runs, key=lambda r: r.start_s):
        out.setdefault(r.rig or "?", []).append(r)
    return out


def _trends(runs: list[Run]) -> list[Any]:
    """Per rig: the first step's settling and overshoot over time; faulted runs a week."""
    from bokeh.models import ColumnDataSource, HoverTool
    from bokeh.plotting import figure

    opts = {"width": WIDTH, "x_axis_type": "datetime", "tools": "pan,wheel_zoom,box_zoom,reset"}
    settle = figure(height=260, title="the first step's settling time (s), per rig", **opts)
    over = figure(height=220, title="its overshoot (%)", x_range=settle.x_range, **opts)
    faults = figure(height=220, title="faulted runs a week", x_range=settle.x_range, **opts)
    for k, (rig, rs) in enumerate(sorted(_by_rig(runs).items())):
        colour = PALETTE[k % len(PALETTE)]
        pts = [(r, st) for r in rs if not r.cut and (st := _first_step(r.summary)) is not None]
        src = ColumnDataSource(
            {
                "when": [r.start_s * 1e3 for r, _ in pts],
                "settling": [st["settling_time_s"] for _, st in pts],
                "overshoot": [st["overshoot_pct"] for _, st in pts],
                "run": [r.path.name for r, _ in pts],
            }
        )
        for fig, y in ((settle, "settling"), (over, "overshoot")):
            fig.line("when", y, source=src, color=colour, legend_label=rig)
            fig.scatter("when", y, source=src, color=colour, size=6, legend_label=rig)
        weeks: dict[float, int] = {}
        for r in rs:
            week = (r.start_s // WEEK_S) * WEEK_S
            weeks[week] = weeks.get(week, 0) + int(r.faulted)
        faults.scatter(
            [w * 1e3 for w in weeks], list(weeks.values()), color=colour, size=9, legend_label=rig
        )
    for fig in (settle, over, faults):
        fig.add_tools(HoverTool(tooltips=[("run", "@run"), ("value", "$y")]))
        fig.legend.location, fig.legend.click_policy = "top_left", "hide"
    faults.xaxis.axis_label = "start (UTC)"
    return [settle, over, faults]


def write_index(runs: list[Run], links: dict[Path, str], out: Path, title: str) -> int:
    """The page; the plots it holds."""
    from bokeh.embed import file_html
    from bokeh.layouts import column
    from bokeh.models import Div
    from bokeh.resources import INLINE

    faulted, cut = sum(r.faulted for r in runs), sum(r.cut for r in runs)
    rigs = sorted({r.rig or "?" for r in runs})
    head = f"{len(runs)} runs of {len(rigs)} rigs ({', '.join(rigs)}); {faulted} faulted, {cut} cut"
    plots = _trends(runs)
    layout = column(
        Div(text=f"{STYLE}<h2>{html.escape(title)}</h2><p>{html.escape(head)}</p>", width=WIDTH),
        *plots,
        Div(text=f"<h3>Runs, newest first</h3>{_table(runs, links)}", width=WIDTH),
    )
    out.write_text(file_html(layout, INLINE, title), encoding="utf-8")
    return len(plots)
