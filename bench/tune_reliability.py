"""Is `rigd tune` a lottery? The same tune, with ten seeds, on three beams.

Plain command, not a test: `python bench/tune_reliability.py` (about 50 minutes
on 2 cores; `--seeds 3` for a quick look). Three models that differ by at
least 20 % in inertia, hover throttle and motor lag (the seed's among them),
200 Hz loop, ORIENT8; for each seed, `rigd tune`'s whole search with its
defaults, and the tuned gains' predicted 0→90° step from rest. Writes
bench/results/tune_reliability.json after every tune (so a cut run keeps what
it measured): per model, the spread of the predicted 2 % settling over the
seeds ((max − min) / min), the worst predicted overshoot, how many tunes
confirmed their own best, and the wall time of each tune.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

from rigd.cli.tune import loop_of, plant_of
from rigd.config import RigConfig
from rigd.tune.search import LOCKSTEP, MAXITER, POLISH_ITER, RESTARTS, tune
from rigd.tune.tuner import Plant, step_metrics

OUT = Path(__file__).parent / "results" / "tune_reliability.json"


def models() -> dict[str, Plant]:
    seed = plant_of(RigConfig(), True, "defaults")
    return {
        "seed": seed,
        # heavier beam, more hover throttle, a slower motor
        "heavy": replace(
            seed, j_kgm2=seed.j_kgm2 * 1.3, mgl_nm=seed.mgl_nm * 1.3, motor_tau_s=0.045
        ),
        # lighter beam, a stronger motor (less hover throttle), a faster one
        "light": replace(
            seed, j_kgm2=seed.j_kgm2 * 0.75, thrust_nm=seed.thrust_nm / 0.75, motor_tau_s=0.02
        ),
    }


def one(plant: Plant, seed: int) -> dict[str, Any]:
    loop = loop_of(RigConfig())
    t0 = time.perf_counter()
    result = tune(plant, loop, seed=seed)
    wall = time.perf_counter() - t0
    m = step_metrics(result.gains, plant, loop)
    return {
        "seed": seed,
        "wall_s": round(wall, 1),
        "cost": result.best.cost,
        "confirmed": result.confirmed,
        "others_pct": [round(d, 2) for d in result.distances_pct()],
        "gains": {k: round(v, 5) for k, v in result.gains.items()},
        "rise_s": m["rise_time_s"],
        "settling_s": m["settling_time_s"],
        "overshoot_pct": round(m["overshoot_pct"], 3),
        "noise_16_draws": {k: [round(a, 3), round(b, 3)] for k, (a, b) in m["noise"].items()},
    }


def summary(runs: list[dict[str, Any]]) -> dict[str, Any]:
    settle = [r["settling_s"] for r in runs]
    return {
        "tunes": len(runs),
        "settling_s_min_max": [min(settle), max(settle)],
        "settling_spread_pct": round(100 * (max(settle) - min(settle)) / min(settle), 2),
        "overshoot_pct_max": max(r["overshoot_pct"] for r in runs),
        "cost_spread_pct": round(
            100 * (max(r["cost"] for r in runs) / min(r["cost"] for r in runs) - 1), 2
        ),
        "confirmed": sum(r["confirmed"] for r in runs),
        "wall_s_median": statistics.median(r["wall_s"] for r in runs),
        "wall_s_max": max(r["wall_s"] for r in runs),
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--models", default="seed,heavy,light")
    args = ap.parse_args()
    all_models = models()
    result: dict[str, Any] = {
        "what": "rigd tune's default search, seeds 1..N, predicted 0→90° step (expected step)",
        "search": {
            "restarts": RESTARTS,
            "lockstep": LOCKSTEP,
            "generations": MAXITER,
            "polish_generations": POLISH_ITER,
        },
        "machine": f"{platform.machine()}, Python {platform.python_version()}, 2 cores",
        "models": {},
    }
    for name in args.models.split(","):
        plant = all_models[name]
        entry: dict[str, Any] = {"plant": plant.__dict__, "runs": []}
        result["models"][name] = entry
        for seed in range(1, args.seeds + 1):
            entry["runs"].append(one(plant, seed))
            entry["summary"] = summary(entry["runs"])
            OUT.write_text(json.dumps(result, indent=2) + "\n")
            print(name, json.dumps(entry["runs"][-1]), flush=True)
        print(name, json.dumps(entry["summary"]), flush=True)


if __name__ == "__main__":
    main()
