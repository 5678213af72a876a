"""The whole chain on drawn stands through the real daemon over a pty, with the
stands' own device timing, judged on the simulator's true angle.

Plain command, not a test: `python bench/population_pty.py --stands 0 1 2`
(about 4 minutes a stand in real time, 2 cores). bench/population_chain.py runs
the chain on the simulated clock; this runs each flight as a builder does: a
`rigd sim --config rig.toml --trace` device (the stand's beam, IMU and timing:
a soft-timed loop where the stand has one, USB-CDC always) on a pty, and
`rigd experiment KIND --config rig.toml --port …` against it, each experiment
identified (the same calls as `rigd identify --write`) before the next flies;
then `rigd tune` (the pid mode, its own budget) and `rigd experiment
step-from-rest` with the tuned gains, the step measured on the device's trace
of the true angle from the step's frame on. Judged as the simulated-clock
bench judges (population_chain.judge). Writes
bench/results/population_pty.json.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(ROOT / "tests"))

from population_chain import add_budget, chain_on, judged, write_doc  # noqa: E402
from ptykit import device, rigd, sim  # noqa: E402

from logcheck import only_log, read_log, read_trace  # noqa: E402
from rigd.recording.steps import StepTracker  # noqa: E402
from rigd.sim import population  # noqa: E402


def _daemon(toml: Path, port: str, log_dir: Path, kind: str, extra: list[str]) -> dict[str, Any]:
    """`rigd experiment KIND` against the device on ``port``, logged in ``log_dir``
    (not pinned to one CPU, as the tests pin it: a builder's daemon is not)."""
    args = ["experiment", kind, "--config", str(toml), "--port", port, "--log-dir", str(log_dir)]
    r = rigd(*args, *extra, timeout=600, preexec=lambda: None)
    log = read_log(only_log(log_dir))
    return {"exit": r.returncode, "faults": [e["code"] for e in log.faults()], "log": log}


def experiment(toml: Path, kind: str, log: Path, extra: list[str] | None = None) -> dict[str, Any]:
    """One experiment over a pty; its log copied to ``log`` for identify."""
    log_dir = log.with_suffix("")
    log_dir.mkdir()
    trace = log.with_suffix(".trace")
    with device(sim("--config", str(toml), "--trace", str(trace))) as dev:
        run = _daemon(toml, dev.port, log_dir, kind, extra or [])
    only_log(log_dir).rename(log)
    peak = max((deg for _, deg in read_trace(trace)), default=math.nan)
    return {"faults": run["faults"], "exit": run["exit"], "true_peak_deg": round(peak, 2)}


def fly_step(toml: Path, device_kind: str | None = None) -> dict[str, Any]:
    """`rigd experiment step-from-rest` (0→90°) over a pty, on the true angle."""
    assert device_kind is None, "over a pty the stand flies its own device"
    work = toml.parent / f"step-{time.monotonic_ns()}"
    work.mkdir()
    trace = work / "trace.txt"
    with device(sim("--config", str(toml), "--trace", str(trace))) as dev:
        run = _daemon(toml, dev.port, work, "step-from-rest", [])
    log = run["log"]
    stepped = [
        e for e in log.events if e["kind"] == "setpoint" and abs(e["target"] - math.pi / 2) < 1e-9
    ]
    if not stepped:
        return {"faults": run["faults"], "flown": None}
    t_step = stepped[0]["t"]
    frame_us = next(c["frame_us"] for c in log.cycles if c["t"] >= t_step)
    end_us = [c["frame_us"] for c in log.cycles if c["state"] == "RUN"][-1]  # then it lands
    true = [(t_us, deg) for t_us, deg in read_trace(trace) if frame_us <= t_us <= end_us]
    tracker = StepTracker(true[0][0] / 1e6, math.radians(true[0][1]), math.pi / 2)
    for t_us, deg in true:
        tracker.add(t_us / 1e6, math.radians(deg))
    m = tracker.metrics()
    return {
        "faults": run["faults"],
        "flown": {k: m[k] for k in ("rise_time_s", "settling_time_s", "overshoot_pct")},
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stands", type=int, nargs="+", default=[0, 1, 2])
    add_budget(ap)
    ap.add_argument("--out", type=Path, default=HERE / "results" / "population_pty.json")
    args = ap.parse_args()

    def one(seed: int) -> dict[str, Any]:
        stand = population.draw(seed)
        out = {"seed": seed, "drawn": stand.drawn}
        flights = (experiment, fly_step)
        return chain_on(
            stand.toml(), args.restarts, args.maxiter, out=out, flights=flights, twin=False
        )

    write_doc(args.out, args, [judged(one, seed) for seed in args.stands])


if __name__ == "__main__":
    main()
