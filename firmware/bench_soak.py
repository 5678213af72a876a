# The firmware's own loop (Firmware.run) in real time, in MicroPython: where
# the collector runs, what the heap takes an iteration, how long iterations
# take, and how evenly the frames are stamped. bench/firmware_gc.py runs this:
#   micropython -X heapsize=192K firmware/bench_soak.py SECONDS
# (a Pico's heap is about 190 KB). The board's HAL minus the board
# (bench_parts.BenchHal: a bus that answers at once, a COMMAND every read), its
# sleep ending in a spin (a board's timer wakes it on the microsecond; the host's
# sleep wakes late by its scheduler's jitter, which is not the firmware's).
# Prints one JSON line.

import gc
import json
import struct
import sys
import time

from bench_parts import BenchHal
from rigfw.app import Firmware
from rigfw.proto import ORIENT16

SPIN_US = 3000
HIST_US = 10  # the iteration-time histogram's bin


class SoakHal(BenchHal):
    """Histograms each orientation frame's t_us (its bytes 4…7) against the last
    one's: |Δt − period|, in HIST_US bins (nothing that grows with the run, so
    that the probe's own allocations stay small)."""

    def __init__(self, period_us):
        super().__init__()
        self.period_us = period_us
        self.jitter = {}
        self.jitter_max = 0
        self.frames = 0
        self._last = None
        self.sleep_us = self._sleep_us

    def _sleep_us(self, n):
        target = time.ticks_add(time.ticks_us(), n)
        if n > SPIN_US:
            time.sleep_us(n - SPIN_US)
        while time.ticks_diff(target, time.ticks_us()) > 0:
            pass

    def write_link(self, buf):
        if buf[2] != ORIENT16:
            return
        t = struct.unpack_from("<I", buf, 4)[0]
        if self._last is not None:
            d = abs(((t - self._last) & 0xFFFFFFFF) - self.period_us)
            b = d // HIST_US
            self.jitter[b] = self.jitter.get(b, 0) + 1
            self.jitter_max = max(self.jitter_max, d)
        self._last = t
        self.frames += 1


class Probe:
    """Around each iteration: its time, and the heap. MicroPython collects by
    itself only when an allocation finds the heap full (or past gc.threshold(),
    which is off unless set), so the least free heap seen after any iteration is
    what says whether one of its own could have run inside the loop. The heap an
    iteration takes is read between two iterations with no collection between."""

    def __init__(self, fw):
        self.fw = fw
        self.hist = {}
        self.worst_us = 0
        self.min_free = gc.mem_free()
        self.alloc_sum = 0
        self.alloc_max = 0
        self.alloc_n = 0
        self.n = 0
        self._last = None  # (collections so far, allocated bytes) after the last
        # from an iteration's start to its sensor read (the frame's t_us): what
        # the firmware's own schedule adds to the stamps' spacing
        self.offset = {}

    def step(self, now_us):
        t0 = time.ticks_us()
        Firmware.step(self.fw, now_us)
        dt = time.ticks_diff(time.ticks_us(), t0)
        off = time.ticks_diff(self.fw._read_us, now_us)
        self.offset[off] = self.offset.get(off, 0) + 1
        b = dt // HIST_US
        self.hist[b] = self.hist.get(b, 0) + 1
        self.worst_us = max(self.worst_us, dt)
        self.min_free = min(self.min_free, gc.mem_free())
        now = (self.fw.collections, gc.mem_alloc())
        last = self._last
        if last is not None and last[0] == now[0] and now[1] >= last[1]:
            self.alloc_sum += now[1] - last[1]
            self.alloc_max = max(self.alloc_max, now[1] - last[1])
            self.alloc_n += 1
        self._last = now
        self.n += 1


def quantile(hist, n, q, width=HIST_US):
    """The bin's upper edge below which a share ``q`` of the ``n`` counts fall."""
    seen = 0
    for b in sorted(hist):
        seen += hist[b]
        if seen >= q * n:
            return (b + 1) * width
    return None


def main():
    seconds = float(sys.argv[1]) if len(sys.argv) > 1 else 60.0
    hal = SoakHal(5000)
    fw = Firmware(hal, frame_type=ORIENT16, sensor_pos_m=(0.05, -0.2, 0.12))
    hal.period_us = fw.period_us
    probe = Probe(fw)
    fw.step = probe.step
    end = time.ticks_add(time.ticks_us(), int(seconds * 1e6))
    fw.run(lambda: time.ticks_diff(end, time.ticks_us()) <= 0)
    n, gaps = probe.n, max(1, hal.frames - 1)
    print(
        json.dumps(
            {
                "seconds": seconds,
                "iterations": n,
                "period_us": fw.period_us,
                "iteration_us": {
                    "p50": quantile(probe.hist, n, 0.5),
                    "p99": quantile(probe.hist, n, 0.99),
                    "p999": quantile(probe.hist, n, 0.999),
                    "max": probe.worst_us,
                },
                "collections_in_the_slack": fw.collections,
                "heap_free_min_bytes": probe.min_free,
                "gc_threshold": gc.threshold() if hasattr(gc, "threshold") else None,
                "collect_us_max": fw.collect_us_max,
                "collect_us_mean": fw.collect_us_sum / max(1, fw.collections),
                "heap_bytes_per_iteration": {
                    "mean": probe.alloc_sum / max(1, probe.alloc_n),
                    "max": probe.alloc_max,
                },
                "heap_bytes": gc.mem_free() + gc.mem_alloc(),
                "frame_jitter_us": {
                    "p99": quantile(hal.jitter, gaps, 0.99),
                    "max": hal.jitter_max,
                },
                "overruns": fw.overruns,
                "read_offset_us": {
                    "p50": quantile(probe.offset, n, 0.5, 1),
                    "p99": quantile(probe.offset, n, 0.99, 1),
                    "max": max(probe.offset) if probe.offset else None,
                },
            }
        )
    )


if __name__ == "__main__":
    main()
