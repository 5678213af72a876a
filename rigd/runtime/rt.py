"""Optional real-time settings for the control thread, each applied when permitted.

None is needed to meet rigd's timing on a stock kernel; they shave the tails
on a loaded bench PC. Each is tried on its own and the caller logs one line
with what was applied and why the rest was not (usually a missing
``CAP_SYS_NICE`` / ``LimitRTPRIO=`` for SCHED_FIFO, or ``LimitMEMLOCK=`` for
mlockall; see docs/operations.md).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import gc
import os
import sys

from rigd.config import LoopConfig

MCL_CURRENT, MCL_FUTURE = 1, 2
# CPython hands the GIL to a waiting thread only after this long. The log writer
# thread holds it in bursts; 5 ms (the default) would let one burst delay a cycle.
SWITCH_INTERVAL_S = 0.0002


def _why(exc: OSError) -> str:
    return exc.strerror or str(exc)


def apply(cfg: LoopConfig) -> tuple[list[str], dict[str, str]]:
    """Apply ``cfg``'s settings to the calling thread: (applied, not applied → why)."""
    applied, refused = [], {}
    sys.setswitchinterval(SWITCH_INTERVAL_S)
    applied.append(f"GIL switch interval {SWITCH_INTERVAL_S * 1e6:.0f} µs")
    # Everything alive now (modules, config, the link) lives for the whole run: keep
    # it out of the collector's full passes, which would otherwise walk it all.
    gc.collect()
    gc.freeze()
    applied.append(f"gc: {gc.get_freeze_count()} startup objects frozen")
    if cfg.cpus:
        try:
            os.sched_setaffinity(0, set(cfg.cpus))
            applied.append(f"CPU affinity {sorted(cfg.cpus)}")
        except (OSError, ValueError) as exc:
            refused["cpus"] = _why(exc) if isinstance(exc, OSError) else str(exc)
    if cfg.lock_memory:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or None, use_errno=True)
        if libc.mlockall(MCL_CURRENT | MCL_FUTURE) == 0:
            applied.append("mlockall")
        else:
            refused["lock_memory"] = os.strerror(ctypes.get_errno())
    if cfg.rt_priority:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(cfg.rt_priority))
            applied.append(f"SCHED_FIFO priority {cfg.rt_priority}")
        except OSError as exc:
            refused["rt_priority"] = _why(exc)
    return applied, refused
