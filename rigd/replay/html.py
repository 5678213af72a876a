"""``rigd replay RUN.mcap --html report.html``: the run as one self-contained page.

Bokeh (docs/replay.md says why Bokeh and not Plotly: the measured file size and
load time), its scripts inlined, so the file opens with no network and can be
mailed or attached to an issue. The page holds the header and the text summary,
the config as run, the state timeline, linked zoomable plots (angle against
setpoint or the trajectory's reference; throttle with the PID's terms; frame age
and loop lateness), every fault and event marked on the time axis, and the step
metrics. A long run is decimated for display into min/max envelopes over spans
of time (every spike keeps its height; :mod:`.envelope`), gathered in the same
pass of the log as the summary, so the page of a multi-day split run holds no
more than the page of an hour. Faults and events are never decimated.
"""

from __future__ import annotations

import html
import json
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from rigd.replay.envelope import PageSeries
from rigd.replay.logfile import Source, as_run
from rigd.replay.plot import STATE_COLOURS
from rigd.replay.report import render_text, to_dict
from rigd.replay.summary import Summary, summarize_run

WIDTH = 1200
FAULT_RED = "#c00000"


def _event_label(ev: dict[str, Any]) -> str:
    skip = {"log_time", "t", "kind", "cycle"}
    fields = ", ".join(f"{k}={v}" for k, v in ev.items() if k not in skip and v is not None)
    return f"{ev['kind']}: {fields}"[:300]


def _marks(fig: Any, faults: list[dict[str, Any]]) -> None:
    from bokeh.models import Span

    for f in faults:
        fig.add_layout(
            Span(location=f["t"], dimension="height", line_color=FAULT_RED, line_width=2)
        )


def _figures(t: np.ndarray, cols: dict[str, np.ndarray], s: Summary, trajectory: bool) -> list[Any]:
    from bokeh.models import ColumnDataSource
    from bokeh.plotting import figure

    src = ColumnDataSource({"t": t, **cols})
    opts = {"width": WIDTH, "tools": "xpan,xwheel_zoom,box_zoom,reset,save,hover"}
    angle = figure(height=300, title="angle (°)", **opts)
    angle.line("t", "theta", source=src, color="#1f4e9c", legend_label="angle θ")
    ref = "reference θ_ref" if trajectory else "setpoint"
    angle.line("t", "setpoint", source=src, color="#e07b00", line_dash="dashed", legend_label=ref)
    throttle = figure(
        height=220, title="throttle (0…1) and the PID's terms", x_range=angle.x_range, **opts
    )
    for name, colour in (
        ("u", "black"),
        ("p", "#1f77b4"),
        ("i", "#2ca02c"),
        ("d", "#d62728"),
        ("ff", "#9467bd"),
    ):
        throttle.line(
            "t", name, source=src, color=colour, legend_label=name.upper() if name != "u" else "u"
        )
    timing = figure(
        height=180, title="frame age and loop lateness (ms)", x_range=angle.x_range, **opts
    )
    timing.line("t", "frame_age", source=src, color="#1f77b4", legend_label="frame age")
    timing.line("t", "late", source=src, color="#d62728", legend_label="lateness")
    for fig in (angle, throttle, timing):
        fig.legend.location, fig.legend.click_policy = "top_left", "hide"
        _marks(fig, s.faults)
    timing.xaxis.axis_label = "time since start (s)"
    return [angle, throttle, timing]


def _timeline(s: Summary, events: list[dict[str, Any]], x_range: Any) -> Any:
    """The states as coloured bands; every event a marker whose hover says what it was."""
    from bokeh.models import ColumnDataSource, HoverTool
    from bokeh.plotting import figure

    fig = figure(
        height=130,
        width=WIDTH,
        x_range=x_range,
        y_range=(0, 2),
        title="states and events",
        tools="xpan,xwheel_zoom,reset",
    )
    fig.yaxis.visible = False
    bands = ColumnDataSource(
        {
            "left": [a for _, a, _ in s.states],
            "right": [b for _, _, b in s.states],
            "state": [n for n, _, _ in s.states],
            "colour": [STATE_COLOURS.get(n, "#ffffff") for n, _, _ in s.states],
        }
    )
    quads = fig.quad(
        left="left", right="right", bottom=1.05, top=1.95, color="colour", source=bands
    )
    fig.text(x="left", y=1.3, text="state", source=bands, text_font_size="9pt")
    marks = ColumnDataSource(
        {
            "t": [e["t"] for e in events],
            "y": [0.5] * len(events),
            "colour": [FAULT_RED if e["kind"] == "fault" else "#555555" for e in events],
            "what": [_event_label(e) for e in events],
        }
    )
    dots = fig.scatter("t", "y", source=marks, color="colour", size=9, marker="diamond")
    fig.add_tools(HoverTool(renderers=[dots], tooltips=[("t", "@t{0.000} s"), ("", "@what")]))
    fig.add_tools(
        HoverTool(renderers=[quads], tooltips=[("state", "@state"), ("from", "@left{0.000} s")])
    )
    _marks(fig, s.faults)
    return fig


def _steps_table(d: dict[str, Any]) -> str:
    head = [
        "",
        "from (°)",
        "to (°)",
        "at (s)",
        "rise (s)",
        "settling (s)",
        "overshoot (%)",
        "peak (°)",
    ]
    rows = []
    for k, st in enumerate(d["control"]["steps"], 1):
        cells = [
            f"{'landing' if st['landing'] else 'step'} {k}",
            f"{st['from_deg']:.1f}",
            f"{st['target_deg']:.1f}",
            f"{st['t_start']:.3f}",
            _num(st["rise_time_s"]),
            _num(st["settling_time_s"]),
            f"{st['overshoot_pct']:.2f}",
            f"{st['peak_deg']:.2f}",
        ]
        rows.append("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in cells) + "</tr>")
    if not rows:
        return "<p>No setpoint steps in this run.</p>"
    th = "".join(f"<th>{h}</th>" for h in head)
    return f"<table class='steps'><tr>{th}</tr>{''.join(rows)}</table>"


def _num(x: float | None) -> str:
    return "—" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.3f}"


STYLE = (
    "<style>body{font-family:sans-serif} pre{font-size:12px;background:#f6f6f6;padding:8px}"
    " table.steps{border-collapse:collapse;font-size:13px}"
    " table.steps td,table.steps th{border:1px solid #ccc;padding:3px 8px;text-align:right}</style>"
)


def write_page(
    path: Source, out: Path, progress: Callable[[int], None] | None = None
) -> tuple[Summary, dict[str, int]]:
    """The run's summary and its page, from one pass of its log (a split run part
    by part): what ``rigd runs --html`` makes for each run."""
    run = as_run(path)
    series = PageSeries()
    summary = summarize_run(run.parts, progress, tap=series)
    return summary, write_report(run, summary, to_dict(summary), series, out)


def write_report(
    path: Source, s: Summary, d: dict[str, Any], series: PageSeries, out: Path
) -> dict[str, int]:
    """Write the page of the run that ``series`` was gathered from (in the same pass
    as ``s``); how many cycles the run had and how many points a series draws."""
    from bokeh.embed import file_html
    from bokeh.layouts import column
    from bokeh.models import Div
    from bokeh.resources import INLINE

    run = as_run(path)
    shown_t, shown = series.result()
    cycles, events = series.rows, series.events
    trajectory = s.config is not None and s.config.control.mode == "trajectory"
    plots = _figures(shown_t, shown, s, trajectory)
    header = d["header"]
    title = f"rigd run {header['start_utc']}: {header['ended']}"
    note = (
        ""
        if not series.env.decimated
        else (
            f" Drawn as min/max envelopes over {len(shown_t) // 2} spans of time"
            f" ({cycles} cycles): zoom shows"
            " each span's extremes; `rigd export` has every cycle."
        )
    )
    config = json.dumps(d["config"], indent=1)
    layout = column(
        Div(
            text=f"{STYLE}<h2>{html.escape(title)}</h2><p>{html.escape(run.path.name)}.{note}</p>"
            f"<pre>{html.escape(render_text(d))}</pre>",
            width=WIDTH,
        ),
        _timeline(s, events, plots[0].x_range),
        *plots,
        Div(text=f"<h3>Steps</h3>{_steps_table(d)}", width=WIDTH),
        Div(
            text=f"<details><summary>config as run</summary><pre>{html.escape(config)}</pre>"
            "</details>",
            width=WIDTH,
        ),
    )
    out.write_text(file_html(layout, INLINE, title), encoding="utf-8")
    return {"cycles": cycles, "points_per_series": len(shown_t), "events": len(events)}
