"""The log writer's memory over an hour at 500 Hz, split into parts and not.
Plain command, not a test:

    python bench/log_split_rss.py                    # 1 h of log each way, ~3 min
    python bench/log_split_rss.py --hours 0.2

The writer keeps a file's index (a chunk index and message indexes per chunk) in
memory until the file closes, so one file per run grows for as long as the run
flies. This bench feeds ``McapFile`` (the code the writer process runs) an hour
of 500 Hz cycle records as fast as it takes them, with the 1 Hz stats, and
samples this process's resident memory every minute of the log's time: once as
one file (``split_s = 0``), once split every 10 minutes (``split_s = 600``).
The records are a real run's (tests/golden/profile.mcap, its RUN cycles), their
times rewritten, so the chunks compress as a real log's do. The feeder holds
only those templates: the growth is the writer's.

Writes bench/results/log_split_rss.json.
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import orjson

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(ROOT))

from rigd.config import RigConfig  # noqa: E402
from rigd.recording.mcapfile import McapFile, run_metadata  # noqa: E402
from rigd.recording.parts import Split  # noqa: E402
from rigd.replay.mcapscan import McapScan  # noqa: E402

RATE_HZ = 500
PAGE = os.sysconf("SC_PAGE_SIZE")
WALL0 = 1_765_500_000 * 10**9


def rss_mib() -> float:
    return int(Path("/proc/self/statm").read_text().split()[1]) * PAGE / 2**20


def templates() -> list[dict[str, Any]]:
    scan = McapScan(ROOT / "tests" / "golden" / "profile.mcap", ["/rigd/cycle"])
    held = [orjson.loads(d) for _, _, d in scan]
    return [c for c in held if c["state"] == "RUN"][:5000]


def one_run(log_dir: Path, hours: float, split_s: float) -> dict[str, Any]:
    cfg = RigConfig.model_validate({"loop": {"rate_hz": RATE_HZ}})
    path = log_dir / "rigd-rss.mcap"
    log = McapFile(
        path,
        run_metadata(cfg, "bench", WALL0, hours * 3600),
        WALL0,
        raw=False,
        split=Split(s=split_s),
    )
    recs, period_ns = templates(), 10**9 // RATE_HZ
    cycles, samples = int(hours * 3600 * RATE_HZ), []
    gc.collect()
    t0 = time.perf_counter()
    for k in range(cycles):
        t_ns = k * period_ns
        rec = dict(recs[k % len(recs)], t=t_ns / 1e9, frame_seq=k & 0xFF)
        log.write(("/rigd/cycle", t_ns, rec))
        if k % RATE_HZ == 0:
            log.write(("/rigd/stats", t_ns, {"t": t_ns / 1e9, "cycles": k}))
            log.flush()  # the writer closes a chunk once a second (log.flush_s)
        if k % (60 * RATE_HZ) == 0:
            samples.append({"t_min": round(k / RATE_HZ / 60, 1), "rss_mib": round(rss_mib(), 2)})
    log.finish()
    samples.append({"t_min": round(hours * 60, 1), "rss_mib": round(rss_mib(), 2)})
    files = sorted(log_dir.glob("*.mcap"))
    size = sum(f.stat().st_size for f in files)
    for f in files:
        f.unlink()
    return {
        "split_s": split_s,
        "cycles": cycles,
        "files": len(files),
        "mib_on_disk": round(size / 2**20, 1),
        "feed_s": round(time.perf_counter() - t0, 1),
        "samples": samples,
    }


def growth(samples: list[dict[str, float]], after_min: float) -> dict[str, float]:
    """RSS after ``after_min`` (the warm-up), at the end, and the slope over the
    second half of the run, MiB an hour."""
    warm = [s for s in samples if s["t_min"] >= after_min]
    half = [s for s in warm if s["t_min"] >= samples[-1]["t_min"] / 2]
    slope = (half[-1]["rss_mib"] - half[0]["rss_mib"]) / max(
        1e-9, (half[-1]["t_min"] - half[0]["t_min"]) / 60
    )
    return {
        "at_warm_up_mib": warm[0]["rss_mib"],
        "end_mib": warm[-1]["rss_mib"],
        "max_mib": max(s["rss_mib"] for s in warm),
        "growth_mib": round(warm[-1]["rss_mib"] - warm[0]["rss_mib"], 2),
        "second_half_slope_mib_per_h": round(slope, 2),
    }


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--hours", type=float, default=1.0)
    p.add_argument("--split-s", type=float, default=600.0)
    p.add_argument("--one", type=float, metavar="SPLIT_S", help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.one is not None:  # one run in a fresh process: no other run's heap in its RSS
        with tempfile.TemporaryDirectory() as tmp:
            print(json.dumps(one_run(Path(tmp), args.hours, args.one)))
        return 0
    out: dict[str, Any] = {
        "what": f"McapFile fed {args.hours} h of {RATE_HZ} Hz cycle records, one file "
        f"against parts of {args.split_s:.0f} s, each in a fresh process",
        "machine": f"{platform.machine()}, {os.cpu_count()} CPUs, {platform.platform()}, "
        f"Python {platform.python_version()}",
        "command": "python bench/log_split_rss.py " + " ".join(sys.argv[1:]),
    }
    for name, split_s in (("one_file", 0.0), ("split", args.split_s)):
        child = subprocess.run(
            [sys.executable, __file__, "--hours", str(args.hours), "--one", str(split_s)],
            capture_output=True,
            text=True,
            check=True,
        )
        run = json.loads(child.stdout)
        run["rss"] = growth(run["samples"], after_min=min(5.0, args.hours * 60 / 4))
        out[name] = run
        print(name, run["files"], "files", run["rss"], file=sys.stderr)
    (HERE / "results" / "log_split_rss.json").write_text(json.dumps(out, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
