"""The fault latch: after an unclean end, the next start never arms by itself.

A motor must not come back on because a service manager restarted a process.
Two files in the state directory (``$STATE_DIRECTORY`` under systemd) carry
that across runs:

- ``running``: written at start, marked ``armed`` when the motor is first armed,
  removed at a clean exit. If it is there, armed, at the next start, the
  previous run did not end cleanly with the motor armed at some point (a crash,
  a kill, the systemd watchdog), and a latch is written with that cause. A run
  that died before it ever armed latches nothing: the motor never ran.
- ``fault.json``: the latch. A FAULT writes it with the fault's code, message and
  values. While it is there, the daemon starts, reads frames and logs, and stays
  in LOCKED: disarmed. ``rigd clear-fault`` shows the cause and removes it.

Nothing here runs on the control path: at start, at exit, and the ``armed``
mark in a worker thread.
"""

from __future__ import annotations

import contextlib
import json
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

RUNNING = "running"
LATCH = "fault.json"


@dataclass(frozen=True)
class Latch:
    cause: str
    at_utc: str
    details: dict[str, Any]

    def describe(self) -> str:
        extra = ", ".join(f"{k}={v}" for k, v in self.details.items())
        return f"{self.cause} (at {self.at_utc}{'; ' + extra if extra else ''})"


def state_dir(configured: str) -> Path | None:
    """The configured directory, else systemd's ``$STATE_DIRECTORY``, else none
    (a run by hand outside a service keeps no latch unless asked to)."""
    where = configured or os.environ.get("STATE_DIRECTORY", "").split(":")[0]
    return Path(where) if where else None


def _utc() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())


def _write_atomic(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def read(directory: Path) -> Latch | None:
    try:
        data = json.loads((directory / LATCH).read_text())
    except FileNotFoundError:
        return None
    except (OSError, ValueError) as exc:  # unreadable or damaged: still a latch
        return Latch(f"the latch file cannot be read ({exc})", "?", {})
    return Latch(str(data.get("cause", "?")), str(data.get("at_utc", "?")), data.get("details", {}))


def write(directory: Path, cause: str, details: dict[str, Any] | None = None) -> Latch:
    latch = Latch(cause, _utc(), dict(details or {}))
    directory.mkdir(parents=True, exist_ok=True)
    payload = {"cause": latch.cause, "at_utc": latch.at_utc, "details": latch.details}
    _write_atomic(directory / LATCH, json.dumps(payload, indent=2) + "\n")
    return latch


def clear(directory: Path) -> bool:
    """Remove the latch; False when there was none."""
    try:
        (directory / LATCH).unlink()
    except FileNotFoundError:
        return False
    return True


def begin_run(directory: Path) -> Latch | None:
    """At start: latch an unclean previous end, mark this run, return the latch in force."""
    directory.mkdir(parents=True, exist_ok=True)
    marker = directory / RUNNING
    if marker.exists():
        try:
            previous = json.loads(marker.read_text())
        except (OSError, ValueError):
            previous = {}
        if previous.get("armed", True) and read(directory) is None:
            write(
                directory,
                "the previous run did not end cleanly (a crash, a kill or the watchdog)",
                {k: previous[k] for k in ("pid", "started_utc") if k in previous},
            )
    mark = {"pid": os.getpid(), "started_utc": _utc(), "armed": False}
    _write_atomic(marker, json.dumps(mark) + "\n")
    return read(directory)


def mark_armed(directory: Path) -> None:
    """The motor has been armed in this run: from now on an unclean end latches."""
    marker = directory / RUNNING
    try:
        mark = json.loads(marker.read_text())
    except (OSError, ValueError):
        mark = {}
    _write_atomic(marker, json.dumps({**mark, "armed": True}) + "\n")


def end_run(directory: Path, fault: dict[str, Any] | None) -> None:
    """At a controlled exit: latch a FAULT, then remove the running marker."""
    if fault is not None:
        write(directory, f"FAULT {fault['code']}: {fault['message']}", fault.get("values", {}))
    with contextlib.suppress(FileNotFoundError):
        (directory / RUNNING).unlink()
