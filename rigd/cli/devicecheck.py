"""``rigd device-check --port PORT``: does the device on PORT keep protocol v1
and its device rules? Run it with the propeller off: it commands 3 % at most
(never over 5 %). A table of checks; exit 0 only when every one passes."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence

from rigd.core.runner import EXIT_USAGE
from rigd.devicecheck.checks import Check

EXIT_FAILED = 1


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="rigd device-check", description=__doc__)
    p.add_argument("--port", required=True, help="the device's serial port (/dev/ttyACM0, a pty)")
    p.add_argument("--yes", action="store_true", help="the propeller is off: do not ask")
    p.add_argument("--json", action="store_true", help="the checks as JSON on stdout")
    return p


def _confirmed(yes: bool) -> bool:
    if yes:
        return True
    if not sys.stdin.isatty():
        print("rigd device-check: the propeller must be off; say so with --yes", file=sys.stderr)
        return False
    answer = input("rigd device-check runs the motor at up to 3 %. Is the propeller off? [y/N] ")
    return answer.strip().lower() in ("y", "yes")


def main(argv: Sequence[str]) -> int:
    args = build_parser().parse_args(list(argv))
    if not _confirmed(args.yes):
        return EXIT_USAGE
    from rigd.devicecheck import procedure
    from rigd.devicecheck.session import Session

    try:
        session = Session(args.port)
    except OSError as exc:  # pyserial's SerialException is an OSError
        print(f"rigd device-check: cannot open {args.port}: {exc}", file=sys.stderr)
        return EXIT_USAGE
    quiet = args.json or not sys.stderr.isatty()
    try:
        results = procedure.run(
            session, (lambda _: None) if quiet else (lambda s: print(f"… {s}", file=sys.stderr))
        )
    finally:
        session.close()
    if args.json:
        print(json.dumps([r.as_dict() for r in results], indent=2))
    else:
        _table(results)
    return 0 if all(r.ok for r in results) else EXIT_FAILED


def _table(results: list[Check]) -> None:
    from rich.console import Console
    from rich.table import Table

    warned = sum(not r.passed and r.warning for r in results)
    title = f"rigd device-check: {sum(r.passed for r in results)}/{len(results)} pass"
    table = Table(title=title + (f", {warned} warning" if warned else ""))
    for col in ("check", "figure", "limit", "result"):
        table.add_column(col)
    for r in results:
        verdict = "pass" if r.passed else "[yellow]warning[/]" if r.warning else "[bold red]FAIL[/]"
        table.add_row(r.name, r.figure, r.limit, verdict)
    Console().print(table)
