"""Where the tune's seeds part: the cost and the predicted 0→90° step of every restart.

Plain command, not a test:

    python bench/tune_seed_basins.py --stands 2 3 4

On population stands whose three `rigd tune` seeds disagreed in predicted settling
(bench/results/population_chain_seeds.json: 14.7, 14.2 and 10.5 % on stands 2–4),
the tune is run again on the model `identify` found there (read from that file, so
no experiment is flown), at rigd tune's own budget, from each seed. For every
restart of every seed (8 × 3), its cost and its predicted step are recorded. Two
readings tell apart what the disagreement is:

- the winners' costs differ (well beyond the restarts' 5 % agreement): the search
  stops in different basins, a matter of the search;
- the winners' costs agree within a few tenths of a percent while their settling
  differs by 10 %: the objective is flat along gains that move the settling, a
  matter of the criterion, and no search budget makes the seeds agree.

`--variants` names the search's other models (the robust bound's set): "today"
(rigd.tune.tuner.VARIANTS, every parameter ±20 %: the pid mode's set when this
bench was first run, the trajectory mode's still), "hover5" (the hover ratio,
m·g·l_m alone, ±5 %: what the staircase measures it within; thrust_nm not moved
alone), "hover5-lag40" (that, and the motor lag up to ×1.4: what identify reads it
short by on drawn stands) and "measured" (rigd.tune.tuner.VARIANTS_PID, the pid
mode's set since: that, with F_max ±5 % too; run on stands 0–4 with `--out` the
committed file, which keeps the sets measured before at the same budget). Each
winner's predicted step is also flown on the stand's true model (its [sim.plant],
the same loop), what the tune's robustness is for.

Writes bench/results/tune_seed_basins.json, one entry per variant set.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(HERE))

from population_chain import new_stand  # noqa: E402

from rigd.cli.tune import loop_of, plant_of, scenario_of  # noqa: E402
from rigd.config import load  # noqa: E402
from rigd.config.write import update_config  # noqa: E402
from rigd.sim import population  # noqa: E402
from rigd.tune.search import tune  # noqa: E402
from rigd.tune.tuner import VARIANTS, VARIANTS_PID, Variants, step_metrics  # noqa: E402

SEEDS_FILE = HERE / "results" / "population_chain_seeds.json"
TWENTY = ("j_kgm2", "k_v", "k_a")
VARIANT_SETS: dict[str, Variants] = {
    "today": VARIANTS,
    "hover5": (*((n, 0.8, 1.2) for n in TWENTY), ("mgl_nm", 0.95, 1.05), ("motor_tau_s", 0.8, 1.2)),
    "hover5-lag40": (
        *((n, 0.8, 1.2) for n in TWENTY),
        ("mgl_nm", 0.95, 1.05),
        ("motor_tau_s", 0.8, 1.4),
    ),
    "measured": VARIANTS_PID,
}
MODEL_KEYS = ("j_kgm2", "k_v", "k_a", "f_max_n", "thrust_k", "motor_tau_s")


def stand_toml(seed: int, identified: dict[str, Any], into: Path) -> Path:
    """The drawn stand's rig.toml with the [model] `identify` found on it."""
    toml = into / f"stand{seed}.toml"
    new_stand(toml, population.draw(seed).toml())
    found = {k: identified[k]["value"] for k in MODEL_KEYS}
    update_config(toml, {"model": found}, "identify (population_chain_seeds.json)")
    return toml


def basins(
    toml: Path, seeds: list[int], restarts: int, maxiter: int, variants: Variants = VARIANTS
) -> dict[str, Any]:
    """Every restart of each seed's tune: its cost and predicted 0→90° step; the
    winner's also on the stand's true model."""
    cfg = load(toml)
    plant, loop = plant_of(cfg, False, str(toml)), loop_of(cfg)
    sc = replace(scenario_of(cfg, 2.0), variants=variants)
    truth = plant_of(cfg, True, str(toml))  # the stand's [sim.plant]
    out: dict[str, Any] = {}
    for seed in seeds:
        t0 = time.perf_counter()
        result = tune(plant, loop, sc, seed=seed, restarts=restarts, maxiter=maxiter)
        wall = time.perf_counter() - t0
        rows = []
        for r in result.restarts:
            m = step_metrics(r.gains, plant, loop, draws=1)
            rows.append(
                {
                    "restart_seed": r.seed,
                    "cost": r.cost,
                    "settling_time_s": m["settling_time_s"],
                    "overshoot_pct": m["overshoot_pct"],
                    "gains": r.gains,
                }
            )
        on_truth = step_metrics(result.gains, truth, loop, draws=1)
        out[str(seed)] = {
            "wall_s": round(wall, 1),
            "restarts": rows,
            "on_true_model": {k: on_truth[k] for k in ("settling_time_s", "overshoot_pct")},
        }
        best = rows[0]
        print(
            f"  seed {seed}: best cost {best['cost']:.5f}, settling {best['settling_time_s']} s"
            f"; on the true model {on_truth['settling_time_s']} s,"
            f" {on_truth['overshoot_pct']:.2f} % ({wall:.0f} s)",
            flush=True,
        )
    return out


def reading(per_seed: dict[str, Any]) -> dict[str, float]:
    """The spread of the seeds' winners in cost and in settling, and of every restart
    within 1 % of the best cost in settling."""
    winners = [v["restarts"][0] for v in per_seed.values()]
    costs = [w["cost"] for w in winners]
    settled = [w["settling_time_s"] for w in winners]
    every = [r for v in per_seed.values() for r in v["restarts"]]
    best = min(r["cost"] for r in every)
    near = [r["settling_time_s"] for r in every if r["cost"] <= 1.01 * best]
    return {
        "winners_cost_spread_pct": 100.0 * (max(costs) / min(costs) - 1.0),
        "winners_settling_spread_pct": 100.0 * (max(settled) / min(settled) - 1.0),
        "restarts_within_1pct_of_best": len(near),
        "their_settling_s": [min(near), max(near)],
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stands", type=int, nargs="+", default=[2, 3, 4])
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    ap.add_argument("--variants", nargs="+", choices=list(VARIANT_SETS), default=["today"])
    ap.add_argument("--restarts", type=int, default=8)
    ap.add_argument("--maxiter", type=int, default=30)
    ap.add_argument("--out", type=Path, default=HERE / "results" / "tune_seed_basins.json")
    args = ap.parse_args()
    identified = {s["seed"]: s["identified"] for s in json.loads(SEEDS_FILE.read_text())["stands"]}
    # a set measured before stays beside the new ones (the same budget: checked)
    before = json.loads(args.out.read_text()) if args.out.exists() else {}
    sets: dict[str, Any] = before.get("sets", {})
    budget = {"restarts": args.restarts, "maxiter": args.maxiter}
    if before and before["budget"] != budget:
        sys.exit(f"{args.out} was measured at {before['budget']}, not {budget}")
    with tempfile.TemporaryDirectory() as tmp:
        for name in args.variants:
            stands: dict[str, Any] = {}
            for seed in args.stands:
                print(f"{name}: stand {seed}", flush=True)
                toml = stand_toml(seed, identified[seed], Path(tmp))
                per_seed = basins(toml, args.seeds, args.restarts, args.maxiter, VARIANT_SETS[name])
                stands[str(seed)] = {"reading": reading(per_seed), "seeds": per_seed}
                print(f"  {stands[str(seed)]['reading']}", flush=True)
            sets[name] = {"variants": VARIANT_SETS[name], "stands": stands}
    machine = {"cpus": os.cpu_count(), "python": platform.python_version()}
    out = {"machine": machine, "budget": budget, "sets": sets}
    args.out.write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
