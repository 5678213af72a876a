"""The reference firmware collects its garbage in the slack of its loop, in the
MicroPython unix port with a Pico's heap (192 KB): every tenth iteration, so that
the heap never comes near full and MicroPython's own collection (which runs
inside whatever allocation finds the heap full) never runs inside an iteration.
The board's HAL minus the board (firmware/bench_parts.py: a bus that answers at
once, a COMMAND every read; the simulated beam would allocate on the firmware's
heap what a board's physics does not), on a virtual clock."""

from __future__ import annotations

import json
import subprocess

from conftest import ROOT
from rigd.sim.firmware import interpreter

SCRIPT = """
import gc, json
from bench_parts import BenchHal
from rigfw.app import Firmware
from simrig.hal import VirtualClock
hal, clock = BenchHal(), VirtualClock()
hal.ticks_us, hal.ticks_diff, hal.ticks_add = clock.ticks_us, clock.ticks_diff, clock.ticks_add
hal.sleep_us = clock.sleep_us
fw = Firmware(hal, sensor_pos_m=(0.05, -0.2, 0.12))
fw.collect_every = EVERY
least = [gc.mem_free()]
step = fw.step
def probed(now_us):
    step(now_us)
    least[0] = min(least[0], gc.mem_free())
fw.step = probed
fw.run(lambda: fw.iterations >= 600)
print(json.dumps({"collections": fw.collections, "least_free": least[0],
                  "heap": gc.mem_free() + gc.mem_alloc(), "threshold": gc.threshold()}))
"""


def soaked(every: int) -> dict[str, int]:
    done = subprocess.run(
        [
            interpreter("micropython"),
            "-X",
            "heapsize=192K",
            "-c",
            SCRIPT.replace("EVERY", str(every)),
        ],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=ROOT / "firmware",
        env={"MICROPYPATH": str(ROOT / "firmware")},
    )
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout.strip().splitlines()[-1])  # type: ignore[no-any-return]


def test_the_loop_collects_in_its_slack_and_the_heap_never_fills() -> None:
    """600 iterations (3 s of the board's time, the boot's bias and alignment
    included): a collection every tenth, and a third of the heap or more free
    after every one (no allocation found it full; gc.threshold() is off)."""
    got = soaked(10)
    assert 59 <= got["collections"] <= 60, got
    assert got["least_free"] >= got["heap"] // 3, got
    assert got["threshold"] == -1, got


def test_without_the_slack_collections_the_heap_fills_inside_the_loop() -> None:
    """The control: collected only by MicroPython itself, the heap comes down to
    what one iteration's floats leave, and the collection then runs inside an
    iteration."""
    got = soaked(10**9)
    assert got["collections"] == 0 and got["least_free"] < 16_384, got
