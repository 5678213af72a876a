"""Endurance: the daemon for 30 minutes at 500 Hz against the simulated rig, with a
setpoint profile, checked at the end. Plain command, not a test:

    python bench/soak.py                      # 30 min at 500 Hz
    python bench/soak.py --duration 120       # a short rehearsal

It runs ``rigd`` exactly as a user would (``serial.port = "sim"``, MCAP logging
on), samples the resident memory of the daemon and of its log writer every 5 s,
and then checks:

- zero FAULTs, exit status 0;
- the cycle count exact: duration × rate cycles run, and every one in the log;
- resident memory growth under 5 MiB after a 60 s warm-up (daemon and writer);
- the MCAP complete and valid: closed with its summary, every chunk's CRC good,
  read through by the mcap package's reader with the same message counts.

Writes bench/results/soak.json.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
SAMPLE_S = 5.0
WARM_UP_S = 60.0
PAGE = os.sysconf("SC_PAGE_SIZE")


def rss_mib(pid: int) -> float | None:
    try:
        fields = Path(f"/proc/{pid}/statm").read_text().split()
    except OSError:
        return None
    return int(fields[1]) * PAGE / 2**20


def children(pid: int) -> list[int]:
    try:
        return [int(p) for p in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]
    except OSError:
        return []


def writer_pid(pid: int) -> int | None:
    for child in children(pid):
        try:
            cmd = Path(f"/proc/{child}/cmdline").read_bytes()
        except OSError:
            continue
        if b"rigd.recording.writer" in cmd:
            return child
    return None


def profile(duration_s: float) -> str:
    """A setpoint every 15 s, cycling 60°, 120°, 90°, 30°: steps up and down all run."""
    angles = [60.0, 120.0, 90.0, 30.0]
    steps = [
        f"{{t_s = {t:.1f}, setpoint_deg = {angles[k % len(angles)]}}}"
        for k, t in enumerate(range(0, int(duration_s), 15))
    ]
    return "profile = [" + ", ".join(steps) + "]\n"


def write_config(work: Path, rate_hz: float, duration_s: float) -> Path:
    text = (ROOT / "config" / "sim.toml").read_text()
    text = text.replace("frame_rate_hz = 200.0", f"frame_rate_hz = {rate_hz}")
    text = text.replace("setpoint_deg = 90.0\n", profile(duration_s))
    cfg = work / "soak.toml"
    cfg.write_text(text + f"\n[loop]\nrate_hz = {rate_hz}\n")
    return cfg


def check_log(path: Path) -> dict[str, Any]:
    from mcap.reader import make_reader

    r = subprocess.run(
        [sys.executable, "-m", "rigd", "replay", "--json", str(path)],
        capture_output=True,
        text=True,
        timeout=600,
    )
    if r.returncode != 0:
        return {"replay_error": r.stderr.strip()[-500:]}
    rep = json.loads(r.stdout)
    counts: dict[str, int] = {}
    with path.open("rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        for _, channel, _ in reader.iter_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
    stats = summary.statistics if summary else None
    indexed = (
        {summary.channels[k].topic: v for k, v in stats.channel_message_counts.items()}
        if summary and stats
        else {}
    )
    return {
        "clean": rep["file"]["clean"],
        "bad_chunks": rep["file"]["bad_chunks"],
        "chunks": rep["file"]["chunks"],
        "faults": rep["faults"],
        "cycles": rep["loop"]["cycles"],
        "missed_deadlines": rep["loop"].get("missed_deadlines"),
        "log_dropped": rep["loop"].get("log_dropped"),
        "reader_counts": counts,
        "summary_counts": indexed,
        "bytes": path.stat().st_size,
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--duration", type=float, default=1800.0)
    p.add_argument("--rate", type=float, default=500.0)
    args = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        cfg = write_config(work, args.rate, args.duration)
        logs = work / "logs"
        cmd = [sys.executable, "-m", "rigd", "--config", str(cfg), "--duration", str(args.duration)]
        t0 = time.monotonic()
        proc = subprocess.Popen(
            [*cmd, "--log-dir", str(logs), "--log-format", "json"],
            stderr=subprocess.PIPE,
            text=True,
            cwd=ROOT,
        )
        # Read the daemon's log as it comes: a pipe nobody drains fills up.
        assert proc.stderr is not None
        raw_lines: list[str] = []
        reader = threading.Thread(target=lambda: raw_lines.extend(proc.stderr), daemon=True)
        reader.start()
        samples: list[dict[str, float | None]] = []
        writer = None
        while proc.poll() is None:
            time.sleep(SAMPLE_S)  # a plain command pacing its own sampling
            writer = writer or writer_pid(proc.pid)
            samples.append(
                {
                    "t_s": round(time.monotonic() - t0, 1),
                    "daemon_mib": rss_mib(proc.pid),
                    "writer_mib": rss_mib(writer) if writer else None,
                }
            )
        reader.join(60)
        lines = [json.loads(line) for line in raw_lines if line.strip()]
        wall_s = time.monotonic() - t0
        (log,) = sorted(logs.glob("*.mcap"))
        result = summarise(args, proc.returncode, wall_s, samples, lines, check_log(log))
    out = HERE / "results" / "soak.json"
    out.write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps(result["verdict"], indent=2))
    print(f"wrote {out}")


def growth(samples: list[dict[str, float | None]], key: str) -> dict[str, float | None]:
    after = [s[key] for s in samples if s["t_s"] >= WARM_UP_S and s[key] is not None]
    if not after:
        return {"at_warm_up_mib": None, "max_mib": None, "growth_mib": None}
    base = after[0]
    assert base is not None
    top = max(v for v in after if v is not None)
    return {
        "at_warm_up_mib": round(base, 2),
        "max_mib": round(top, 2),
        "growth_mib": round(top - base, 2),
    }


def summarise(
    args: argparse.Namespace,
    code: int,
    wall_s: float,
    samples: list[dict[str, float | None]],
    lines: list[dict[str, Any]],
    log: dict[str, Any],
) -> dict[str, Any]:
    expected = round(args.duration * args.rate)
    stopped = next((rec for rec in lines if rec.get("event") == "stopped"), {})
    daemon, writer = growth(samples, "daemon_mib"), growth(samples, "writer_mib")
    counts = log.get("reader_counts", {})
    verdict = {
        "exit_status_0": code == 0,
        "zero_faults": not log.get("faults") and not any(r.get("event") == "fault" for r in lines),
        "cycles_exact": stopped.get("cycles") == expected == log.get("cycles")
        and counts.get("/rigd/cycle") == expected,
        "rss_growth_under_5_mib": all(
            g["growth_mib"] is not None and g["growth_mib"] < 5.0 for g in (daemon, writer)
        ),
        "mcap_complete_and_valid": bool(log.get("clean"))
        and log.get("bad_chunks") == 0
        and log.get("log_dropped") == 0
        and counts == log.get("summary_counts"),
    }
    return {
        "what": f"rigd against the simulated rig, {args.duration:.0f} s at {args.rate:.0f} Hz",
        "machine": f"{platform.machine()}, {os.cpu_count()} CPUs, {platform.platform()}, "
        f"Python {platform.python_version()}",
        "command": f"python bench/soak.py --duration {args.duration:.0f} --rate {args.rate:.0f}",
        "verdict": verdict,
        "all_pass": all(verdict.values()),
        "wall_s": round(wall_s, 1),
        "expected_cycles": expected,
        "stopped": stopped,
        "rss": {"daemon": daemon, "writer": writer},
        "log": log,
        "rss_samples": samples,
    }


if __name__ == "__main__":
    main()
