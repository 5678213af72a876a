"""How long one ControlCycle.step takes, on the in-process simulated rig.

Plain command, not a test: `python bench/cycle_cost.py`. Prints the median and
p99 of the step time over a 20 s run (4000 cycles), for five repeats, and
writes bench/results/cycle_cost.json.
"""

from __future__ import annotations

import json
import platform
import statistics
import time
from pathlib import Path

from rigd.config import RigConfig
from rigd.core.clock import SimClock
from rigd.core.protocol import FrameType
from rigd.core.runner import Runner
from rigd.core.sink import MemorySink
from rigd.sim.device import SimDevice
from rigd.sim.virtual import VirtualLink


def one_run(duration_s: float = 20.0) -> list[float]:
    cfg = RigConfig()
    clock = SimClock(3_000_000)
    link = VirtualLink(SimDevice(cfg.sim, FrameType.ORIENT8), clock)
    runner = Runner(cfg, MemorySink(), duration_s)
    costs = []
    while not runner.finished:
        rx = link.take_rx()
        t0 = time.perf_counter_ns()
        tx = runner.tick(clock.t_ns, 0, rx, link.up)
        costs.append((time.perf_counter_ns() - t0) / 1000)
        link.send(tx)
        clock.advance(runner.period_ns)
    return costs


def main() -> None:
    runs = []
    for _ in range(5):
        costs = sorted(one_run())
        runs.append(
            {
                "p50_us": statistics.median(costs),
                "p99_us": costs[int(0.99 * len(costs))],
                "max_us": costs[-1],
            }
        )
    result = {
        "what": "Runner.tick (ControlCycle.step + hand-off to an in-memory sink), 4000 cycles",
        "machine": f"{platform.machine()}, {platform.python_implementation()} "
        f"{platform.python_version()}",
        "median_of_runs": {k: statistics.median(r[k] for r in runs) for k in runs[0]},
        "runs": runs,
    }
    out = Path(__file__).parent / "results" / "cycle_cost.json"
    out.write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps(result["median_of_runs"], indent=2))


if __name__ == "__main__":
    main()
