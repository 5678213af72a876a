"""Running the real `rigd` process against `rigd sim` on a real pty, for the tests.

Nothing here sleeps: a helper starts processes and waits for them to end, or
for a line of their output.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

from conftest import ROOT
from logcheck import RunLog, only_log, read_log

RIGD = [sys.executable, "-m", "rigd"]
T = TypeVar("T")


def one_cpu() -> None:
    """Run the daemon and its device on the same CPU. The build machines stall
    one CPU at a time too; a stall that hits only the daemon rightly trips the
    device watchdog, which would fail these runs by chance. On one CPU a stall
    hits both, and the device credits its own pauses (tested with SIGSTOP, which
    stops one process whatever its CPU)."""
    os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})


# The device stands for an MCU, which has a CPU of its own: a busy host must not
# starve it. Where the host allows SCHED_FIFO (root, or an RLIMIT_RTPRIO), it runs
# at this priority; elsewhere it stays an ordinary task and shares the daemon's fate.
DEVICE_RT_PRIORITY = 20


def mcu_like() -> None:
    """The device's process: on the daemon's CPU (one_cpu), at real-time priority
    where permitted."""
    one_cpu()
    with contextlib.suppress(OSError):
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(DEVICE_RT_PRIORITY))


@dataclass
class Device:
    """A `rigd sim` process: its port, and at exit what it did (its DEVICE line)."""

    port: str
    proc: subprocess.Popen[str]
    summary: dict[str, Any] = field(default_factory=dict)
    motor_lines: list[dict[str, Any]] = field(default_factory=list)  # `--firmware`: MOTOR

    def wait_for(self, prefix: str) -> dict[str, Any]:
        """Block until the device prints a line starting with ``prefix``; its JSON."""
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            if line.startswith(prefix + " "):
                return json.loads(line[len(prefix) + 1 :])  # type: ignore[no-any-return]
        raise AssertionError(f"the device ended without a {prefix} line")

    def wait_for_motor(self, on: bool) -> dict[str, Any]:
        """Block until the firmware's modelled motor starts (``on``) or stops; that
        MOTOR line (every MOTOR line read is kept in ``motor_lines``)."""
        while True:
            line = self.wait_for("MOTOR")
            self.motor_lines.append(line)
            if line["on"] is on:
                return line


@contextmanager
def device(args: list[str]) -> Iterator[Device]:
    """A device process that prints `PORT <path>` and serves until stdin closes."""
    proc = subprocess.Popen(
        args, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, preexec_fn=mcu_like
    )
    assert proc.stdout is not None and proc.stdin is not None
    line = proc.stdout.readline()
    assert line.startswith("PORT "), line
    dev = Device(line.split()[1], proc)
    try:
        yield dev
    finally:
        proc.stdin.close()  # the lifeline: the device exits and reports
        for rest in proc.stdout:
            if rest.startswith("DEVICE "):
                dev.summary = json.loads(rest[len("DEVICE ") :])
            elif rest.startswith("MOTOR "):
                dev.motor_lines.append(json.loads(rest[len("MOTOR ") :]))
        proc.wait(10)


def sim(*flags: str) -> list[str]:
    return [*RIGD, "sim", "--lifeline", *flags]


def rigd(
    *args: str,
    timeout: float = 120,
    preexec: Callable[[], None] = one_cpu,
    env: dict[str, str] | None = None,
) -> subprocess.CompletedProcess[str]:
    """The daemon, to its end; ``env`` adds to the environment."""
    return subprocess.run(
        [*RIGD, *args, "--log-format", "json"],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=ROOT,
        preexec_fn=preexec,
        env=None if env is None else {**os.environ, **env},
    )


def faulted_run(
    tmp_path: Path, sim_flags: list[str], duration_s: float, code: str, *rigd_args: str
) -> tuple[RunLog, subprocess.CompletedProcess[str], Device]:
    """A run against `rigd sim` with ``sim_flags`` that must end in FAULT(``code``)."""
    with device(sim(*sim_flags)) as dev:
        r = rigd(
            "--port",
            dev.port,
            "--duration",
            str(duration_s),
            "--log-dir",
            str(tmp_path),
            "--raw",
            *rigd_args,
        )
    assert r.returncode == 3, r.stderr[-2000:]
    log = read_log(only_log(tmp_path))
    faults = log.faults()
    assert [f["code"] for f in faults] == [code], faults
    return log, r, dev


def run_until(
    args: list[str],
    when: Callable[[dict[str, Any]], bool],
    act: Callable[[subprocess.Popen[str]], None],
    *,
    new_session: bool = False,
    timeout_s: float = 180.0,
) -> tuple[int, list[dict[str, Any]]]:
    """Start the daemon with ``args``; at the first JSON log line for which
    ``when`` holds, call ``act(proc)``; then wait for the end of its output (the
    log writer and the device share it, so that is when the last has exited).
    A daemon still running after ``timeout_s`` is killed (the test then fails on
    its exit status): a line that never comes must not hang the suite."""
    proc = subprocess.Popen(
        [*RIGD, *args, "--log-format", "json"],
        stderr=subprocess.PIPE,
        text=True,
        cwd=ROOT,
        preexec_fn=one_cpu,
        start_new_session=new_session,
    )
    assert proc.stderr is not None
    lines: list[dict[str, Any]] = []
    acted = False
    timed_out = threading.Event()

    def kill() -> None:
        timed_out.set()
        proc.kill()

    watchdog = threading.Timer(timeout_s, kill)
    watchdog.start()
    try:
        for line in proc.stderr:
            if timed_out.is_set():
                raise AssertionError(f"daemon killed after {timeout_s} s: {lines[-3:]}")
            rec = json.loads(line)
            lines.append(rec)
            if not acted and when(rec):
                acted = True
                act(proc)
        assert not timed_out.is_set(), f"daemon killed after {timeout_s} s: {lines[-3:]}"
        return proc.wait(60), lines
    finally:
        watchdog.cancel()


def state_is(name: str) -> Callable[[dict[str, Any]], bool]:
    return lambda rec: rec.get("event") == "state" and rec.get("state") == name


def send(sig: signal.Signals) -> Callable[[subprocess.Popen[str]], None]:
    return lambda proc: proc.send_signal(sig)


def first_seen(
    cond: threading.Condition,
    items: list[T],
    when: Callable[[T], bool],
    timeout: float,
    what: str,
    ended: Callable[[], bool] = lambda: False,
) -> T:
    """The first of ``items`` (appended under ``cond``, which is notified then) for
    which ``when`` holds, waiting on the condition for it: no sleeping."""
    seen = 0
    with cond:
        while True:
            for item in items[seen:]:
                if when(item):
                    return item
            seen = len(items)
            if ended():
                raise AssertionError(f"the daemon ended first: {items[-5:]}")
            if not cond.wait(timeout):
                raise AssertionError(f"no such {what} in {timeout} s: {items[-5:]}")


class Daemon:
    """The daemon in the background, for tests that talk to it while it runs. A
    thread collects its JSON log lines, and :meth:`wait_for` waits on a condition
    for one (no sleeping). Leaving the block kills it if it is still running."""

    def __init__(self, args: list[str], env: dict[str, str] | None = None) -> None:
        self.args = args
        self.env = None if env is None else {**os.environ, **env}
        self.lines: list[dict[str, Any]] = []
        self._cond = threading.Condition()
        self._ended = False

    def __enter__(self) -> Daemon:
        self.proc = subprocess.Popen(
            [*RIGD, *self.args, "--log-format", "json"],
            stderr=subprocess.PIPE,
            text=True,
            cwd=ROOT,
            env=self.env,
            preexec_fn=one_cpu,
        )
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()
        return self

    def _read(self) -> None:
        assert self.proc.stderr is not None
        try:
            for line in self.proc.stderr:
                try:
                    rec = json.loads(line)
                except ValueError:
                    rec = {"raw": line}
                with self._cond:
                    self.lines.append(rec)
                    self._cond.notify_all()
        finally:
            with self._cond:
                self._ended = True
                self._cond.notify_all()

    def wait_for(
        self, when: Callable[[dict[str, Any]], bool], timeout: float = 60
    ) -> dict[str, Any]:
        """The first log line for which ``when`` holds (waiting for it if need be)."""
        return first_seen(self._cond, self.lines, when, timeout, "log line", lambda: self._ended)

    def wait(self) -> int:
        """Its exit status, once it and its log writer have finished."""
        code = self.proc.wait(60)
        self._reader.join(60)
        return code

    def __exit__(self, *exc: object) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
        self.wait()


class Notify:
    """A fake ``$NOTIFY_SOCKET`` (an abstract datagram socket, as systemd's): what
    the daemon says to its service manager, and :meth:`wait_for` one of them (a
    condition, no sleeping). ``STATUS=RUN 89.9° u=0.52`` comes once a second."""

    def __init__(self) -> None:
        self.name = f"@rigd-test-{os.getpid()}-{id(self):x}"
        self.messages: list[str] = []
        self._cond = threading.Condition()
        self._done = threading.Event()
        self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self._sock.bind("\0" + self.name[1:])
        self._sock.settimeout(0.2)  # how soon the reader sees the block end
        self._reader = threading.Thread(target=self._receive, daemon=True)

    def __enter__(self) -> Notify:
        self._reader.start()
        return self

    def _receive(self) -> None:
        while not self._done.is_set():
            try:
                data = self._sock.recv(4096)
            except TimeoutError:
                continue
            with self._cond:
                self.messages.append(data.decode())
                self._cond.notify_all()

    def wait_for(self, when: Callable[[str], bool], timeout: float = 60) -> str:
        """The first message for which ``when`` holds (waiting for it if need be)."""
        return first_seen(self._cond, self.messages, when, timeout, "message")

    def __exit__(self, *exc: object) -> None:
        self._done.set()
        self._reader.join()
        self._sock.close()


def holding(target_deg: float, within_deg: float) -> Callable[[str], bool]:
    """A STATUS= of the daemon in RUN, its angle within ``within_deg`` of the target."""

    def check(message: str) -> bool:
        words = message.removeprefix("STATUS=").split()
        if not message.startswith("STATUS=RUN ") or not words[1].endswith("°"):
            return False
        return abs(float(words[1][:-1]) - target_deg) <= within_deg

    return check


# The control socket of a running daemon (`rigd ctl`), as a user and a viewer reach it.
def ctl(sock: Path, *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [*RIGD, "ctl", "--socket", str(sock), *args], capture_output=True, text=True, timeout=30
    )


def watch(sock: Path) -> Iterator[dict[str, Any]]:
    """The daemon's status stream, 10 a second, until it closes."""
    with socket.socket(socket.AF_UNIX) as s:
        s.connect(str(sock))
        s.sendall(b'{"cmd": "watch"}\n')
        with s.makefile("rb") as lines:
            for line in lines:
                yield json.loads(line)["status"]


def first(stream: Iterator[dict[str, Any]], what: Any, within: int = 300) -> dict[str, Any]:
    """The first status for which ``what`` holds, within ``within`` statuses."""
    for _, status in zip(range(within), stream, strict=False):
        if what(status):
            return status
    raise AssertionError("not seen in the status stream")
