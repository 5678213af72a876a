"""Running the real `rigd` process against `rigd sim` on a real pty, for the tests.

Nothing here sleeps: a helper starts processes and waits for them to end, or
for a line of their output.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from conftest import ROOT
from logcheck import RunLog, only_log, read_log

RIGD = [sys.executable, "-m", "rigd"]


def one_cpu() -> None:
    """Run the daemon and its device on the same CPU. The build machines stall
    one CPU at a time too; a stall that hits only the daemon rightly trips the
    device watchdog, which would fail these runs by chance. On one CPU a stall
    hits both, and the device credits its own pauses (tested with SIGSTOP, which
    stops one process whatever its CPU)."""
    os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})


@dataclass
class Device:
    """A `rigd sim` process: its port, and at exit what it did (its DEVICE line)."""

    port: str
    proc: subprocess.Popen[str]
    summary: dict[str, Any] = field(default_factory=dict)

    def wait_for(self, prefix: str) -> dict[str, Any]:
        """Block until the device prints a line starting with ``prefix``; its JSON."""
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            if line.startswith(prefix + " "):
                return json.loads(line[len(prefix) + 1 :])  # type: ignore[no-any-return]
        raise AssertionError(f"the device ended without a {prefix} line")


@contextmanager
def device(args: list[str]) -> Iterator[Device]:
    """A device process that prints `PORT <path>` and serves until stdin closes."""
    proc = subprocess.Popen(
        args, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, preexec_fn=one_cpu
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
) -> tuple[int, list[dict[str, Any]]]:
    """Start the daemon with ``args``; at the first JSON log line for which
    ``when`` holds, call ``act(proc)``; then wait for the end of its output (the
    log writer and the device share it, so that is when the last has exited)."""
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
    for line in proc.stderr:
        rec = json.loads(line)
        lines.append(rec)
        if not acted and when(rec):
            acted = True
            act(proc)
    return proc.wait(60), lines


def state_is(name: str) -> Callable[[dict[str, Any]], bool]:
    return lambda rec: rec.get("event") == "state" and rec.get("state") == name


def send(sig: signal.Signals) -> Callable[[subprocess.Popen[str]], None]:
    return lambda proc: proc.send_signal(sig)
