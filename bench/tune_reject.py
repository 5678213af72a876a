"""What dropping lost trials buys: `rigd tune`'s whole default search with trials
flown only while they can still win (now) against every trial flown to the end
(before), in the same run.

Plain command, not a test: `python bench/tune_reject.py` (about 10 minutes on 2
cores). The seed's beam, the default budget (eight restarts, two lockstep
groups, two processes), alternating before and now, ``--runs`` times each; every
pair must give the same result, bit for bit (test_tune_search holds a short
search to it too). Then one lockstep group of four restarts in this process,
both ways, counting the loop periods simulated (a period of one loop on one
model variant), which the machine's noise does not touch. Writes
bench/results/tune_reject.json: the wall times, their medians and ratio, and
the share of loop periods still simulated.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import time
from pathlib import Path
from typing import Any

from rigd.cli.tune import loop_of, plant_of
from rigd.config import RigConfig
from rigd.tune import batchrun
from rigd.tune.search import TuneResult, tune
from rigd.tune.tuner import Scenario

OUT = Path(__file__).parent / "results" / "tune_reject.json"


def timed(reject_early: bool, sc: Scenario) -> tuple[float, TuneResult]:
    cfg = RigConfig()
    plant, loop = plant_of(cfg, True, "defaults"), loop_of(cfg)
    t0 = time.perf_counter()
    found = tune(plant, loop, sc, seed=1, jobs=2, reject_early=reject_early)
    return time.perf_counter() - t0, found


def periods_flown(reject_early: bool, sc: Scenario) -> int:
    """Loop periods simulated by one group of four restarts (one process)."""
    flown = [0]
    advance = batchrun.BatchRun.advance

    def counted(run: batchrun.BatchRun, periods: int) -> Any:
        flown[0] += periods * run.loops
        return advance(run, periods)

    cfg = RigConfig()
    batchrun.BatchRun.advance = counted  # type: ignore[method-assign]
    try:
        tune(
            plant_of(cfg, True, "defaults"),
            loop_of(cfg),
            sc,
            seed=1,
            restarts=4,
            jobs=1,
            reject_early=reject_early,
        )
    finally:
        batchrun.BatchRun.advance = advance  # type: ignore[method-assign]
    return flown[0]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3)
    args = ap.parse_args()
    cfg = RigConfig()
    modes = {"pid": Scenario(), "trajectory": Scenario(trajectory=cfg.control.trajectory)}
    result: dict[str, Any] = {
        "what": "rigd tune's default search (8 restarts, 2 lockstep groups, 2 processes) "
        f"on the seed's beam, every trial flown to the end (before) against trials "
        f"dropped once past their parent's cost (now), alternating, medians of {args.runs}",
        "machine": f"{platform.machine()}, Python {platform.python_version()}, 2 cores",
    }
    before: list[float] = []
    now: list[float] = []
    for _ in range(args.runs):
        t_before, r_before = timed(False, modes["pid"])
        t_now, r_now = timed(True, modes["pid"])
        assert r_before == r_now, "dropping lost trials changed the result"
        before.append(t_before)
        now.append(t_now)
        print(f"before {t_before:.1f} s, now {t_now:.1f} s", flush=True)
    result["pid"] = {
        "before_s": [round(x, 1) for x in before],
        "now_s": [round(x, 1) for x in now],
        "median_before_s": round(statistics.median(before), 1),
        "median_now_s": round(statistics.median(now), 1),
        "median_ratio_now_over_before": round(
            statistics.median(now) / statistics.median(before), 3
        ),
        "same_result": True,
    }
    for name, sc in modes.items():
        full, kept = periods_flown(False, sc), periods_flown(True, sc)
        result.setdefault(name, {})["periods_flown_share"] = round(kept / full, 3)
        print(f"{name}: {kept / full:.3f} of the loop periods flown", flush=True)
    OUT.write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
