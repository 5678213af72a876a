"""The control path stays lean: no I/O inside the cycle (regression guards, not timings)."""

from __future__ import annotations

import os
import socket
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import pytest

from cyclekit import Driver
from rigd.core.protocol import STATUS_ARMED


class IOInCycle(AssertionError):
    pass


_guard = {"on": False, "seen": []}  # one audit hook for the whole session; off by default


def _audit(event: str, args: tuple[Any, ...]) -> None:
    if _guard["on"] and (
        event in ("open", "os.system", "subprocess.Popen") or event.startswith("socket.")
    ):
        _guard["seen"].append(event)


sys.addaudithook(_audit)


@contextmanager
def no_io(monkeypatch: pytest.MonkeyPatch) -> Iterator[list[str]]:
    """Fail on any file open, socket, subprocess or raw fd read/write. Audit hooks
    see opens, sockets and subprocesses; os.read and os.write have no audit
    event, so they are replaced for the duration (stdlib, not our code)."""

    def refuse(*_: Any) -> Any:
        raise IOInCycle("raw fd I/O inside the cycle")

    monkeypatch.setattr(os, "read", refuse)
    monkeypatch.setattr(os, "write", refuse)
    monkeypatch.setattr(socket, "socket", refuse)
    _guard["seen"], _guard["on"] = [], True
    try:
        yield _guard["seen"]  # type: ignore[misc]
    finally:
        _guard["on"] = False


def test_control_cycle_does_no_io(monkeypatch: pytest.MonkeyPatch) -> None:
    """Calibration, lift and holding: thousands of ControlCycle.step calls open no
    file, socket or subprocess and read or write no file descriptor."""
    d = Driver()
    with no_io(monkeypatch) as seen:
        for _ in range(150):  # still: calibrate
            d.tick(d.pose_frame(0.0))
        for k in range(400):  # lift, then hold
            d.tick(d.pose_frame(min(0.6, k * 0.01)), d.status(STATUS_ARMED))
    assert seen == []
    assert d.cycle.snapshot.state.value in ("RUN", "LIFT")


def test_the_guard_catches_io(monkeypatch: pytest.MonkeyPatch) -> None:
    """The guard is able to fail: an open() inside it is seen."""
    with no_io(monkeypatch) as seen, open(os.devnull, "rb"):
        pass
    assert seen == ["open"]


def test_log_lines_never_block_when_nobody_reads_stderr() -> None:
    """With stderr a pipe nobody reads (as when a supervisor stalls), 20 000 log lines
    all return at once: the pipe fills, then the queue, then lines are dropped and
    counted. Written directly, the first full pipe would have blocked the loop."""
    import os

    from rigd.runtime.diagnostics import BackgroundStream

    r, w = os.pipe()
    out = os.fdopen(w, "w")
    stream = BackgroundStream(out, max_items=100)
    line = "x" * 200 + "\n"
    for _ in range(20_000):  # 4 MB against a 64 KiB pipe
        stream.write(line)
    assert stream.dropped > 0
    with os.fdopen(r, "rb") as reader:  # unblock the writer thread, then tidy up
        os.set_blocking(r, False)
        while reader.read(1 << 16):
            pass


STDLIB_RECORD = """
import logging
from rigd.runtime.diagnostics import configure
stream = configure("json")
lost = OSError(5, "EIO")
logging.getLogger("asyncio").error("Fatal write error on serial transport", exc_info=lost)
logging.getLogger("asyncio").info("below the level: not shown")
stream.drain()
"""


def test_stdlib_log_records_become_json_lines_too() -> None:
    """A record of the standard library's logging (asyncio reports a lost serial
    port that way) comes out as one JSON line like rigd's own, never as bare
    text in the JSON stream; records below WARNING are not shown."""
    import json
    import subprocess
    import sys

    r = subprocess.run(
        [sys.executable, "-c", STDLIB_RECORD], capture_output=True, text=True, timeout=60
    )
    assert r.returncode == 0, r.stderr
    (line,) = r.stderr.splitlines()
    rec = json.loads(line)
    assert rec["event"] == "Fatal write error on serial transport"
    assert rec["level"] == "error" and rec["logger"] == "asyncio" and "EIO" in rec["error"]
