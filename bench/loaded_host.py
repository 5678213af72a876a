"""The daemon on a busy bench PC: `rigd sim` over a pty, the daemon beside other work.

Plain command, not a test:

    python bench/loaded_host.py --seconds 300 --rates 200 500 --starts 10

Conditions, each at each rate for ``--seconds``:

- ``quiet``: nothing else runs;
- ``busy``: two processes spinning at nice 0, one per core (tests/hostload.py), as a
  build takes them;
- ``browser``: headless Chromium opening the 1 h HTML page (`rigd replay --html` of
  bench/report_html.py's hour at 500 Hz) again and again;
- ``busy-rt``: as ``busy``, with ``loop.rt_priority = 50`` (SCHED_FIFO), where the
  host allows it.

The simulated device stands for an MCU, which does not share the host's CPU: it
runs at SCHED_FIFO priority 20 where the host allows it (the results say whether
it did). For each run: the daemon's own timing (lateness, frame → command), its
missed deadlines, log drops, faults, the hold's true angle (the simulator's trace,
matched through the MCU clock) from 5 s into RUN to the landing, how long the
daemon took from its start to RUN, and from its last cycle to its exit.

Then ``--starts`` short runs (``--duration 6``) in each of quiet, busy and browser:
the start → RUN and last cycle → exit times of each, against the quiet median.

Writes bench/results/loaded_host.json.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(ROOT / "bench"))
from hostload import busy  # noqa: E402
from logcheck import only_log, read_log  # noqa: E402
from rigd.config import load  # noqa: E402

RIGD = [sys.executable, "-m", "rigd"]
DEVICE_RT = 20
LOOP_RT = 50


def can_fifo() -> bool:
    try:
        pid = os.fork()
    except OSError:
        return False
    if pid == 0:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
            os._exit(0)
        except OSError:
            os._exit(1)
    return os.waitpid(pid, 0)[1] == 0


def device_priority() -> None:
    with contextlib.suppress(OSError):
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(DEVICE_RT))


@contextlib.contextmanager
def browser_load(page: Path) -> Iterator[dict[str, int]]:
    """Headless Chromium opening ``page`` in a loop until the block ends."""
    from browser import load_page

    stop = threading.Event()
    count = {"loads": 0}

    def loop() -> None:
        while not stop.is_set():
            load_page(page, timeout_s=60)
            count["loads"] += 1

    thread = threading.Thread(target=loop, daemon=True)
    thread.start()
    try:
        yield count
    finally:
        stop.set()
        thread.join(120)


@contextlib.contextmanager
def condition(name: str, page: Path | None) -> Iterator[dict[str, Any]]:
    info: dict[str, Any] = {}
    if name in ("busy", "busy-rt"):
        with busy() as pids:
            info["busy_processes"] = len(pids)
            yield info
    elif name == "browser":
        assert page is not None
        with browser_load(page) as count:
            yield info
        info["page_loads"] = count["loads"]
    else:
        yield info


def config(work: Path, rate_hz: int, rt: bool) -> Path:
    toml = work / f"rig-{rate_hz}{'-rt' if rt else ''}.toml"
    toml.write_text(
        f'[serial]\nport = "sim"\n[loop]\nrate_hz = {rate_hz}.0\n'
        f"rt_priority = {LOOP_RT if rt else 0}\n"
        f"[control]\nsetpoint_deg = 90.0\n[sim]\nframe_rate_hz = {rate_hz}.0\n"
    )
    return toml


def fly(toml: Path, seconds: float, work: Path) -> dict[str, Any]:
    """One bounded run against `rigd sim` on a pty; what it measured."""
    trace, logs = work / "trace.txt", work / "logs"
    dev = subprocess.Popen(
        [*RIGD, "sim", "--lifeline", "--config", str(toml), "--trace", str(trace)],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, preexec_fn=device_priority,
    )  # fmt: skip
    assert dev.stdout is not None and dev.stdin is not None
    port = dev.stdout.readline().split()[1]
    t_start = time.monotonic()
    daemon = subprocess.Popen(
        [*RIGD, "--config", str(toml), "--port", port, "--duration", str(seconds),
         "--log-dir", str(logs), "--log-format", "json"],
        stderr=subprocess.PIPE, text=True, cwd=ROOT,
    )  # fmt: skip
    assert daemon.stderr is not None
    at: dict[str, float] = {}
    lines = []
    writer: dict[str, float] = {}
    for line in daemon.stderr:
        lines.append(line)
        with contextlib.suppress(ValueError):
            rec = json.loads(line)
            if rec.get("event") == "timing":  # logged as the loop ends
                at["loop_end"] = time.monotonic() - t_start
            if rec.get("event") == "state" and rec.get("state") not in at:
                at[rec["state"]] = time.monotonic() - t_start
                if rec["state"] in ("RUN", "LANDING"):
                    writer[rec["state"]] = writer_cpu_s(daemon.pid)
    code = daemon.wait()
    t_exit = time.monotonic() - t_start
    dev.stdin.close()
    dev.wait(30)
    if code != 0:
        return {"exit": code, "stderr": "".join(lines[-5:])}
    log = read_log(only_log(logs))
    (timing,) = [e for e in log.events if e["kind"] == "timing"]
    out = {
        "exit": code,
        "start_to_run_s": round(at.get("RUN", float("nan")), 3),
        # the run's last cycle (its `timing` line) to the process's exit: the writer's
        # finish, the file's summary, the interpreter's exit
        "end_to_exit_s": round(t_exit - at["loop_end"], 3) if "loop_end" in at else None,
        "faults": [e["code"] for e in log.faults()],
        "lateness_us": timing["lateness_us"],
        "frame_to_command_us": timing.get("frame_to_command_us"),
        "missed_deadlines": log.stats[-1]["missed_deadlines"] if log.stats else None,
        "log_dropped": log.stats[-1].get("log_dropped") if log.stats else None,
        "cycles": len(log.cycles),
    }
    if {"RUN", "LANDING"} <= writer.keys() and {"RUN", "LANDING"} <= at.keys():
        share = (writer["LANDING"] - writer["RUN"]) / (at["LANDING"] - at["RUN"])
        out["writer_cpu_pct"] = round(100 * share, 2)
    if trace.exists() and seconds >= 10:
        rate_hz = 1e9 / load(toml).loop.period_ns
        out["true_hold_error_deg"] = round(log.true_hold_error_deg(trace, 5.0, 90.0, rate_hz), 3)
    return out


def writer_cpu_s(daemon_pid: int) -> float:
    """CPU seconds the daemon's log writer child has used so far (nan if not found)."""
    try:
        children = Path(f"/proc/{daemon_pid}/task/{daemon_pid}/children").read_text().split()
        for pid in children:
            if b"rigd.recording.writer" in Path(f"/proc/{pid}/cmdline").read_bytes():
                fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
                return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except OSError:
        pass
    return float("nan")


def the_page(work: Path) -> Path:
    from report_html import hour_log

    page = work / "hour.html"
    r = subprocess.run([*RIGD, "replay", str(hour_log(1.0)), "--html", str(page)], cwd=ROOT)
    assert r.returncode == 0
    return page


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--seconds", type=float, default=300.0)
    p.add_argument("--rates", type=int, nargs="+", default=[200, 500])
    p.add_argument("--conditions", nargs="+", default=["quiet", "busy", "browser", "busy-rt"])
    p.add_argument("--starts", type=int, default=10)
    p.add_argument("--out", default=str(ROOT / "bench" / "results" / "loaded_host.json"))
    args = p.parse_args()
    fifo = can_fifo()
    result: dict[str, Any] = {
        "seconds": args.seconds,
        "device": f"SCHED_FIFO {DEVICE_RT}" if fifo else "ordinary task (SCHED_FIFO refused)",
        "busy-rt": f"loop.rt_priority = {LOOP_RT}" if fifo else "refused: SCHED_FIFO not allowed",
        "runs": [],
        "starts": {},
    }
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        page = the_page(work) if {"browser"} & set(args.conditions) or args.starts else None
        for rate in args.rates:
            for name in args.conditions:
                run_dir = work / f"{name}-{rate}"
                run_dir.mkdir()
                toml = config(run_dir, rate, name == "busy-rt" and fifo)
                with condition(name, page) as info:
                    got = fly(toml, args.seconds, run_dir)
                got |= {"condition": name, "rate_hz": rate, **info}
                print(json.dumps(got), file=sys.stderr)
                result["runs"].append(got)
        for name in ("quiet", "busy", "browser")[: 3 if args.starts else 0]:
            times = []
            for k in range(args.starts):
                run_dir = work / f"start-{name}-{k}"
                run_dir.mkdir()
                with condition(name, page):
                    got = fly(config(run_dir, 200, False), 6.0, run_dir)
                times.append({x: got.get(x) for x in ("exit", "start_to_run_s", "end_to_exit_s")})
            result["starts"][name] = times
            print(name, json.dumps(times), file=sys.stderr)
    quiet = [t["start_to_run_s"] for t in result["starts"].get("quiet", [])]
    if quiet:
        result["starts"]["quiet_median_start_to_run_s"] = statistics.median(quiet)
    Path(args.out).write_text(json.dumps(result, indent=1) + "\n")
    print(f"wrote {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
