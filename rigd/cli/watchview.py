"""``rigd ctl watch`` on a terminal: the rig at a glance, refreshing in place (rich)."""

from __future__ import annotations

import json
import os
import sys
from collections.abc import Iterator
from typing import Any

from rich.console import Console
from rich.live import Live
from rich.table import Table
from rich.text import Text

_STATE_STYLE = {
    "RUN": "bold green",
    "LANDING": "bold yellow",
    "FAULT": "bold white on red",
    "LOCKED": "bold black on yellow",
    "DONE": "bold blue",
}


def _bar(fraction: float | None, width: int = 30) -> Text:
    if fraction is None:
        return Text("—")
    filled = round(max(0.0, min(1.0, fraction)) * width)
    return Text("█" * filled + "·" * (width - filled), style="cyan")


def _num(value: float | None, fmt: str, unit: str) -> str:
    return "—" if value is None else f"{value:{fmt}}{unit}"


def render(status: dict[str, Any]) -> Table:
    """One status object as a two-column table."""
    table = Table.grid(padding=(0, 2))
    table.add_column(style="dim", justify="right")
    table.add_column()
    state = status.get("state", "?")
    table.add_row("state", Text(f" {state} ", style=_STATE_STYLE.get(state, "bold")))
    theta, setpoint = status.get("theta_deg"), status.get("setpoint_deg")
    angle = f"{_num(theta, '6.1f', '°')}  (setpoint {_num(setpoint, '.1f', '°')}"
    target = status.get("target_deg")
    if target is not None and target != setpoint:
        angle += f" → {target:.1f}°"
    table.add_row("angle", angle + ")")
    table.add_row("", _bar(None if theta is None else theta / 180.0))
    u = status.get("u")
    table.add_row(
        "throttle", f"{_num(u, '5.3f', '')}  {'ARMED' if status.get('arm') else 'disarmed'}"
    )
    table.add_row("", _bar(u))
    table.add_row("frame age", _num(status.get("frame_age_ms"), ".1f", " ms"))
    table.add_row("lateness", _num(status.get("late_us"), ".0f", " µs"))
    table.add_row(
        "cycles", f"{status.get('cycles', 0)}  missed {status.get('missed_deadlines', 0)}"
    )
    fault = status.get("fault")
    if fault:
        table.add_row("fault", Text(f"{fault['code']}: {fault['message']}", style="bold red"))
    lock = status.get("lock")
    if lock:
        state = "locked" if lock["locked"] else "not locked"
        table.add_row(
            "frames' clock", f"{state}, {lock['ppm']:+.1f} ppm, margin {lock['margin_us']:.0f} µs"
        )
    waiting = status.get("waiting")
    if waiting:
        values = ", ".join(f"{k}={v}" for k, v in waiting.get("values", {}).items())
        line = f"{waiting['code']}: {waiting['message']}" + (f" ({values})" if values else "")
        table.add_row("waiting", Text(line, style="yellow"))
    if status.get("locked"):
        table.add_row("locked", Text(str(status["locked"]), style="yellow"))
    if status.get("stop_reason"):
        table.add_row("stop", str(status["stop_reason"]))
    return table


def watch_view(first: dict[str, Any], rest: Iterator[dict[str, Any]], as_json: bool) -> int:
    """Show the stream until the daemon closes it or Ctrl-C."""
    try:
        if as_json:
            for reply in _chain(first, rest):
                print(json.dumps(reply["status"]), flush=True)
        else:
            with Live(render(first["status"]), console=Console(), auto_refresh=False) as live:
                for reply in rest:
                    live.update(render(reply["status"]), refresh=True)
    except KeyboardInterrupt:
        return 0
    except BrokenPipeError:  # `rigd ctl watch | head`: the reader has what it wanted
        # The Python docs' recipe: point stdout at /dev/null so the exit's flush is quiet.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    print("rigd ctl: the daemon closed the connection", file=sys.stderr)
    return 0


def _chain(first: dict[str, Any], rest: Iterator[dict[str, Any]]) -> Iterator[dict[str, Any]]:
    yield first
    yield from rest
