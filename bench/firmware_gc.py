"""The reference firmware's loop for minutes in the MicroPython unix port: where
its garbage is collected, what the heap takes an iteration, how long the
iterations take, how evenly the frames are stamped, and what the collector
adds to the RP2040 estimate.

Plain command, not a test: `python bench/firmware_gc.py` (ten minutes;
`--seconds 60` for a look). Runs firmware/bench_soak.py under `micropython -X
heapsize=192K` (a Pico's heap is about 190 KB): the firmware's own
`Firmware.run` on the board's HAL minus the board (a bus that answers at once,
a COMMAND every read) and the real clock, its sleep ending in a 3 ms spin (this
machine's `time.sleep_us` overshoots by 0.2 ms at the median and 2.6 ms at the
p99; a board's timer does not). Writes bench/results/firmware_gc.json.

What a collection costs on a board is bench/firmware_cost.py's estimate (its
parts timed back to back); the iterations here, woken from sleep, run on cold
caches and take four times as long as there.
"""

from __future__ import annotations

import argparse
import json
import platform
import subprocess
from pathlib import Path

from rigd.sim.firmware import interpreter

ROOT = Path(__file__).resolve().parents[1]

OUT = ROOT / "bench" / "results" / "firmware_gc.json"
HEAP = "192K"


def soak(seconds: float) -> dict[str, object]:
    done = subprocess.run(
        [interpreter("micropython"), "-X", f"heapsize={HEAP}", "bench_soak.py", str(seconds)],
        capture_output=True,
        text=True,
        check=True,
        timeout=seconds + 300,
        cwd=ROOT / "firmware",
    )
    return json.loads(done.stdout.strip().splitlines()[-1])  # type: ignore[no-any-return]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=600.0)
    args = ap.parse_args()
    run = soak(args.seconds)
    result = {
        "what": __doc__.split("\n\n")[0],
        "machine": f"{platform.machine()}, 2 cores, shared",
        "heap": HEAP,
        "soak": run,
        "note": "iteration times here include this host's wake-ups from sleep (cold "
        "caches: 120 µs at the median against 30 back to back); the RP2040 estimate is "
        "bench/firmware_cost.py's, from back-to-back calls",
    }
    OUT.write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
