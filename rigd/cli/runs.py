"""``rigd runs [DIR …]``: every run of every rig in the log directories, one line
each, newest first, as ``git log --oneline`` lists commits: when, rig,
duration, mode, how it ended, the first step's settling and overshoot, the file.

It reads the summary each log carries (a few kilobytes, not the log). A run cut
without one is listed by its file name and marked; ``--salvage`` reads such
logs whole to summarise what they hold. ``--html index.html`` also writes the
listing as a page with trends per rig, linking each run's page
(rigd.replay.index_html).
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import orjson

from rigd.cli.rigs import rig_name
from rigd.errors import EXIT_USAGE
from rigd.replay import runindex


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="rigd runs", description=__doc__)
    p.add_argument(
        "dirs", nargs="*", type=Path, default=[Path("logs")], metavar="DIR",
        help="log directories (or files); default ./logs",
    )  # fmt: skip
    p.add_argument("--rig", type=rig_name, metavar="NAME", help="only this rig's runs")
    p.add_argument("--since", metavar="WHEN", help="only runs since: 2026-12-14, 7d, 12h (UTC)")
    p.add_argument("--faulted", action="store_true", help="only runs that faulted")
    p.add_argument("--json", action="store_true", help="the summaries as JSON lines")
    p.add_argument(
        "--salvage", action="store_true", help="read the logs of runs cut without a summary"
    )
    p.add_argument(
        "--html", type=Path, metavar="FILE",
        help="also one page of the runs listed, with trends per rig, linking each run's page",
    )  # fmt: skip
    return p


def _run_page(first: Path, out: Path) -> None:
    """The run's own page, as `rigd replay --html` makes it."""
    from rigd.replay.html import write_page
    from rigd.replay.logfile import open_run

    write_page(open_run(first), out)


def _html(chosen: list[runindex.Run], out: Path, title: str) -> None:
    from rigd.replay import index_html

    made: list[Path] = []

    def page(first: Path, to: Path) -> None:
        _run_page(first, to)
        made.append(to)

    links = index_html.make_pages(chosen, out, page)
    index_html.write_index(chosen, links, out, title)
    print(f"html: {out} ({len(chosen)} runs; {len(made)} run pages made in {out.stem}_runs/)")


def main(argv: Sequence[str]) -> int:
    args = build_parser().parse_args(argv)
    missing = [str(d) for d in args.dirs if not d.exists()]
    if missing:
        print(f"rigd runs: no such directory: {', '.join(missing)}", file=sys.stderr)
        return EXIT_USAGE
    try:
        since = None if args.since is None else runindex.since_s(args.since, time.time())
    except ValueError as exc:
        print(f"rigd runs: {exc}", file=sys.stderr)
        return EXIT_USAGE
    found = runindex.runs(args.dirs, salvaged=args.salvage)
    chosen = runindex.select(found, args.rig, since, args.faulted)
    out = sys.stdout
    for r in chosen:
        if args.json:
            row = {"path": str(r.path), "start_s": r.start_s, "cut": r.cut, **(r.summary or {})}
            out.write(orjson.dumps(row).decode() + "\n")
        else:
            out.write(runindex.line(r) + "\n")
    if args.html is not None:
        try:
            import bokeh  # noqa: F401
        except ImportError:
            print("rigd runs: --html needs bokeh: pip install 'rigd[report]'", file=sys.stderr)
            return EXIT_USAGE
        _html(chosen, args.html, "rigd runs: " + " ".join(map(str, args.dirs)))
    return 0
