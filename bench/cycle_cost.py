"""How long one cycle takes, on the in-process simulated rig: warm, and cold.

Plain command, not a test: `python bench/cycle_cost.py` (`--modes`: only the
pid mode against the trajectory mode, on the same steps, into the same file;
`--rate`: only a device sending its rate, flown on the fit against the gyro).
Prints the median and
p99 of `Runner.tick` (the whole cycle: command, record, hand-off to an
in-memory sink) over a 20 s run (4000 cycles), for five repeats, and writes
bench/results/cycle_cost.json.

"Warm" runs the cycles back to back, as this bench always did. "Cold" sleeps one
loop period before each, as the daemon does between cycles: on a shared VM the
caches are someone else's by then, and the same code takes several times as
long. Only the command part (`Runner.command`, frame → command) is timed cold,
against the same part warm, in the same run (their ratio is the figure to quote).
"""

from __future__ import annotations

import json
import platform
import statistics
import sys
import time
from pathlib import Path

from rigd.config import ModelConfig, RigConfig
from rigd.core.clock import SimClock
from rigd.core.protocol import FrameType
from rigd.core.runner import Runner
from rigd.core.sink import MemorySink
from rigd.sim.device import SimDevice
from rigd.sim.virtual import VirtualLink

# Steps every 2 s, so that the trajectory mode's costly cycles (toward the target:
# a rollout of the lag a cycle; the switch: two) are in the sample, not only holds.
STEPS = [{"t_s": 2.0 * k, "setpoint_deg": (90.0, 30.0)[k % 2]} for k in range(10)]


def _mode_config(mode: str) -> RigConfig:
    model = ModelConfig.of_plant(RigConfig().sim.plant).model_dump()
    return RigConfig.model_validate({"control": {"mode": mode, "profile": STEPS}, "model": model})


def _rig(duration_s: float, cfg: RigConfig | None = None) -> tuple[SimClock, VirtualLink, Runner]:
    """The daemon's runner against the simulated rig, on a simulated clock."""
    cfg = cfg or RigConfig()
    clock = SimClock(3_000_000)
    link = VirtualLink(SimDevice(cfg.sim, FrameType.ORIENT8), clock)
    return clock, link, Runner(cfg, MemorySink(), duration_s)


def one_run(duration_s: float = 20.0, cfg: RigConfig | None = None) -> list[float]:
    """`Runner.tick`, back to back (µs per cycle)."""
    clock, link, runner = _rig(duration_s, cfg)
    costs = []
    while not runner.finished:
        rx = link.take_rx()
        t0 = time.perf_counter_ns()
        tx = runner.tick(clock.t_ns, 0, rx, link.up)
        costs.append((time.perf_counter_ns() - t0) / 1000)
        link.send(tx)
        clock.advance(runner.period_ns)
    return costs


def command_run(sleep_s: float, duration_s: float = 12.0) -> list[float]:
    """`Runner.command` in RUN (µs), each after sleeping ``sleep_s`` (0: warm)."""
    clock, link, runner = _rig(duration_s)
    costs = []
    while not runner.finished:
        rx = link.take_rx()
        if sleep_s:
            time.sleep(sleep_s)
        t0 = time.perf_counter_ns()
        tx = runner.command(clock.t_ns, 0, rx, link.up)
        cost = (time.perf_counter_ns() - t0) / 1000
        if runner.cycle.snapshot.state.value == "RUN":
            costs.append(cost)
        runner.record()
        link.send(tx)
        clock.advance(runner.period_ns)
    return costs


def _stats(costs: list[float]) -> dict[str, float]:
    costs = sorted(costs)
    return {
        "p50_us": statistics.median(costs),
        "p99_us": costs[int(0.99 * len(costs))],
        "max_us": costs[-1],
    }


def _interleaved(configs: dict[str, RigConfig], what: str) -> dict[str, object]:
    """Each config's run, interleaved 5 times; medians and the second's ratio to the first."""
    runs: dict[str, list[dict[str, float]]] = {name: [] for name in configs}
    for _ in range(5):
        for name, cfg in configs.items():
            runs[name].append(_stats(one_run(20.0, cfg)))
    med = {m: {k: statistics.median(r[k] for r in rs) for k in rs[0]} for m, rs in runs.items()}
    first, second = (med[name] for name in configs)
    return {
        "what": what,
        "median_of_runs": med,
        "ratio_p50": second["p50_us"] / first["p50_us"],
        "ratio_p99": second["p99_us"] / first["p99_us"],
        "runs": runs,
    }


def modes() -> dict[str, object]:
    """The pid and the trajectory mode, the same steps, interleaved 5 times."""
    return _interleaved(
        {mode: _mode_config(mode) for mode in ("pid", "trajectory")},
        "Runner.tick, warm, 4000 cycles with a step every 2 s (90/30 deg), "
        "each mode 5 runs interleaved",
    )


def _rate_config(source: str) -> RigConfig:
    sections = {"control": {"profile": STEPS, "rate_source": source}, "sim": {"send_rate": True}}
    return RigConfig.model_validate(sections)


def rate_sources() -> dict[str, object]:
    """The same device (sending its rate) flown on the fit and on the gyro, the pid
    mode, the same steps, interleaved 5 times."""
    return _interleaved(
        {source: _rate_config(source) for source in ("fit", "gyro")},
        "Runner.tick, warm, 4000 cycles with a step every 2 s (90/30 deg), a device "
        "sending its rate flown on the fit and on the gyro, 5 runs interleaved",
    )


def main() -> None:
    out = Path(__file__).parent / "results" / "cycle_cost.json"
    for flag, key, part in (("--modes", "modes", modes), ("--rate", "rate", rate_sources)):
        if flag in sys.argv:  # only this comparison, into the same file
            result = json.loads(out.read_text())
            result[key] = part()
            out.write_text(json.dumps(result, indent=2) + "\n")
            print(json.dumps({k: v for k, v in result[key].items() if k != "runs"}, indent=2))
            return
    runs = [_stats(one_run()) for _ in range(5)]
    period_s = 1.0 / RigConfig().loop.rate_hz
    pairs = []
    for _ in range(3):  # interleaved: the machine's speed drifts within minutes
        warm, cold = _stats(command_run(0.0)), _stats(command_run(period_s))
        pairs.append({"warm": warm, "cold": cold, "ratio_p50": cold["p50_us"] / warm["p50_us"]})
    result = {
        "what": "Runner.tick (ControlCycle.step + hand-off to an in-memory sink), 4000 cycles",
        "machine": f"{platform.machine()}, {platform.python_implementation()} "
        f"{platform.python_version()}",
        "median_of_runs": {k: statistics.median(r[k] for r in runs) for k in runs[0]},
        "runs": runs,
        "command_warm_cold": {
            "what": "Runner.command in RUN, back to back (warm) and after sleeping one "
            f"period, {period_s * 1e3:.0f} ms (cold); 3 interleaved pairs",
            "median_ratio_p50": statistics.median(p["ratio_p50"] for p in pairs),
            "pairs": pairs,
        },
    }
    result["modes"] = modes()
    result["rate"] = rate_sources()
    out.write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps(result["median_of_runs"], indent=2))
    print(json.dumps({k: v for k, v in result["command_warm_cold"].items() if k != "pairs"}))


if __name__ == "__main__":
    main()
