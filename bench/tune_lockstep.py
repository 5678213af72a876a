"""What running a tune's restarts in lockstep buys: the default search (eight
restarts, two lockstep groups of four, one process per core) against the search
before it (four restarts, each its own batch, two processes), in the same run.

Plain command, not a test: `python bench/tune_lockstep.py` (about five minutes
on 2 cores). Each search runs with a short budget (5 generations, a 3-generation
polish, the seed's beam), alternating old and new, three times each; writes
bench/results/tune_lockstep.json with the medians and their ratio. The machine
is shared, so only the ratio measured here means much; a whole tune's wall time
is in bench/results/tune_reliability.json.
"""

from __future__ import annotations

import json
import platform
import statistics
import time
from pathlib import Path
from typing import Any

from rigd.cli.tune import loop_of, plant_of
from rigd.config import RigConfig
from rigd.tune.search import tune

OUT = Path(__file__).parent / "results" / "tune_lockstep.json"
RUNS = 3
BUDGET = {"maxiter": 5, "polish_iter": 3}


def timed(restarts: int, lockstep: int) -> float:
    cfg = RigConfig()
    plant, loop = plant_of(cfg, True, "defaults"), loop_of(cfg)
    t0 = time.perf_counter()  # one restart a group is the search before the lockstep
    tune(plant, loop, seed=1, restarts=restarts, jobs=2, lockstep=lockstep, **BUDGET)
    return time.perf_counter() - t0


def main() -> None:
    old: list[float] = []
    new: list[float] = []
    for _ in range(RUNS):
        old.append(timed(4, 1))
        new.append(timed(8, 4))
        print(f"old {old[-1]:.1f} s, new {new[-1]:.1f} s", flush=True)
    result: dict[str, Any] = {
        "what": "rigd tune's search with a short budget: 4 restarts one batch each "
        "(before) against 8 restarts in lockstep groups of 4 (now), 2 processes, "
        f"alternating, medians of {RUNS}",
        "budget": BUDGET,
        "machine": f"{platform.machine()}, Python {platform.python_version()}, 2 cores",
        "old_4_restarts_s": [round(x, 2) for x in old],
        "new_8_restarts_lockstep_s": [round(x, 2) for x in new],
        "median_ratio_new_over_old": round(statistics.median(new) / statistics.median(old), 3),
    }
    OUT.write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
