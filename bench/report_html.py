"""The HTML report of an hour at 500 Hz: its size and how long a browser takes to
draw it, Bokeh (what ``rigd replay --html`` writes) against Plotly with the same
data. Plain command, not a test:

    python bench/report_html.py                 # ~10 min the first time (the hour's log)
    python bench/report_html.py --hours 0.1     # a rehearsal

The hour's log is a run of the daemon's runner against the simulated rig on the
simulated clock (steps every 30 s, logged as the daemon logs), kept in
bench/.cache. Each page is opened 3 times in headless Chromium with no network
(tests/browser.py); the time is from navigation to every plot drawn (Bokeh: its
documents idle and each plot's canvas holding a drawing; Plotly: each plot's SVG
holding its traces), the median reported. Also writes the page of a real pty run
with a step and a tip-over (tests/golden/tip_over.mcap) and its screenshot,
docs/report_html.png.

Writes bench/results/report_html.json.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path[:0] = [str(ROOT), str(ROOT / "tests")]

from browser import load_page  # noqa: E402
from rigd.cli import main as rigd  # noqa: E402

WALL0 = 1_765_500_000 * 10**9
LOADS = 3
PLOTLY_PROBE = r"""
(() => {
  const plots = [...document.querySelectorAll(".js-plotly-plot")];
  const drawn = plots.filter((p) => p.querySelector(".scatterlayer path.js-line"));
  return {idle: typeof Plotly !== "undefined", plots: plots.length, drawn: drawn.length};
})()
"""


def virtual_log(cfg: Any, seconds: float, cache: Path) -> Path:
    """``seconds`` of the daemon's runner against the simulated rig on the
    simulated clock, logged as the daemon logs to ``cache`` (made once, kept)."""
    from rigd.recording.mcapfile import McapSink, run_metadata
    from rigd.sim.virtual import run_virtual

    if cache.exists():
        return cache
    cache.parent.mkdir(parents=True, exist_ok=True)
    tmp = cache.with_suffix(".part")
    sink = McapSink(tmp, run_metadata(cfg, "virtual", WALL0, seconds), WALL0, block_when_full=True)
    t0 = time.perf_counter()
    run_virtual(cfg, seconds, None, sink)
    tmp.rename(cache)
    print(f"{cache.name}: {seconds:.0f} s in {time.perf_counter() - t0:.0f} s", file=sys.stderr)
    return cache


def hour_log(hours: float) -> Path:
    from rigd.config import RigConfig

    seconds = hours * 3600
    angles = (90.0, 60.0, 120.0, 90.0)
    profile = [{"t_s": k * 30.0, "setpoint_deg": angles[k % 4]} for k in range(int(seconds // 30))]
    cfg = RigConfig.model_validate({"loop": {"rate_hz": 500.0}, "control": {"profile": profile}})
    return virtual_log(cfg, seconds, HERE / ".cache" / f"report_{hours:g}h.mcap")


def plotly_page(log: Path, out: Path) -> None:
    """The same four plots, the same decimated data, with Plotly (its script inlined)."""
    import plotly.graph_objects as go
    from plotly.subplots import make_subplots

    from rigd.replay.envelope import PageSeries
    from rigd.replay.summary import summarize_run

    series = PageSeries()
    summarize_run(log, tap=series)
    shown_t, shown = series.result()
    events = series.events
    fig = make_subplots(rows=4, cols=1, shared_xaxes=True, row_heights=[0.12, 0.4, 0.28, 0.2])
    fig.add_trace(
        go.Scatter(
            x=[e["t"] for e in events],
            y=[0] * len(events),
            mode="markers",
            text=[e["kind"] for e in events],
            name="events",
        ),
        row=1,
        col=1,
    )
    for name in ("theta", "setpoint"):
        fig.add_trace(go.Scatter(x=shown_t, y=shown[name], name=name, mode="lines"), row=2, col=1)
    for name in ("u", "p", "i", "d", "ff"):
        fig.add_trace(go.Scatter(x=shown_t, y=shown[name], name=name, mode="lines"), row=3, col=1)
    for name in ("frame_age", "late"):
        fig.add_trace(go.Scatter(x=shown_t, y=shown[name], name=name, mode="lines"), row=4, col=1)
    fig.update_layout(width=1200, height=1000)
    fig.write_html(out, include_plotlyjs=True, full_html=True)


def timed(page: Path, probe: str | None = None) -> dict[str, Any]:
    loads = [
        load_page(page, timeout_s=120, **({"probe": probe} if probe else {})) for _ in range(LOADS)
    ]
    last = loads[-1]
    return {
        "mib": round(page.stat().st_size / 2**20, 2),
        "render_s_median": round(statistics.median(x.rendered_s for x in loads), 3),
        "render_s_all": [round(x.rendered_s, 3) for x in loads],
        "console_errors": last.errors,
        "outside_requests": last.outside_requests,
        "probe": last.probe,
    }


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--hours", type=float, default=1.0)
    args = p.parse_args()
    log = hour_log(args.hours)
    out: dict[str, Any] = {
        "what": f"the HTML report of {args.hours} h at 500 Hz, Bokeh against Plotly",
        "machine": f"{platform.machine()}, {os.cpu_count()} CPUs, {platform.platform()}, "
        f"Python {platform.python_version()}",
        "command": "python bench/report_html.py " + " ".join(sys.argv[1:]),
        "log_mib": round(log.stat().st_size / 2**20, 1),
    }
    with tempfile.TemporaryDirectory() as tmp:
        bokeh = Path(tmp) / "bokeh.html"
        t0 = time.perf_counter()
        assert rigd(["replay", str(log), "--html", str(bokeh)]) == 0
        out["bokeh"] = {"write_s": round(time.perf_counter() - t0, 1), **timed(bokeh)}
        plotly = Path(tmp) / "plotly.html"
        t0 = time.perf_counter()
        plotly_page(log, plotly)
        out["plotly"] = {
            "write_s": round(time.perf_counter() - t0, 1),
            **timed(plotly, PLOTLY_PROBE),
        }
        golden = Path(tmp) / "tip_over.html"
        assert (
            rigd(
                ["replay", str(ROOT / "tests" / "golden" / "tip_over.mcap"), "--html", str(golden)]
            )
            == 0
        )
        shot = load_page(golden)
        (ROOT / "docs" / "report_html.png").write_bytes(shot.screenshot)
        out["tip_over_page"] = {
            "mib": round(golden.stat().st_size / 2**20, 2),
            "render_s": round(shot.rendered_s, 3),
            "probe": shot.probe,
            "console_errors": shot.errors,
            "screenshot": "docs/report_html.png",
        }
    (HERE / "results" / "report_html.json").write_text(json.dumps(out, indent=2) + "\n")
    print(json.dumps({k: out[k] for k in ("bokeh", "plotly")}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
