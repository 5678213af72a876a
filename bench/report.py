"""Print the markdown tables of docs/performance.md from bench/results/*.json.

Plain command: `python bench/report.py`. Nothing is measured here; it only
formats what the benchmarks wrote, so the docs cannot drift from the files.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

RESULTS = Path(__file__).resolve().parent / "results"
MODES = (
    ("rigd", "rigd, fixed (timerfd)"),
    ("frame", "rigd, frame-synchronised¹"),
    ("call_at", "call_at"),
    ("sleep", "asyncio.sleep"),
)


def _fmt(x: Any, digits: int = 0) -> str:
    return "—" if x is None else f"{x:.{digits}f}"


def _writer(m: dict[str, Any]) -> str:
    w = m.get("writer_cpu_pct_of_one_core")
    return "" if w is None else f" ({w:.1f})"


def spread(rate: str) -> list[str]:
    """Each run's p99 lateness, missed deadlines and frame → command p99 (outside stalls)."""
    d = json.loads((RESULTS / f"loop_timing_{rate}.json").read_text())
    out = []
    for key, label in MODES:
        runs = d.get(key, {}).get("runs", [])
        if len(runs) < 2:
            continue
        f = [r["outside_stalls"] for r in runs]
        p99 = ", ".join(_fmt(x["lateness_us"]["p99"]) for x in f)
        missed = ", ".join(str(x["missed_deadlines"]) for x in f)
        f2c = ", ".join(_fmt(x["frame_to_command_us"]["p99"]) for x in f)
        out.append(f"- {label}: p99 {p99} µs; missed {missed}; frame→command p99 {f2c} µs")
    return out


def loop_table(rate: str) -> list[str]:
    d = json.loads((RESULTS / f"loop_timing_{rate}.json").read_text())
    lines = [
        f"**{float(d['rate_hz']):.0f} Hz**, {d['duration_s']:.0f} s per run (`{d['command']}`):",
        "",
        "| loop | lateness p50 / p90 / p99 / max (µs) | missed | frame→command p50 / p99 (µs) "
        "| rate (Hz) | CPU % (writer) | RSS (MiB) | MCAP B/cycle | stalls |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for key, label in MODES:
        if key not in d:
            continue
        m = d[key]["median_of_runs"]
        for view, tag in (("outside_stalls", ""), ("raw", " (raw)")):
            f = m[view]
            lat, f2c = f["lateness_us"], f["frame_to_command_us"]
            stalls = m["stalls"]
            lines.append(
                f"| {label}{tag} | {_fmt(lat['p50'])} / {_fmt(lat['p90'])} / {_fmt(lat['p99'])}"
                f" / {_fmt(lat['max'])} | {f['missed_deadlines']} of {f['cycles']} | "
                f"{_fmt(f2c['p50'])} / {_fmt(f2c['p99'])} | {_fmt(m['achieved_rate_hz'], 1)} | "
                f"{_fmt(m['cpu_pct_of_one_core'], 1)}{_writer(m)} | {_fmt(m['peak_rss_mib'], 1)} | "
                f"{_fmt(m['mcap_bytes_per_cycle'], 1)} | "
                + (
                    f"{stalls['count']}, {stalls['total_ms']:.0f} ms, "
                    f"{stalls['cycles_inside']} cycles |"
                    if not tag
                    else "|"
                )
            )
    return lines


def main() -> None:
    print(f"Machine: {json.loads((RESULTS / 'loop_timing_500.json').read_text())['machine']}")
    print()
    for rate in ("200", "500", "1000"):
        if (RESULTS / f"loop_timing_{rate}.json").exists():
            print("\n".join(loop_table(rate)))
            print()
            runs = spread(rate)
            if runs:
                print("Run by run, outside stalls:")
                print()
                print("\n".join(runs))
                print()
    cost = json.loads((RESULTS / "cycle_cost.json").read_text())["median_of_runs"]
    print(
        f"Cycle work (`python bench/cycle_cost.py`, median of 5 runs of 4000 cycles): "
        f"p50 {cost['p50_us']:.1f} µs, p99 {cost['p99_us']:.1f} µs, max {cost['max_us']:.0f} µs."
    )
    pid = RESULTS / "pid_step.json"
    if pid.exists():
        p = json.loads(pid.read_text())
        print(
            f"PID step (`python bench/pid_step.py`): rigd.core.pid {p['rigd_us']:.2f} µs, "
            f"simple-pid {p['simple_pid_us']:.2f} µs (median of {p['repeats']} runs)."
        )


if __name__ == "__main__":
    main()
