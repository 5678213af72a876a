"""``rigd ctl``: watch and steer a running daemon through its control socket.

    rigd ctl status                 one JSON object
    rigd ctl watch                  a live view (JSON lines when not a terminal)
    rigd ctl setpoint 60            hold 60° (bounded by [ctl]; ramped)
    rigd ctl profile steps.toml     timed steps, from now
    rigd ctl land                   land and disarm; the daemon stays up
    rigd ctl stop                   land, disarm and end the run

Exit status: 0 done, 1 refused or no daemon, 2 a bad argument or profile file.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import sys
import tomllib
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from rigd.cli import rigs
from rigd.core.requests import MAX_REQUEST_BYTES, ProfileRequest
from rigd.core.runner import EXIT_USAGE

DEFAULT_SOCKET = "/run/rigd/rigd.sock"  # the unit's RuntimeDirectory=rigd


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="rigd ctl", description="Watch and steer a running rigd through its control socket."
    )
    p.add_argument(
        "--socket",
        default=os.environ.get("RIGD_CTL_SOCKET", DEFAULT_SOCKET),
        help=f"the daemon's socket (default: $RIGD_CTL_SOCKET, else {DEFAULT_SOCKET})",
    )
    rigs.add_rig_option(p, f"its socket {rigs.SOCKET.format('NAME')}, instead of --socket")
    sub = p.add_subparsers(dest="cmd", required=True, metavar="COMMAND")
    sub.add_parser("status", help="the rig's state, one JSON object")
    w = sub.add_parser("watch", help="a live view of the rig, refreshing in place")
    w.add_argument("--hz", type=float, default=10.0, help="updates per second (0.5-50)")
    w.add_argument("--json", action="store_true", help="JSON lines, even on a terminal")
    s = sub.add_parser("setpoint", help="hold an angle (degrees; ramped)")
    s.add_argument("deg", type=float)
    pr = sub.add_parser("profile", help="follow timed steps from a TOML file, from now")
    pr.add_argument("file", help="TOML: profile = [{ t_s = 0.0, setpoint_deg = 60.0 }, ...]")
    sub.add_parser("land", help="land and disarm; the daemon stays up, disarmed")
    sub.add_parser("stop", help="land, disarm and end the run")
    return p


def request_for(args: argparse.Namespace) -> dict[str, Any]:
    """The request line for the command; a bad profile file raises ValueError."""
    if args.cmd == "setpoint":
        return {"cmd": "setpoint", "deg": args.deg}
    if args.cmd == "watch":
        return {"cmd": "watch", "hz": args.hz}
    if args.cmd == "profile":
        return {"cmd": "profile", "steps": _profile_steps(Path(args.file))}
    return {"cmd": args.cmd}


def _profile_steps(path: Path) -> list[dict[str, Any]]:
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path}: cannot read: {exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{path}: TOML syntax error: {exc}") from None
    steps = data.get("profile")
    try:  # the daemon checks it again; this is for a clear message before connecting
        checked = ProfileRequest.model_validate({"cmd": "profile", "steps": steps})
    except ValidationError as exc:
        err = exc.errors(include_url=False)[0]
        where = ".".join(str(p) for p in err["loc"]).replace("steps", "profile", 1)
        raise ValueError(f"{path}: {where}: {err['msg']}") from None
    return [step.model_dump() for step in checked.steps]


def exchange(path: str, request: dict[str, Any]) -> Iterator[dict[str, Any]]:
    """Send one request; yield the replies (one, or a stream for ``watch``)."""
    line = json.dumps(request).encode() + b"\n"
    if len(line) > MAX_REQUEST_BYTES:
        raise ValueError(f"request of {len(line)} bytes: more than {MAX_REQUEST_BYTES}")
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as sock:
        sock.connect(path)
        sock.sendall(line)
        with sock.makefile("rb") as replies:
            for reply in replies:
                yield json.loads(reply)
                if request["cmd"] != "watch":
                    return


def main(argv: Sequence[str]) -> int:
    args = build_parser().parse_args(list(argv))
    if args.rig:
        args.socket = rigs.SOCKET.format(args.rig)
    try:
        request = request_for(args)
        replies = exchange(args.socket, request)
        first = next(replies, None)
    except ValueError as exc:
        print(f"rigd ctl: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except OSError as exc:
        print(
            f"rigd ctl: {args.socket}: {exc.strerror or exc} "
            "(is rigd running? is this user in its group?)",
            file=sys.stderr,
        )
        return 1
    if first is None:
        print("rigd ctl: the daemon closed the connection", file=sys.stderr)
        return 1
    if not first.get("ok"):
        print(f"rigd ctl: refused: {first.get('error')}", file=sys.stderr)
        return 1
    if args.cmd == "watch":
        from rigd.cli.watchview import watch_view

        as_json = args.json or not sys.stdout.isatty()
        return watch_view(first, replies, as_json)
    print(json.dumps(first.get("status", first), indent=2 if args.cmd == "status" else None))
    return 0
