"""How fast `rigd replay` summarizes a one-hour 500 Hz log (1.8 M cycles).

Plain command, not a test: `python bench/replay_speed.py [--hours 1.0]`.
Generates the log once with the simulated rig on the simulated clock (cached
under bench/.cache/), then times the summary (median of 3 runs) and records its
peak memory, with the same figures for a log a tenth as long, so that memory
growth with the log length shows. Writes bench/results/replay_speed.json.
"""

from __future__ import annotations

import argparse
import json
import platform
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
CACHE = HERE / ".cache"
PROFILE = [
    {"t_s": float(t), "setpoint_deg": deg}
    for t, deg in zip(range(0, 100_000, 30), [90, 60, 120, 45, 150, 90] * 10_000, strict=False)
]


def generate(path: Path, duration_s: float) -> None:
    from rigd.config import RigConfig
    from rigd.recording.mcapfile import McapSink, run_metadata
    from rigd.sim.virtual import run_virtual

    profile = [p for p in PROFILE if p["t_s"] < duration_s]
    cfg = RigConfig.model_validate({"loop": {"rate_hz": 500.0}, "control": {"profile": profile}})
    wall0 = 1_765_500_000 * 10**9
    sink = McapSink(
        path, run_metadata(cfg, "virtual", wall0, duration_s), wall0, block_when_full=True
    )
    run_virtual(cfg, duration_s, None, sink)


def timed_summary(path: Path) -> dict[str, float]:
    """Run the summary in a fresh process; wall time and its peak RSS."""
    code = (
        "import sys, time, resource; from pathlib import Path;"
        "from rigd.cli.replay import summarize; t = time.perf_counter();"
        "s = summarize(Path(sys.argv[1])); dt = time.perf_counter() - t;"
        "print(dt, s.cycles, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)"
    )
    out = subprocess.run(
        [sys.executable, "-c", code, str(path)], capture_output=True, text=True, check=True
    ).stdout.split()
    return {"seconds": float(out[0]), "cycles": int(out[1]), "peak_rss_mb": int(out[2]) / 1024}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--hours", type=float, default=1.0)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    CACHE.mkdir(exist_ok=True)
    results = {}
    for label, seconds in (("tenth", args.hours * 360.0), ("full", args.hours * 3600.0)):
        path = CACHE / f"replay_{seconds:.0f}s_500hz.mcap"
        if not path.exists():
            t = time.perf_counter()
            generate(path, seconds)
            print(f"generated {path.name} in {time.perf_counter() - t:.0f} s", flush=True)
        runs = [timed_summary(path) for _ in range(args.repeats)]
        expected = round(seconds * 500)
        if runs[0]["cycles"] != expected:
            raise SystemExit(f"{path.name}: {runs[0]['cycles']} cycles, expected {expected}")
        results[label] = {
            "log_s": seconds,
            "file_mb": path.stat().st_size / 2**20,
            "cycles": runs[0]["cycles"],
            "summary_s_median": statistics.median(r["seconds"] for r in runs),
            "summary_s_runs": [r["seconds"] for r in runs],
            "peak_rss_mb_median": statistics.median(r["peak_rss_mb"] for r in runs),
        }
        print(label, json.dumps(results[label]), flush=True)
    out = {
        "what": "rigd replay summary (scan + JSON + all statistics), fresh process per run",
        "machine": f"{platform.machine()}, {platform.python_version()}, "
        f"{resource.getpagesize()} B pages",
        "target": "1 h of 500 Hz (1.8 M cycles) in < 20 s; memory not growing with length",
        **results,
    }
    (HERE / "results").mkdir(exist_ok=True)
    (HERE / "results" / "replay_speed.json").write_text(json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main()
