"""The cycle's work before and after a restructuring, in one process, interleaved.

Plain command, not a test:

    python bench/refactor_ab.py --against af0984d --pairs 20

On this shared machine the speed of the same code moves by up to 2x within a
minute, so two runs in turn, even in fresh processes, cannot tell 10 % apart.
Here both versions run in the same process on the same recorded inputs:
``git archive`` exports the older revision's ``rigd`` package as ``rigdold``
(which works for revisions whose modules import each other relatively, as rigd's
did before issue 16), one 20 s run of the simulated rig is recorded with today's
code, and then ``Runner.tick`` of each version replays the same chunks in turn,
``--pairs`` times, the garbage collector off. The cycle alone (``command`` +
``record`` on prebuilt inputs) is timed the same way. The figure is the ratio of
the minima: the least disturbed run of each. Writes bench/results/refactor_ab.json.
"""

from __future__ import annotations

import argparse
import gc
import io
import json
import statistics
import subprocess
import sys
import tarfile
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from rigd.config import RigConfig
from rigd.core.clock import SimClock
from rigd.core.cycle import ControlCycle
from rigd.core.inputs import CycleInput, RunInputs
from rigd.core.protocol import FrameType
from rigd.core.runner import Runner
from rigd.core.sink import MemorySink
from rigd.sim.device import SimDevice
from rigd.sim.virtual import VirtualLink

ROOT = Path(__file__).resolve().parent.parent
Chunks = list[tuple[int, bytes]]


def export_old(rev: str, into: Path) -> None:
    tar = subprocess.run(["git", "archive", rev, "rigd"], cwd=ROOT, capture_output=True, check=True)
    with tarfile.open(fileobj=io.BytesIO(tar.stdout)) as t:
        t.extractall(into, filter="data")
    (into / "rigd").rename(into / "rigdold")


def record_inputs(duration_s: float) -> list[tuple[int, Chunks]]:
    cfg = RigConfig()
    clock = SimClock(3_000_000)
    link = VirtualLink(SimDevice(cfg.sim, FrameType.ORIENT8), clock)
    runner = Runner(cfg, MemorySink(), duration_s)
    seq = []
    while not runner.finished:
        rx = link.take_rx()
        seq.append((clock.t_ns, rx))
        link.send(runner.tick(clock.t_ns, 0, rx, link.up))
        clock.advance(runner.period_ns)
    return seq


def per_cycle_us(work: Callable[[], None], n: int) -> float:
    gc.collect()
    gc.disable()
    t0 = time.perf_counter_ns()
    work()
    dt = time.perf_counter_ns() - t0
    gc.enable()
    return dt / n / 1000


def interleaved(a: Callable[[], float], b: Callable[[], float], pairs: int) -> dict[str, Any]:
    xs, ys = [], []
    for k in range(pairs):
        first, second = (a, b) if k % 2 == 0 else (b, a)
        r1, r2 = first(), second()
        xs.append(r1 if first is a else r2)
        ys.append(r2 if first is a else r1)
    return {
        "old_min_us": round(min(xs), 2),
        "new_min_us": round(min(ys), 2),
        "ratio_of_minima": round(min(ys) / min(xs), 3),
        "median_pair_ratio": round(
            statistics.median(y / x for x, y in zip(xs, ys, strict=True)), 3
        ),
        "old_us": [round(x, 1) for x in xs],
        "new_us": [round(y, 1) for y in ys],
    }


def main(argv: Sequence[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--against", default="af0984d", help="the older revision")
    p.add_argument("--pairs", type=int, default=20)
    args = p.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        export_old(args.against, Path(tmp))
        sys.path.insert(0, tmp)
        import rigdold.config as old_config  # type: ignore[import-not-found]
        import rigdold.cycle as old_cycle  # type: ignore[import-not-found]
        import rigdold.runner as old_runner  # type: ignore[import-not-found]
        import rigdold.sink as old_sink  # type: ignore[import-not-found]

        seq = record_inputs(20.0)
        n = len(seq)
        cfg, ocfg = RigConfig(), old_config.RigConfig()

        def ticks(make: Callable[[], Any]) -> Callable[[], float]:
            def one() -> float:
                r = make()
                return per_cycle_us(lambda: [r.tick(t, 0, rx, True) for t, rx in seq], n)

            return one

        run = RunInputs()
        new_in = [CycleInput(t_ns=t, late_ns=0, rx=rx, run=run) for t, rx in seq]
        old_in = [old_cycle.CycleInput(t, 0, rx, True) for t, rx in seq]

        def cycles(make: Callable[[], Any], inputs: list[Any]) -> Callable[[], float]:
            def one() -> float:
                c = make()
                return per_cycle_us(lambda: [(c.command(i), c.record()) for i in inputs], n)

            return one

        result = {
            "what": "Runner.tick and ControlCycle.command + record, the same recorded 20 s "
            "of the simulated rig, old and new code in one process, interleaved",
            "against": args.against,
            "new": subprocess.run(
                ["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True
            ).stdout.strip(),
            "cycles": n,
            "runner_tick": interleaved(
                ticks(lambda: old_runner.Runner(ocfg, old_sink.MemorySink(), 20.0)),
                ticks(lambda: Runner(cfg, MemorySink(), 20.0)),
                args.pairs,
            ),
            "cycle_only": interleaved(
                cycles(lambda: old_cycle.ControlCycle(ocfg), old_in),
                cycles(lambda: ControlCycle(cfg), new_in),
                args.pairs,
            ),
        }
    out = ROOT / "bench" / "results" / "refactor_ab.json"
    out.write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps({k: v for k, v in result.items() if not isinstance(v, dict)}, indent=2))
    for key in ("runner_tick", "cycle_only"):
        r = result[key]
        assert isinstance(r, dict)
        print(key, {k: v for k, v in r.items() if not isinstance(v, list)})


if __name__ == "__main__":
    main()
