"""The page of a long run, and its frames a part at a time: time and peak memory.
Plain command, not a test:

    python bench/long_run_page.py                  # ~40 min the first time (the logs)
    python bench/long_run_page.py --hours 0.2 --long-hours 0.5 --repeats 1   # a rehearsal

The logs: a 10-minute run of the daemon's runner against the simulated rig on
the simulated clock at 500 Hz (steps every 30 s), kept in bench/.cache, stitched
into longer runs by repeating its RUN window with shifted times (each repeat
starts at the setpoint the last one ended on), through ``McapFile`` as the
daemon logs: an hour in one file, and ``--long-hours`` split every 10 minutes.

Each measurement is a fresh process, its peak resident memory from the kernel
(``wait4``'s ru_maxrss):

- ``rigd replay HOUR --html``, this checkout (one pass) against ``--baseline``
  (a git worktree of the commit before it: a summary pass, then the cycles read
  into Arrow), alternated, the median of ``--repeats`` each;
- the same on the long split run, this checkout (and the baseline's memory once,
  unless ``--no-baseline-long``);
- ``dataframes()`` over the long run, all columns, part after part, against
  ``dataframe()`` of the hour.

Writes bench/results/long_run_page.json.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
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

from report_html import virtual_log  # noqa: E402

from rigd.config import RigConfig  # noqa: E402
from rigd.recording.mcapfile import McapFile, run_metadata  # noqa: E402
from rigd.recording.parts import Split  # noqa: E402
from rigd.replay.mcapscan import McapScan  # noqa: E402

RATE_HZ = 500
WALL0 = 1_765_500_000 * 10**9
TEMPLATE_S = 600.0
STEP_S = 30.0
ANGLES = (90.0, 60.0, 120.0, 90.0)  # a whole number of these per RUN window: it repeats


def _config() -> RigConfig:
    profile = [
        {"t_s": k * STEP_S, "setpoint_deg": ANGLES[k % 4]} for k in range(int(TEMPLATE_S // STEP_S))
    ]
    return RigConfig.model_validate({"loop": {"rate_hz": RATE_HZ}, "control": {"profile": profile}})


def template() -> Path:
    """Ten minutes of the runner against the simulated rig (cached), the lift
    before the first step and the landing after it besides."""
    return virtual_log(_config(), TEMPLATE_S + 30.0, HERE / ".cache" / "long_run_template.mcap")


def _window(tpl: Path) -> tuple[float, float]:
    """The template's RUN window that repeats: from its first step to 60° to its last
    (whole cycles of ANGLES: the step into the window is the step out of it)."""
    scan = McapScan(tpl, ("/rigd/event",))
    events = [orjson.loads(d) for _, _, d in scan]
    to_60 = [
        e["t"] for e in events if e["kind"] == "setpoint" and round(e["target"], 6) == 1.047198
    ]
    return to_60[0], to_60[-1]


def stitched(tpl: Path, hours: float, split_s: float, out: Path) -> Path:
    """``hours`` of run from the template: its start, its RUN window repeated with
    shifted times, its end."""
    first = out / "rigd-long.mcap"
    if first.exists():
        return first
    out.mkdir(parents=True, exist_ok=True)
    a_s, b_s = _window(tpl)
    span_s = b_s - a_s
    repeats = max(1, round((hours * 3600 - (TEMPLATE_S - span_s)) / span_s))
    cfg = _config()
    log = McapFile(
        first,
        run_metadata(cfg, "bench", WALL0, hours * 3600),
        WALL0,
        raw=False,
        split=Split(s=split_s),
    )
    per_window = round(span_s * RATE_HZ)  # cycles
    # (from, to, shift): the start once, the window `repeats` times, the end
    pieces = [(0.0, a_s, 0)] + [(a_s, b_s, j) for j in range(repeats)]
    pieces.append((b_s, float("inf"), repeats - 1))
    t0 = time.perf_counter()
    for lo_s, hi_s, j in pieces:
        for topic, _, data in McapScan(tpl, ("/rigd/cycle", "/rigd/event", "/rigd/stats")):
            rec = orjson.loads(data)
            if not lo_s <= rec["t"] < hi_s:
                continue
            rec["t"] += j * span_s
            if "cycle" in rec:
                rec["cycle"] += j * per_window
            log.write((topic, round(rec["t"] * 1e9), rec))
            if topic == "/rigd/stats":
                log.flush()  # the writer closes a chunk once a second
    log.finish()
    parts = sorted(out.glob("*.mcap"))
    size = sum(p.stat().st_size for p in parts) / 2**20
    print(
        f"{hours} h: {len(parts)} files, {size:.0f} MiB in {time.perf_counter() - t0:.0f} s",
        file=sys.stderr,
    )
    return first


def measured(cmd: list[str], cwd: Path) -> dict[str, float]:
    """One fresh process: its wall time and its peak resident memory."""
    env = {**os.environ, "PYTHONPATH": str(cwd)}
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, cwd=cwd, env=env, stdout=subprocess.DEVNULL)
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    if os.waitstatus_to_exitcode(status) != 0:
        raise SystemExit(f"{cmd} failed in {cwd}")
    return {"s": round(wall, 2), "peak_rss_mib": round(usage.ru_maxrss / 1024, 1)}


def page(log: Path, cwd: Path, out: Path) -> dict[str, float]:
    return measured([sys.executable, "-m", "rigd", "replay", str(log), "--html", str(out)], cwd)


FRAMES = """
import sys
from rigd.replay import dataframe, dataframes
rows = 0
if sys.argv[2] == "parts":
    for df in dataframes(sys.argv[1]):
        rows += len(df)
else:
    rows = len(dataframe(sys.argv[1]))
print(rows)
"""


def median_of(runs: list[dict[str, float]]) -> dict[str, Any]:
    return {
        "s_median": round(statistics.median(r["s"] for r in runs), 2),
        "peak_rss_mib_median": round(statistics.median(r["peak_rss_mib"] for r in runs), 1),
        "runs": runs,
    }


def baseline_tree(rev: str, where: Path) -> Path:
    tree = where / "baseline"
    subprocess.run(
        ["git", "-C", str(ROOT), "worktree", "add", "--detach", str(tree), rev],
        check=True,
        capture_output=True,
    )
    return tree


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--hours", type=float, default=1.0)
    p.add_argument("--long-hours", type=float, default=6.0)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--baseline", default="e7aa1fc", help="the commit to compare with")
    p.add_argument("--no-baseline-long", action="store_true")
    args = p.parse_args()
    tpl = template()
    cache = HERE / ".cache"
    hour = stitched(tpl, args.hours, 0.0, cache / f"long_{args.hours:g}h")
    long = stitched(tpl, args.long_hours, 600.0, cache / f"long_{args.long_hours:g}h_split")
    out: dict[str, Any] = {
        "what": "the page of a long run (rigd replay --html) and dataframes(): time and peak"
        " memory, this checkout against the baseline, each a fresh process",
        "machine": f"{platform.machine()}, {os.cpu_count()} CPUs, {platform.platform()}, "
        f"Python {platform.python_version()}",
        "command": "python bench/long_run_page.py " + " ".join(sys.argv[1:]),
        "baseline": args.baseline,
        "hour_log": {"hours": args.hours, "mib": round(hour.stat().st_size / 2**20, 1)},
        "long_log": {
            "hours": args.long_hours,
            "files": len(list(long.parent.glob("*.mcap"))),
            "mib": round(sum(f.stat().st_size for f in long.parent.glob("*.mcap")) / 2**20, 1),
        },
    }
    with tempfile.TemporaryDirectory() as tmp:
        base = baseline_tree(args.baseline, Path(tmp))
        try:
            html = Path(tmp) / "page.html"
            now_runs, base_runs = [], []
            for _ in range(args.repeats):  # alternated: the host's load falls on both
                now_runs.append(page(hour, ROOT, html))
                base_runs.append(page(hour, base, html))
            out["hour_page"] = {"now": median_of(now_runs), "baseline": median_of(base_runs)}
            out["hour_page"]["time_ratio_now_to_baseline"] = round(
                out["hour_page"]["now"]["s_median"] / out["hour_page"]["baseline"]["s_median"], 3
            )
            out["long_page"] = {"now": median_of([page(long, ROOT, html) for _ in range(2)])}
            if not args.no_baseline_long:
                out["long_page"]["baseline"] = median_of([page(long, base, html)])
            frames = [sys.executable, "-c", FRAMES]
            out["frames"] = {
                "dataframes_long_by_part": measured([*frames, str(long), "parts"], ROOT),
                "dataframe_hour_whole": measured([*frames, str(hour), "whole"], ROOT),
            }
        finally:
            subprocess.run(
                ["git", "-C", str(ROOT), "worktree", "remove", "--force", str(base)],
                capture_output=True,
            )
    (HERE / "results" / "long_run_page.json").write_text(json.dumps(out, indent=2) + "\n")
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
