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


# A device with real timing: a soft-timed MicroPython loop (sampled late by |N(0, σ)|,
# p99 ≈ 2.6σ ≈ 2 ms), a collector's 5 ms pause every 2 s, USB-CDC full speed.
REALISTIC = {
    "sample_jitter_us": 800.0,
    "pause_every_s": 2.0,
    "pause_ms": 5.0,
    "transport": '"usb"',
    "host_latency_us": 150.0,
    "host_latency_spread": 0.5,
}


def run(
    rate_hz: int,
    mode: str,
    seconds: float,
    ppm: float,
    work: Path,
    timing: bool = False,
    tag: str = "",
) -> dict[str, Any]:
    toml = work / f"{mode}-{rate_hz}{tag}.toml"
    sim_timing = "".join(f"{k} = {v}\n" for k, v in REALISTIC.items()) if timing else ""
    toml.write_text(
        f'[serial]\nport = "sim"\n[loop]\nrate_hz = {rate_hz}.0\nmode = "{mode}"\n'
        f"[control]\nsetpoint_deg = 90.0\n[sim]\nframe_rate_hz = {rate_hz}.0\n"
        f"clock_ppm = {ppm}\n" + (f"[sim.timing]\n{sim_timing}" if timing else "")
    )
    logs = work / f"logs-{mode}-{rate_hz}{tag}"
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
        "missed_deadlines": log.stats[-1]["missed_deadlines"],
        "faults": [e.get("code") for e in log.events if e["kind"] == "fault"],
        "ages_us": age.tolist(),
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


def interleaved(args: argparse.Namespace, rate: int, work: Path) -> list[dict[str, Any]]:
    """The modes against the realistic device, in ``--interleave`` chunks each,
    alternating, so that the host's load falls on both alike: per mode, the frame
    age over every chunk's frames, and each chunk's frame → command quantiles."""
    chunks: dict[str, list[dict[str, Any]]] = {m: [] for m in args.modes}
    seconds = args.minutes * 60 / args.interleave
    for k in range(args.interleave):
        for mode in args.modes if k % 2 == 0 else args.modes[::-1]:
            res = run(rate, mode, seconds, args.ppm, work, timing=True, tag=f"-{k}")
            print(json.dumps({"chunk": k, "mode": mode, **_brief(res)}), flush=True)
            chunks[mode].append(res)
    out = []
    for mode, runs in chunks.items():
        age = np.concatenate([r.pop("ages_us") for r in runs])
        f2c = [r["frame_to_command_us"] for r in runs]
        out.append({
            "rate_hz": rate, "mode": mode, "device": REALISTIC, "ppm": args.ppm,
            "chunks": len(runs), "seconds": seconds * len(runs),
            "frames": int(age.size), "stalled_frames": sum(r["stalled_frames"] for r in runs),
            "frame_age_us": {q: round(float(np.percentile(age, v)), 1)
                             for q, v in (("p50", 50), ("p99", 99), ("p999", 99.9))},
            "frame_to_command_us_median_of_chunks": {
                q: float(np.median([c[q] for c in f2c])) for q in ("p50", "p99")
            },
            "frame_to_command_us_chunks": f2c,
            "missed_deadlines": sum(r["missed_deadlines"] for r in runs),
            "faults": [f for r in runs for f in r["faults"]],
            "lock": [r["lock"] for r in runs],
        })  # fmt: skip
    return out


def _brief(res: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in res.items() if not k.startswith("series") and k != "ages_us"}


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
    ap.add_argument(
        "--interleave",
        type=int,
        default=0,
        help="against the realistic device (REALISTIC), every mode --minutes in all, in "
        "this many alternating chunks; writes bench/results/locked_loop_usb.json",
    )
    args = ap.parse_args()
    if args.interleave:
        with tempfile.TemporaryDirectory() as tmp:
            res = [r for rate in args.rates for r in interleaved(args, rate, Path(tmp))]
        out = ROOT / "bench" / "results" / "locked_loop_usb.json"
        out.write_text(json.dumps(res, indent=1) + "\n")
        for r in res:
            keys = ("frame_age_us", "frame_to_command_us_median_of_chunks", "missed_deadlines")
            print(r["rate_hz"], r["mode"], *(r[k] for k in keys), r["faults"])
        return
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        for rate in args.rates:
            for mode in args.modes:
                minutes = args.minutes if mode == "locked" else args.other_minutes
                res = run(rate, mode, minutes * 60, args.ppm, Path(tmp))
                print(json.dumps(_brief(res)))
                res.pop("ages_us")
                results.append(res)
    plot(results, ROOT / "docs" / "locked_loop.png")
    kept = [{k: v for k, v in r.items() if not k.startswith("series")} for r in results]
    args.out.write_text(json.dumps(kept, indent=1) + "\n")
    med = {(r["rate_hz"], r["mode"]): r["frame_age_us"]["p50"] for r in results}
    print("frame age p50 (µs):", {f"{k[1]}@{k[0]}": v for k, v in med.items()})


if __name__ == "__main__":
    main()
