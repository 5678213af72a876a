"""structlog, configured once at the entry point: readable on a terminal, JSON otherwise.

The lines go to stderr through a thread. Whoever reads stderr can stop reading:
a pipe nobody drains, a terminal on hold (Ctrl-S), a slow journald. A direct
write would then block the control loop mid-cycle. Here the loop only queues
the line; past ``MAX_LINES`` queued, new lines are dropped and counted, and the
writer thread says how many once it catches up.
"""

from __future__ import annotations

import atexit
import logging
import queue
import sys
import threading
from typing import Literal, TextIO

import structlog

LogFormat = Literal["auto", "console", "json"]
MAX_LINES = 10_000
DRAIN_S = 2.0


class BackgroundStream:
    """A text stream whose writes never block: a thread does the real writing."""

    def __init__(self, out: TextIO, max_items: int = MAX_LINES) -> None:
        self.out = out
        self.dropped = 0
        self._q: queue.Queue[str | threading.Event] = queue.Queue(max_items)
        self._thread = threading.Thread(target=self._run, name="rigd-stderr", daemon=True)
        self._thread.start()

    def write(self, text: str) -> int:
        try:
            self._q.put_nowait(text)
        except queue.Full:
            self.dropped += 1
        return len(text)

    def flush(self) -> None:
        """Nothing to do here: the thread flushes after each write."""

    def isatty(self) -> bool:
        return self.out.isatty()

    def drain(self, timeout_s: float = DRAIN_S) -> None:
        """Wait (boundedly) until what was queued is written: at exit, and in tests."""
        done = threading.Event()
        try:
            self._q.put(done, timeout=timeout_s)
        except queue.Full:
            return
        done.wait(timeout_s)

    def _run(self) -> None:
        reported = 0
        while True:
            item = self._q.get()
            if isinstance(item, threading.Event):  # drain() waits for the thread to get here
                item.set()
                continue
            try:
                if self.dropped > reported:
                    self.out.write(f"rigd: {self.dropped - reported} log lines dropped\n")
                    reported = self.dropped
                self.out.write(item)
                self.out.flush()
            except (OSError, ValueError):
                pass  # stderr closed: nothing more can be said there


class _ToStructlog(logging.Handler):
    """The standard library's log records (asyncio's, the serial library's) as rigd's
    own lines: without it, Python's last-resort handler writes a bare text line
    ("Fatal write error on serial transport") into a stream of JSON."""

    def emit(self, record: logging.LogRecord) -> None:
        try:
            extra: dict[str, str] = {"logger": record.name}
            if record.exc_info and record.exc_info[1] is not None:
                extra["error"] = repr(record.exc_info[1])
            structlog.get_logger(record.name).log(record.levelno, record.getMessage(), **extra)
        except Exception:
            self.handleError(record)


def configure(fmt: LogFormat = "auto", level: int = logging.INFO) -> BackgroundStream:
    console = fmt == "console" or (fmt == "auto" and sys.stderr.isatty())
    renderer: structlog.typing.Processor = (
        structlog.dev.ConsoleRenderer() if console else structlog.processors.JSONRenderer()
    )
    stream = BackgroundStream(sys.stderr)
    atexit.register(stream.drain)
    structlog.configure(
        processors=[
            structlog.processors.add_log_level,
            structlog.processors.TimeStamper(fmt="iso", utc=True),
            renderer,
        ],
        wrapper_class=structlog.make_filtering_bound_logger(level),
        logger_factory=structlog.PrintLoggerFactory(file=stream),  # type: ignore[arg-type]
        cache_logger_on_first_use=True,
    )
    root = logging.getLogger()
    root.handlers[:] = [_ToStructlog()]
    root.setLevel(logging.WARNING)
    return stream
