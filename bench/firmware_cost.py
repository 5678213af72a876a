"""What one loop iteration of the reference firmware costs, in the MicroPython
unix port on this machine, and what that means on an RP2040.

Plain command, not a test: `python bench/firmware_cost.py` (about a minute;
needs the `firmware` extra). It runs firmware/bench_parts.py under `micropython`
five times; each run times every part of an iteration 2000 times, one call at a
time (µs, `time.ticks_us`): a whole iteration (`Firmware.step`: one COMMAND
parsed, the gate, the sensor's burst decoded, the lever arm, the fusion, an
ORIENT16 frame, a STATUS every tenth), its parts apart, and the collection of
ten iterations' garbage that `Firmware.run` makes in the slack of every tenth
(the interpreter's heap is a Pico's, 192 KB). Writes
bench/results/firmware_cost.json: per part the median over the runs of each
run's median and p99, and the RP2040 estimate of an iteration.

The estimate scales the unix port's time by the ratio between the cited
benchmark's loops on an RP2040 at 125 MHz (MicroPython 1.23,
github.com/shaoziyang/micropython_benchmarks: 1 M float additions 13.4 s,
1 M integer additions 8.0 s) and the same loops measured here in the same run
(the host's speed varies by tens of percent from hour to hour; the ratio
follows it), and adds the I2C transfer: 17 bytes at 400 kHz, 9 bits each, ≈
0.38 ms. The stand-in bus's own Python cost (``bus``) is taken out: on the board
that call is C, and its time is the transfer. It is an estimate until measured
on a board.
"""

from __future__ import annotations

import json
import platform
import statistics
import subprocess
from pathlib import Path

from rigd.sim.firmware import interpreter

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "bench" / "results" / "firmware_cost.json"
RUNS = 5
BOARD_S = {"float_add_1m": 13.4, "int_add_1m": 8.0}  # the cited RP2040 times
I2C_US = 17 * 9 / 400e3 * 1e6  # address, register, 14 data bytes, repeated start
BUDGET_US = 0.5 * 5000  # half of a 200 Hz period


def one_run() -> dict[str, dict[str, float]]:
    done = subprocess.run(
        # a Pico's heap (about 190 KB): a collection sweeps all of it
        [
            interpreter("micropython"),
            "-X",
            "heapsize=192K",
            str(ROOT / "firmware" / "bench_parts.py"),
        ],
        capture_output=True,
        text=True,
        check=True,
        timeout=300,
    )
    return json.loads(done.stdout.strip().splitlines()[-1])  # type: ignore[no-any-return]


def main() -> None:
    runs = [one_run() for _ in range(RUNS)]
    parts: dict[str, dict[str, float]] = {}
    for name in (n for n in runs[0] if n != "reference_s"):
        parts[name] = {
            key: statistics.median(r[name][key] for r in runs) for key in ("median_us", "p99_us")
        }
    ref = {k: statistics.median(r["reference_s"][k] for r in runs) for k in BOARD_S}
    ratios = [BOARD_S[k] / ref[k] for k in BOARD_S]
    factor = statistics.mean(ratios)
    bus = parts["bus"]["median_us"]  # the stand-in bus: C and the transfer on the board
    collect = parts["collect"]["median_us"]  # in the slack of every tenth iteration
    per_iter = parts["iteration"]["median_us"] - bus  # Firmware.step, all of it
    per_iter_p99 = parts["iteration"]["p99_us"] - bus

    def board_us(unix_us: float, f: float) -> float:
        return round(unix_us * f + I2C_US, 1)

    result = {
        "what": "reference firmware, one loop iteration's parts, MicroPython unix port; "
        f"median over {RUNS} runs of each run's median and p99 over 2000 calls",
        "machine": f"{platform.machine()}, {platform.processor() or 'cpu'}, 2 cores",
        "parts_us": parts,
        "iteration_unix_us": {"median": per_iter, "p99": per_iter_p99, "bus_taken_out": bus},
        "reference_loops_s": {"here": ref, "rp2040_125mhz": BOARD_S},
        "rp2040_per_unix": {"float": round(ratios[0], 1), "int": round(ratios[1], 1)},
        "rp2040_estimate_us": {
            "median": board_us(per_iter, factor),
            "median_at_the_worse_ratio": board_us(per_iter, max(ratios)),
            "p99": board_us(per_iter_p99, factor),
            "collection": round(collect * factor, 1),
            "collecting_iteration": board_us(per_iter + collect, factor),
            "i2c_us": round(I2C_US, 1),
            "budget_us": BUDGET_US,
            "period_us": 2 * BUDGET_US,
        },
        "estimate_basis": "the cited benchmark's add loops, RP2040 at 125 MHz against this "
        "machine in the same run (github.com/shaoziyang/micropython_benchmarks); "
        "not measured on a board",
    }
    OUT.write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
