"""``rigd clear-fault``: show why the rig is latched, then clear the latch.

After an unclean end (a FAULT, a crash, a kill, the watchdog) the daemon starts
disarmed and stays in LOCKED. An operator who has looked at the rig clears the
latch here, then restarts the service to arm (`systemctl restart rigd`).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from rigd.cli import rigs
from rigd.config import load
from rigd.core.runner import EXIT_USAGE
from rigd.errors import ConfigError
from rigd.service import latch


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="rigd clear-fault", description=__doc__)
    p.add_argument("--config", help="rig.toml, for service.state_dir")
    p.add_argument(
        "--state-dir", help="the state directory (default: the config's, else $STATE_DIRECTORY)"
    )
    rigs.add_rig_option(p, f"its state directory {rigs.STATE_DIR.format('NAME')}")
    p.add_argument("--yes", action="store_true", help="clear without asking")
    p.add_argument("--show", action="store_true", help="only show the latch, clear nothing")
    return p


def main(argv: Sequence[str]) -> int:
    args = build_parser().parse_args(list(argv))
    configured = args.state_dir or (rigs.STATE_DIR.format(args.rig) if args.rig else "")
    if not configured and args.config:
        try:
            configured = load(args.config).service.state_dir
        except ConfigError as exc:
            print(f"rigd clear-fault: config error: {exc}", file=sys.stderr)
            return EXIT_USAGE
    state = latch.state_dir(configured)
    if state is None:
        print(
            "rigd clear-fault: no state directory: pass --state-dir, or set "
            "service.state_dir (systemd sets $STATE_DIRECTORY)",
            file=sys.stderr,
        )
        return EXIT_USAGE
    held = latch.read(state)
    if held is None:
        print(f"no fault latched in {state}")
        return 0
    print(f"latched: {held.describe()}")
    if args.show:
        return 0
    if not args.yes:
        if not sys.stdin.isatty():
            print("not cleared: pass --yes to clear without a terminal", file=sys.stderr)
            return 1
        if input("clear it? [y/N] ").strip().lower() not in ("y", "yes"):
            print("not cleared")
            return 1
    latch.clear(state)
    print("cleared; restart the service to arm (systemctl restart rigd)")
    return 0
