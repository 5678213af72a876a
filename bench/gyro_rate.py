"""The gyro's rate against the fit's, on one stand in one run: the real daemon over
a pty against `rigd sim --send-rate --trace` (the seed's beam, ORIENT8, noise on),
judged on the device's trace of the true angle.

Every flight is the same device, sending its rate; only `control.rate_source`
differs ("fit" ignores the rate, "gyro" flies on it). The trajectory mode flies
its gains for each source: config/sim-trajectory.toml's for the fit (`rigd tune`'s
with the fit's estimator), and `rigd tune`'s with the gyro's estimator, tuned
here (the tune simulates the estimator the run will have). The pid mode flies
config/sim-tuned.toml's gains with both sources, and a push while holding 90°
(`--push-at 8 --push-for 0.1`, 90°/s). Each trajectory step is flown again
with the fastest pilot (floor 0.02, capture 6 Hz, the gains unchanged): what
settles the tune's step is its pilot's reference, not the rate.

    python bench/gyro_rate.py [--seeds 1 2 3] [--skip-tune]

Real time: about 3 min of tune, then about 40 s a flight. Writes
bench/results/gyro_rate.json.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(HERE))

from population_pty import fly_step  # noqa: E402
from ptykit import device, rigd, sim  # noqa: E402

from logcheck import only_log, read_log, read_trace  # noqa: E402
from rigd.recording.disturbances import DisturbanceTracker  # noqa: E402

PUSH = ["--push-at", "8", "--push-for", "0.1"]
# The fastest pilot of docs/trajectory.md's table (its reference alone settles
# 0→90° in 0.335 s on its model); the tune's, floor 0.035, settles in 0.385 s
# on its own, whatever the rate, for its braking room against a stronger beam.
FAST_PILOT = {"floor": "0.02", "capture_hz": "6.0"}
SECTION = r"(?ms)^\[control\.trajectory\][^\n]*\n.*?(?=^\[|\Z)"


def _config(base: str, source: str, seed: int, tmp: Path, extra: str = "") -> Path:
    """``base`` with the device sending its rate, ``source`` flown, noise seed ``seed``."""
    text = (ROOT / "config" / base).read_text()
    if re.search(r"(?m)^\[sim\]$", text):
        text = re.sub(r"(?m)^seed = \d+.*$", f"seed = {seed}", text)
        text = re.sub(r"(?m)^\[sim\]$", "[sim]\nsend_rate = true", text, count=1)
    else:
        text += f"\n[sim]\nsend_rate = true\nseed = {seed}\n"
    text = re.sub(r"(?m)^\[control\]$", f'[control]\nrate_source = "{source}"', text, count=1)
    text = re.sub(r'(?m)^dir = "logs"$', f'dir = "{tmp / "logs"}"', text)
    path = tmp / f"{Path(base).stem}-{source}-{seed}-{time.monotonic_ns()}.toml"
    path.write_text(text + extra)
    return path


def _fast_pilot(toml: Path) -> Path:
    """A copy of ``toml`` whose pilot is :data:`FAST_PILOT`, its gains unchanged."""
    text = toml.read_text()
    for key, value in FAST_PILOT.items():
        text = re.sub(rf"(?m)^{key} = .*$", f"{key} = {value}", text)
    fast = toml.with_name(toml.stem + "-fast.toml")
    fast.write_text(text)
    return fast


def _tuned_gains(toml: Path) -> str:
    """`rigd tune --write` on a copy: its [control.trajectory] gains, as TOML lines."""
    cmd = [sys.executable, "-m", "rigd", "tune", "--config", str(toml), "--write"]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=1800, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    print(r.stdout, flush=True)
    section = re.search(r"(?ms)^\[control\.trajectory\][^\n]*\n(.*?)(?=^\[|\Z)", toml.read_text())
    assert section is not None
    return section.group(1)


def _fly(toml: Path, kind: str, sim_flags: list[str], daemon_args: list[str]) -> dict[str, Any]:
    """One daemon run over a pty; its log and the true angle's trace."""
    work = toml.with_suffix("")
    work.mkdir()
    trace = work / "trace.txt"
    with device(sim("--config", str(toml), "--trace", str(trace), *sim_flags)) as dev:
        args = [*kind.split(), "--config", str(toml), "--port", dev.port, "--log-dir", str(work)]
        r = rigd(*args, *daemon_args, timeout=600, preexec=lambda: None)
    log = read_log(only_log(work))
    return {"exit": r.returncode, "log": log, "true": read_trace(trace)}


def _push(run: dict[str, Any]) -> dict[str, Any]:
    """The push on the true angle, as `rigd replay` measures a disturbance while
    holding 90° (rigd.recording.disturbances), from 7 s of the device's time on."""
    tracker = DisturbanceTracker()
    for t_us, deg in run["true"]:
        if t_us / 1e6 > 7.0:
            tracker.add(t_us / 1e6, math.radians(deg), math.pi / 2, True, math.pi / 2)
        if tracker.found:
            break
    (d,) = tracker.found
    assert d["recovery_s"] is not None, "never back in the band"
    return {
        "peak_deg": round(d["peak_deviation_deg"], 3),
        "recovery_s": round(d["recovery_s"], 4),
        "faults": [e["code"] for e in run["log"].faults()],
    }


def _summary(runs: list[dict[str, Any]]) -> dict[str, Any]:
    keys = [k for k, v in runs[0].items() if isinstance(v, float)]
    return {
        k: {
            "median": statistics.median(r[k] for r in runs),
            "min": min(r[k] for r in runs),
            "max": max(r[k] for r in runs),
        }
        for k in keys
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    ap.add_argument("--gains", help="the gyro's [control.trajectory] lines (skips its tune)")
    ap.add_argument("--out", type=Path, default=HERE / "results" / "gyro_rate.json")
    args = ap.parse_args()
    result: dict[str, Any] = {"what": __doc__.split("\n\n")[0], "seeds": args.seeds}
    with tempfile.TemporaryDirectory() as tmp_dir:
        tmp = Path(tmp_dir)
        (tmp / "logs").mkdir()
        if args.gains:
            gyro_gains = args.gains.replace("\\n", "\n")
        else:
            t0 = time.monotonic()
            gyro_gains = _tuned_gains(_config("sim-trajectory.toml", "gyro", 1, tmp))
            result["tune_s"] = round(time.monotonic() - t0, 1)
        result["gyro_trajectory_gains"] = gyro_gains
        extra = {"fit": "", "gyro": "\n[control.trajectory]\n" + gyro_gains}
        for source in ("fit", "gyro"):
            steps, fast, pushes = [], [], []
            for seed in args.seeds:
                toml = _config("sim-trajectory.toml", source, seed, tmp)
                if extra[source]:  # the tuned section replaces the shipped one
                    toml.write_text(re.sub(SECTION, "", toml.read_text()) + extra[source])
                step = fly_step(toml)  # population_pty's: the step on the true angle
                steps.append({"seed": seed, **step["flown"], "faults": step["faults"]})
                step = fly_step(_fast_pilot(toml))
                fast.append({"seed": seed, **step["flown"], "faults": step["faults"]})
                toml = _config("sim-tuned.toml", source, seed, tmp)
                run = _fly(toml, "", PUSH, ["--duration", "14"])
                pushes.append({"seed": seed, **_push(run)})
                print(source, seed, steps[-1], pushes[-1], flush=True)
            result[source] = {
                "trajectory 0->90 from rest": {"runs": steps, "summary": _summary(steps)},
                "trajectory 0->90, the fastest pilot": {"runs": fast, "summary": _summary(fast)},
                "pid push at 90": {"runs": pushes, "summary": _summary(pushes)},
            }
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    print(
        json.dumps(
            {s: {k: v["summary"] for k, v in result[s].items()} for s in ("fit", "gyro")}, indent=1
        )
    )


if __name__ == "__main__":
    main()
