"""The loop modes against a device whose clock runs fast: frame → command over time.

Plain command, not a test:

    python bench/locked_loop.py --minutes 10 --rates 200 500 --modes locked fixed frame

For each rate and mode, ``rigd --duration`` flies the built-in simulated rig over
a pty, its MCU clock ``--ppm`` (200) fast, its frames at the loop's rate. From
the run's log: for every new frame, its age when its cycle began (the frame's
arrival to the cycle; the command goes out one cycle's work later), and its
median in each 10 s window (a saw-tooth shows as medians that walk through the
period); from the daemon's own ``timing`` event: frame → command and lateness
overall. Cycles that began more than half a period late are the host stalling,
not the loop: their frames are left out of the quantiles and counted.

Writes bench/results/locked_loop.json and docs/locked_loop.png.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from itertools import pairwise
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))
from logcheck import only_log, read_log  # noqa: E402

WINDOW_S = 10.0


def run(rate_hz: int, mode: str, seconds: float, ppm: float, work: Path) -> dict[str, Any]:
    toml = work / f"{mode}-{rate_hz}.toml"
    toml.write_text(
        f'[serial]\nport = "sim"\n[loop]\nrate_hz = {rate_hz}.0\nmode = "{mode}"\n'
        f"[control]\nsetpoint_deg = 90.0\n[sim]\nframe_rate_hz = {rate_hz}.0\n"
        f"clock_ppm = {ppm}\n"
    )
    logs = work / f"logs-{mode}-{rate_hz}"
    r = subprocess.run(
        [sys.executable, "-m", "rigd", "--config", str(toml), "--duration", str(seconds),
         "--log-dir", str(logs), "--log-format", "json"],
        capture_output=True, text=True, cwd=ROOT,
    )  # fmt: skip
    if r.returncode != 0:
        raise SystemExit(f"{mode} {rate_hz} Hz: exit {r.returncode}: {r.stderr[-1500:]}")
    log = read_log(only_log(logs))
    return _measure(log, rate_hz, mode)


def _measure(log: Any, rate_hz: int, mode: str) -> dict[str, Any]:
    period_s = 1.0 / rate_hz
    ages, stalled = [], 0
    for a, b in pairwise(log.cycles):
        if a["frame_seq"] == b["frame_seq"]:
            continue
        if b["late"] > period_s / 2:
            stalled += 1
            continue
        ages.append((b["t"], b["frame_age"] * 1e6))
    t = np.array([x for x, _ in ages])
    age = np.array([y for _, y in ages])
    t0 = t[0]
    windows = []
    for k in range(int((t[-1] - t0) // WINDOW_S)):
        sel = (t >= t0 + k * WINDOW_S) & (t < t0 + (k + 1) * WINDOW_S)
        if sel.any():
            windows.append(round(float(np.median(age[sel])), 1))
    p50 = float(np.median(age))
    (timing,) = [e for e in log.events if e["kind"] == "timing"]
    lock = log.stats[-1].get("lock", {})
    return {
        "rate_hz": rate_hz,
        "mode": mode,
        "frames": len(ages),
        "stalled_frames": stalled,
        "frame_age_us": {
            "p50": round(p50, 1),
            "p99": round(float(np.percentile(age, 99)), 1),
            "max": round(float(age.max()), 1),
        },
        "window_p50_us": windows,
        "window_p50_spread_us": round(max(abs(w - p50) for w in windows), 1) if windows else None,
        "frame_to_command_us": timing["frame_to_command_us"],
        "lateness_us": timing["lateness_us"],
        "work_us": timing["work_us"],
        "write_us": timing.get("write_us"),  # the port write, part of the work
        "lock": lock,
        "series": (t - t0).round(3).tolist()[::10],
        "series_age_us": age.round(1).tolist()[::10],
    }


def plot(results: list[dict[str, Any]], out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rates = sorted({r["rate_hz"] for r in results})
    fig, axes = plt.subplots(len(rates), 1, figsize=(10, 3.2 * len(rates)), squeeze=False)
    for ax, rate in zip(axes[:, 0], rates, strict=True):
        for r in (r for r in results if r["rate_hz"] == rate):
            ax.plot(r["series"], r["series_age_us"], ",", alpha=0.5, label=r["mode"])
        ax.set_title(f"{rate} Hz, device clock +200 ppm: each frame's age when its cycle began")
        ax.set_xlabel("s")
        ax.set_ylabel("µs")
        ax.set_ylim(0, 1.1e6 / rate)
        ax.legend(markerscale=20, loc="upper right")
    fig.tight_layout()
    fig.savefig(out, dpi=110)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=10.0, help="per locked run")
    ap.add_argument("--other-minutes", type=float, default=2.0, help="per fixed/frame run")
    ap.add_argument("--rates", type=int, nargs="+", default=[200, 500])
    ap.add_argument("--modes", nargs="+", default=["locked", "fixed", "frame"])
    ap.add_argument("--ppm", type=float, default=200.0)
    ap.add_argument("--out", type=Path, default=ROOT / "bench" / "results" / "locked_loop.json")
    args = ap.parse_args()
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        for rate in args.rates:
            for mode in args.modes:
                minutes = args.minutes if mode == "locked" else args.other_minutes
                res = run(rate, mode, minutes * 60, args.ppm, Path(tmp))
                print(json.dumps({k: v for k, v in res.items() if not k.startswith("series")}))
                results.append(res)
    plot(results, ROOT / "docs" / "locked_loop.png")
    kept = [{k: v for k, v in r.items() if not k.startswith("series")} for r in results]
    args.out.write_text(json.dumps(kept, indent=1) + "\n")
    med = {(r["rate_hz"], r["mode"]): r["frame_age_us"]["p50"] for r in results}
    print("frame age p50 (µs):", {f"{k[1]}@{k[0]}": v for k, v in med.items()})


if __name__ == "__main__":
    main()
