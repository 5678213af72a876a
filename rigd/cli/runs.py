"""``rigd runs [DIR …]``: every run of every rig in the log directories, one line
each, newest first, as ``git log --oneline`` lists commits: when, rig,
duration, mode, how it ended, the first step's settling and overshoot, the file.

It reads the summary each log carries (a few kilobytes, not the log). A run cut
without one is listed by its file name and marked; ``--salvage`` reads such
logs whole to summarise what they hold.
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
    return p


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
    return 0
