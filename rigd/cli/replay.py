"""``rigd replay RUN.mcap``: explain a run, re-execute it, salvage a cut log."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from rigd.config import RigConfig, load
from rigd.core.runner import EXIT_USAGE
from rigd.errors import ConfigError
from rigd.replay.envelope import PageSeries
from rigd.replay.logfile import RunFile, Source, as_run, open_run
from rigd.replay.report import render_text, to_dict
from rigd.replay.salvage import salvage
from rigd.replay.summary import Summary, Tap, summarize_run
from rigd.replay.verify import verify, what_if


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="rigd replay", description=__doc__)
    p.add_argument("log", nargs="?", type=Path, help="a run's MCAP file (complete or cut)")
    p.add_argument("--json", action="store_true", help="the summary as JSON on stdout")
    p.add_argument("--plot", type=Path, metavar="PNG", help="write the run's figure")
    p.add_argument(
        "--html",
        type=Path,
        metavar="HTML",
        help="write the run's page: zoomable plots, states, faults, steps (needs rigd[report])",
    )
    p.add_argument("--against", metavar="TOML|MCAP", help="show how another config differs")
    p.add_argument(
        "--verify",
        action="store_true",
        help="re-execute the recorded bytes and compare every command and state",
    )
    p.add_argument(
        "--what-if",
        type=Path,
        metavar="TOML",
        help="the commands another config would have sent (open loop)",
    )
    p.add_argument(
        "--salvage",
        nargs=2,
        type=Path,
        metavar=("IN", "OUT"),
        help="rewrite the intact part of IN as a complete, indexed MCAP",
    )
    return p


@contextmanager
def progress_bar(total: int, enabled: bool, unit: str = "B") -> Iterator[Callable[[int], None]]:
    if not enabled:
        yield lambda n: None
        return
    from tqdm import tqdm

    with tqdm(total=total, unit=unit, unit_scale=True, leave=False, file=sys.stderr) as bar:
        yield bar.update


def summarize(path: Source, show_progress: bool = False, tap: Tap | None = None) -> Summary:
    """The run's summary (a split run's parts read as one), with a progress bar."""
    run = as_run(path)
    with progress_bar(run.size_bytes, show_progress) as tick:
        return summarize_run(run.parts, tick, tap)


def _other_config(spec: str) -> RigConfig:
    p = Path(spec)
    return open_run(p).config if p.suffix == ".mcap" else load(p)


def main(argv: Sequence[str]) -> int:
    args = build_parser().parse_args(list(argv))
    interactive = sys.stderr.isatty() and not args.json
    try:
        if args.salvage:
            src, dst = args.salvage
            open_run(src)
            rep = salvage(src, dst)
            print(
                f"{src}: {rep.end}; wrote {rep.messages} messages from {rep.chunks} intact "
                f"chunks to {dst} ({rep.bad_chunks} bad chunks skipped)"
            )
            return 0
        if args.log is None:
            build_parser().error("a log file is needed")
        run = open_run(args.log)  # once: every reader below is handed the run
        if args.verify:
            return _verify(run, interactive)
        if args.what_if:
            return _what_if(run, load(args.what_if), args.json, args.plot)
        series = _page_series() if args.html else None  # the page, in the same pass
        summary = summarize(run, interactive, series)
        against = _other_config(args.against) if args.against else None
        d = to_dict(summary, against)
        print(json.dumps(d, indent=2) if args.json else render_text(d))
        if args.plot:
            from rigd.replay.plot import plot

            plot(summary, d, args.plot)
            if not args.json:
                print(f"plot: {args.plot}")
        if series is not None:
            _html(run, summary, d, series, args.html, args.json)
        return 0
    except (ConfigError, ValueError, OSError) as exc:
        print(f"rigd replay: {exc}".splitlines()[0], file=sys.stderr)
        return EXIT_USAGE


def _verify(path: RunFile, interactive: bool) -> int:
    with progress_bar(0, interactive, unit=" cycles") as tick:
        result = verify(path, progress=tick)
    if result.exact:
        notes = "".join(f" ({note})" for note in result.notes)
        print(f"reproduced {result.cycles} cycles exactly{notes}")
        return 0
    div = result.first_divergence
    if div is None:
        print("nothing to verify: " + "; ".join(result.notes))
        return 1
    print(
        f"diverged at cycle {div['cycle']} (t = {div['t']:.6f} s), after {result.cycles - 1} "
        "identical cycles:"
    )
    for key, both in div["differs"].items():
        print(f"  {key}: recorded {_shown(both['recorded'])}, replayed {_shown(both['replayed'])}")
    return 1


def _page_series() -> PageSeries:
    """What the page draws, gathered as the summary reads the log; refused in one
    line, before the pass, when Bokeh is missing."""
    try:
        import bokeh  # noqa: F401
    except ImportError as exc:
        raise ConfigError("--html", "", f"needs {exc.name}: pip install 'rigd[report]'") from None
    return PageSeries()


def _html(
    log: RunFile, summary: Summary, d: dict[str, Any], series: PageSeries, out: Path, quiet: bool
) -> None:
    from rigd.replay.html import write_report

    drawn = write_report(log, summary, d, series, out)
    if not quiet:
        print(
            f"html: {out} ({drawn['points_per_series']} points a series, {drawn['cycles']} cycles)"
        )


def _shown(value: object) -> str:
    """A logged value as the log's JSON has it: a cycle without one has null."""
    return "null" if value is None else repr(value)


def _what_if(path: RunFile, other: RigConfig, as_json: bool, png: Path | None) -> int:
    rows = what_if(path, other)
    if png is not None:
        from rigd.replay.plot import plot_what_if

        plot_what_if(rows, png)
    diffs = [abs(b - a) for _, a, b, _ in rows]
    report = {
        "open_loop": True,
        "note": "the recorded frames replayed through another config; the rig reacted to the "
        "original commands, so these are the commands it WOULD have sent, not a new run",
        "cycles": len(rows),
        "max_abs_du": max(diffs, default=0.0),
        "mean_abs_du": sum(diffs) / len(diffs) if diffs else 0.0,
        "final_state": rows[-1][3] if rows else None,
        "commands": [
            {"t": t, "u_recorded": a, "u_what_if": b, "state": st}
            for t, a, b, st in rows[:: max(1, len(rows) // 2000)]
        ],
    }
    if as_json:
        print(json.dumps(report, indent=2))
    else:
        print("WHAT-IF (open loop: the rig reacted to the original commands, not to these)")
        print(
            f"  cycles {report['cycles']}, throttle difference max {report['max_abs_du']:.4f}"
            f", mean {report['mean_abs_du']:.4f}; what-if state at the end: "
            f"{report['final_state']}"
        )
    return 0
